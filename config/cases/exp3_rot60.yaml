# Experiment 3 of the paper (section 6, Fig. 21-23): translation and a 60 deg rotation about the optical axis.
# Firefly MV 640x480 with the paper's calibration, four dots +-15 mm, lambda 0.975, gain 0.075 for
# IBVS/PBVS. Desired pose in the object frame (mm, deg) from the paper, whose angles are
# [phi yaw, theta pitch, psi roll] = (-1.42, -3.02, 179.65), i.e. rpy_deg [179.65, -3.02, -1.42]: the camera
# 156 mm above the target looking down at it.
# Initial pose "in the desired camera frame" (mm, deg) (10, 10, 60, 0, 0, 60). Sign of z: the paper's
# text has the camera move FORWARD during the task, so the camera starts farther from the target than at
# the desired pose: z is negative along the desired optical axis (60 mm farther). With +60 mm the
# camera would start 96 mm from the target and three dots would be outside the image.
# The last angle is the rotation about the optical axis (see the paper's text of this case): rpy_deg [0, 0, 60].
# dt: the paper ran SOCO at 200 ms per tick (the classical laws at 30 ms; their per-tick gain makes the
# number of ticks independent of dt, use --set dt=0.03 to reproduce their time axis).
name: exp3_rot60
camera: {width: 640, height: 480, fx: 1395.92, fy: 1397.88, cx: 296.54, cy: 266.04}
target_points: [[0.015, 0.015, 0.0], [0.015, -0.015, 0.0], [-0.015, -0.015, 0.0], [-0.015, 0.015, 0.0]]
desired_pose: {xyz: [-0.0124, -0.00741, 0.15551], rpy_deg: [179.65, -3.02, -1.42]}
initial_pose_in_desired: {xyz: [0.010, 0.010, -0.060], rpy_deg: [0.0, 0.0, 60.0]}
max_steps: 3000
noise_px: 0.0
seed: 0
controller:   # the controller node's parameters, by their names (docs/parameters.md)
  method: soco
  rate_hz: 5.0   # Δt = 0.2 s
  lambda: 0.975
  gain: 0.075
  alpha: -1.0
  converged_feature_px: 0.5
  converged_position_m: 0.0005
  converged_rotation_deg: 0.1
# four dots of slightly different sizes (3.5-5 mm: about 27-39 px across at 0.18 m), black on white
target: {dot_diameters: [0.0035, 0.004, 0.0045, 0.005], polarity: dark_on_light}
