# The border case a255_border_rot90 placed farther: the 80 mm square 0.45 m in front of the base (the
# camera 0.30 m from it, tilted 30 deg from the vertical, towards the base), where the shoulder has
# 0.37 rad of room above its lower limit at the desired pose instead of 0.19. The start: the desired
# arm pose with the tool roll turned 90 deg (exactly reachable); the points start 4 px inside the
# 10..470 px bounds. Joint space needs none of that room's last 0.1 rad; the executed camera twist
# still drives the shoulder past its range (docs/joint_space.md).
name: a255_border_rot90_far
camera: {width: 640, height: 480, fx: 1395.92, fy: 1397.88, cx: 296.54, cy: 266.04}
target_points: [[0.04, 0.04, 0.0], [0.04, -0.04, 0.0], [-0.04, -0.04, 0.0], [-0.04, 0.04, 0.0]]
desired_pose: {xyz: [-0.15, 0.0, 0.259808], rpy_deg: [-150.0, 0.0, -90.0]}
robot:
  model: ../robots/crs_a255.urdf
  base_link: base_link
  tip_link: tool0
  hand_eye: {xyz: [0.0, 0.0, 0.05], rpy_deg: [0.0, 0.0, 0.0]}
  target_in_base: {xyz: [0.45, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}
  initial_joints: [0.0, 0.19499, 0.46676, 0.38544, 0.0]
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
