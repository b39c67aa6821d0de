# Case 5 of the paper: a configuration where classical IBVS (current L, the shipped default) stops in
# a local minimum: zero velocity (|v| ~ 1e-15) with about 30 px of image error, the camera about 3 m and
# 96 deg away from the desired pose (L^T e = 0 with the true depths: a real local minimum, not a
# pose-estimation artefact).
# Found by `socovs-compare --search-case5` (seeded sweep, see docs/reproduction.md): with the
# fronto-parallel desired pose of Cases 1-4 no stall was found; with tilted desired views (the camera
# looking at the target from the side) IBVS stalls in about one run in five. This is the first stall of
# the sweep, rounded (it still stalls after rounding). PBVS loses the points at once; SOCO converges.
name: case5_ibvs_local_minimum
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [-0.06, -1.5, -1.24], rpy_deg: [-13.0, -51.0, -79.0]}
initial_pose: {xyz: [-0.05, 0.69, -1.84], rpy_deg: [18.0, -13.0, 40.0]}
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
