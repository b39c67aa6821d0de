# Experiment 2 of the paper (section 6, Fig. 20): translation and a 5 deg rotation of the camera.
# Firefly MV 640x480 with the paper's calibration, four dots +-15 mm, lambda 0.975, gain 0.075 for
# IBVS/PBVS. Desired pose in the object frame (mm, deg) from the paper, whose angles are
# [phi yaw, theta pitch, psi roll] = (-1.36, -3.06, 179.73), i.e. rpy_deg [179.73, -3.06, -1.36]: the camera
# 180 mm above the target looking down at it.
# Initial pose "in the desired camera frame" (mm, deg) (10, 40, 75, 0, 5, 0). Sign of z: the paper's
# text has the camera move FORWARD during the task, so the camera starts farther from the target than at
# the desired pose: z is negative along the desired optical axis (75 mm farther). With +75 mm the
# camera would start 105 mm from the target and the target would be far outside the image.
# The 5 deg rotation: about the camera y axis (the literal reading of the middle angle) the target is
# outside the image at the start for either sign of z (v down to -91 px with z = -75 mm) because of the
# 40 mm offset along y; the paper notes that the pitch is limited "due to features visibility". It is
# therefore applied about the camera x axis, the nodding rotation that keeps the target in view with a
# 40 mm offset along y (all dots then start inside, v 38..201 px). This is a documented deviation.
# dt: the paper ran SOCO at 200 ms per tick (the classical laws at 30 ms; their per-tick gain makes the
# number of ticks independent of dt, use --set dt=0.03 to reproduce their time axis).
name: exp2_pitch
camera: {width: 640, height: 480, fx: 1395.92, fy: 1397.88, cx: 296.54, cy: 266.04}
target_points: [[0.015, 0.015, 0.0], [0.015, -0.015, 0.0], [-0.015, -0.015, 0.0], [-0.015, 0.015, 0.0]]
desired_pose: {xyz: [-0.0142, -0.00848, 0.17982], rpy_deg: [179.73, -3.06, -1.36]}
initial_pose_in_desired: {xyz: [0.010, 0.040, -0.075], rpy_deg: [5.0, 0.0, 0.0]}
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
