# The paper's Experiment 1 (exp1_translation.yaml: a translation) on the CRS-A255
# (config/robots/crs_a255.urdf). The camera, target, desired pose (camera in the target frame) and
# controller are exp1_translation's. The camera looks vertically down at the desired pose, its x axis
# along the arm's pitch axes, so the twist the arm cannot make there is about ω_y (the 5-DOF mask of
# config/crs_a255.yaml); the target then lies 0.35 m in front of the base, tilted 3.1 deg as the paper's
# desired pose (pitch -3.06 deg) implies. initial_joints: the arm pose nearest (least squares) to the
# paper's initial pose (-10, -15, -65 mm, in the desired camera frame): 0.000 mm / 0.000 deg away.
# Placement and joints: `python -m socovs_ros.tools.joint_space_report --place`.
name: a255_exp1_translation
camera: {width: 640, height: 480, fx: 1395.92, fy: 1397.88, cx: 296.54, cy: 266.04}
target_points: [[0.015, 0.015, 0.0], [0.015, -0.015, 0.0], [-0.015, -0.015, 0.0], [-0.015, 0.015, 0.0]]
desired_pose: {xyz: [-0.0142, -0.00848, 0.17982], rpy_deg: [179.73, -3.06, -1.36]}
robot:
  model: ../robots/crs_a255.urdf
  base_link: base_link
  tip_link: tool0
  hand_eye: {xyz: [0.0, 0.0, 0.05], rpy_deg: [0.0, 0.0, 0.0]}
  target_in_base: {xyz: [0.35, 0.0, 0.0], rpy_deg: [0.3430, 3.0527, 90.6600]}
  initial_joints: [-0.04151, 0.51794, 0.01303, 1.03983, 1.54179]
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
