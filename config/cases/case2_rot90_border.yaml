# Case 2 of the paper: a pure 90 deg rotation about the optical axis with the initial and desired
# image points close to the image border. At 1.025 m the +-0.25 m square spans 11.1..498.9 px, 1.1 px
# inside the 10..500 px bounds of constraint (3.22) on every side: the camera is 1 mm off the axis so
# that the square is centred on the bounds (255 px), which are not centred on the principal point (256).
# PBVS turns the points on circles through the corners and loses them; IBVS moves them on straight
# lines (along the square's edges); SOCO keeps them inside.
# Why the points start at the bounds (through ROS): SOCO's constraint (3.22) predicts one tick ahead, and
# the loop's first command acts for about 3 ticks (camera -> tracker -> controller -> robot latency), so
# the points overshoot the bounds by about twice the room they had at the start (from 18 px at 1.05 m:
# 3.5 px from the border, and the dots were lost). With 1 px of room SOCO retreats from the first tick.
# Dots: 10 mm (9.8 px at 1.025 m, 6.9 px at the largest retreat, 1.44 m): a dot whose centre is 10 px
# inside the image is whole and measurable (the tracker needs radius + 2.5 px), and detection is
# reliable down to 6 px.
name: case2_rot90_border
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.001, 0.001, -1.025], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [-0.001, 0.001, -1.025], rpy_deg: [0.0, 0.0, 90.0]}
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
