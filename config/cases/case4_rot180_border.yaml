# Case 4 of the paper: a pure rotation of (almost) 180 deg about the optical axis with the points near
# the image border (179 deg as in Case 3; the 10..500 px bounds of Case 2). At 1.042 m the square turned
# by 179 deg spans 11.0..499.1 px, 1 px inside the bounds (as in Case 2, so that SOCO retreats from the
# first tick through ROS), the desired image 15.1..494.9 px; the camera is 1 mm off the axis so that the
# square is centred on the bounds. Dots of 10 mm as in Case 2.
# IBVS retreats without end, PBVS loses the points, SOCO must retreat just enough to turn inside the bounds.
name: case4_rot180_border
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.001, 0.001, -1.042], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [-0.001, -0.001, -1.042], rpy_deg: [0.0, 0.0, 179.0]}
max_steps: 3000
noise_px: 0.0
seed: 0
controller:   # the controller node's parameters, by their names (docs/parameters.md)
  method: soco
  rate_hz: 10.0   # Δt = 0.1 s
  lambda: 0.99
  gain: 0.125
  alpha: -1.0
  image_bounds: [10.0, 10.0, 500.0, 500.0]
  converged_feature_px: 0.5
  converged_position_m: 0.001
  converged_rotation_deg: 0.1
target: {dot_diameter: 0.010, polarity: dark_on_light}
