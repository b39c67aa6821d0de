# Case 6 of the paper: a pure 90 deg rotation about the optical axis with the paper's non-coplanar
# points (pose estimation switches from IPPE to SQPnP), starting 0.3 m further back than the goal.
# Why 0.3 m: SOCO (like PBVS) turns the points on circles here; from the goal's distance (1.5 m) the
# point at z = -0.1 (1.4 m from the camera, 252 px from the centre) passes 3.5 px from the border,
# where no 20 px dot is whole. Starting at 1.6 / 1.7 / 1.8 m the smallest margin is 12 / 19 / 26 px
# (socovs-sim, SOCO); 1.8 m leaves room for the loop's latency through ROS. SOCO, IBVS and PBVS all
# still converge; the camera path is then the 0.3 m approach.
name: case6_noncoplanar
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.125], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.1], [-0.25, -0.25, -0.1]]
desired_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [0.0, 0.0, -1.8], rpy_deg: [0.0, 0.0, 90.0]}
max_steps: 3000
noise_px: 0.0
seed: 0
controller:   # the controller node's parameters, by their names (docs/parameters.md)
  method: soco
  rate_hz: 10.0   # Δt = 0.1 s
  lambda: 0.99
  gain: 0.125
  alpha: -1.0
  converged_feature_px: 0.5
  converged_position_m: 0.001
  converged_rotation_deg: 0.1
target: {dot_diameter: 0.03, polarity: dark_on_light}
