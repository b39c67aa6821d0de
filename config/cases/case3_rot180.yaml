# Case 3 of the paper: a pure rotation of (almost) 180 deg about the optical axis. Exactly 180 deg is
# a tie between turning either way (and makes IBVS's straight image lines meet at the centre), so 179 deg
# is used: IBVS still retreats (Chaumette's conundrum) until the camera is 20x its start distance away.
name: case3_rot180
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 179.0]}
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
