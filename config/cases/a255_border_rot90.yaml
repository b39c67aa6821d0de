# A border case on the CRS-A255 in the spirit of the paper's Case 2: a pure 90 deg rotation about the
# optical axis with the points starting near the bounds of constraint (3.22). The camera looks at a
# 80 mm square on the table 0.40 m in front of the base, from 0.30 m, tilted 30 deg from the vertical
# (towards the base, so the tilt is reachable by the 5-DOF arm); at the start the square spans
# u 145..469, v 66..466 px (4 px inside the 10..470 px bounds). Tilted, the arm's range is not
# {ω_y = 0}: turning the waist turns the camera about the vertical, which has an ω_y component here.
# initial_joints: the desired arm pose with the tool roll turned 90 deg (exactly reachable).
name: a255_border_rot90
camera: {width: 640, height: 480, fx: 1395.92, fy: 1397.88, cx: 296.54, cy: 266.04}
target_points: [[0.04, 0.04, 0.0], [0.04, -0.04, 0.0], [-0.04, -0.04, 0.0], [-0.04, 0.04, 0.0]]
desired_pose: {xyz: [-0.15, 0.0, 0.259808], rpy_deg: [-150.0, 0.0, -90.0]}
robot:
  model: ../robots/crs_a255.urdf
  base_link: base_link
  tip_link: tool0
  hand_eye: {xyz: [0.0, 0.0, 0.05], rpy_deg: [0.0, 0.0, 0.0]}
  target_in_base: {xyz: [0.40, 0.013347, 0.0], rpy_deg: [0.0, 0.0, 1.9110]}
  initial_joints: [0.03335, 0.01285, 0.67305, 0.3613, 0.0]
max_steps: 3000
noise_px: 0.0
seed: 0
controller:   # the controller node's parameters, by their names (docs/parameters.md)
  method: soco
  space: joint
  rate_hz: 10.0   # Δt = 0.1 s
  lambda: 0.99
  gain: 0.125
  alpha: -1.0
  axis_mask: [true, true, true, true, false, true]   # the mask: camera space only
  image_bounds: [10.0, 10.0, 630.0, 470.0]
  converged_feature_px: 0.5
  converged_position_m: 0.0005
  converged_rotation_deg: 0.1
  joint_limit_margin: 0.02
# 4 mm dots: 19 px at the start, so the dot nearest the lower edge is whole (8 mm dots, 37 px wide, were cut
# by the image edge and the tracker rightly reported them lost: the loop through ROS never started).
target: {dot_diameter: 0.004, polarity: dark_on_light}
