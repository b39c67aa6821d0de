# The paper's Experiment 3 (exp3_rot60.yaml: translation and a 60 deg rotation about the optical axis) on
# the CRS-A255 (config/robots/crs_a255.urdf). The camera, target, desired pose (camera in the target
# frame) and controller are exp3_rot60's. The camera looks vertically down at the desired pose, its x axis
# along the arm's pitch axes, so the twist the arm cannot make there is about ω_y (the 5-DOF mask of
# config/crs_a255.yaml); the target then lies 0.35 m in front of the base, tilted 3.0 deg as the paper's
# desired pose (pitch -3.02 deg) implies. initial_joints: the arm pose nearest (least squares) to the
# paper's initial pose (10, 10, -60 mm, 60 deg about the optical axis, in the desired camera frame): 0.000
# mm / 0.000 deg away. Placement and joints: `python -m socovs_ros.tools.joint_space_report --place`.
name: a255_exp3_rot60
camera: {width: 640, height: 480, fx: 1395.92, fy: 1397.88, cx: 296.54, cy: 266.04}
target_points: [[0.015, 0.015, 0.0], [0.015, -0.015, 0.0], [-0.015, -0.015, 0.0], [-0.015, 0.015, 0.0]]
desired_pose: {xyz: [-0.0124, -0.00741, 0.15551], rpy_deg: [179.65, -3.02, -1.42]}
robot:
  model: ../robots/crs_a255.urdf
  base_link: base_link
  tip_link: tool0
  hand_eye: {xyz: [0.0, 0.0, 0.05], rpy_deg: [0.0, 0.0, 0.0]}
  target_in_base: {xyz: [0.35, 0.0, 0.0], rpy_deg: [0.4253, 3.0103, 90.7851]}
  initial_joints: [0.01568, 0.6593, -0.08455, 0.99605, 2.64511]
max_steps: 3000
noise_px: 0.0
seed: 0
controller:   # the controller node's parameters, by their names (docs/parameters.md)
  method: soco
  space: joint
  rate_hz: 5.0   # Δt = 0.2 s
  lambda: 0.975
  gain: 0.075
  alpha: -1.0
  axis_mask: [true, true, true, true, false, true]   # the mask: camera space only
  converged_feature_px: 0.5
  converged_position_m: 0.0005
  converged_rotation_deg: 0.1
  joint_limit_margin: 0.02
target: {dot_diameters: [0.0035, 0.004, 0.0045, 0.005], polarity: dark_on_light}
