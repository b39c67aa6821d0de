# Case 7 of the paper: Case 1's task (same poses) with uniform noise in [-2, +2] px on every image
# coordinate at every tick and a miscalibrated controller: it believes fk 850/1150 and a principal
# point (230, 276) while the true camera has 1000/1000 and (256, 256). Teaching by showing: s* is the
# noise-free image the TRUE camera sees at the desired pose; P* and Z* are estimated from it with the
# believed intrinsics, exactly as the current pose and depths are at every tick.
# Convergence is judged on the true, noise-free features and pose, with thresholds sized to the noise
# (the residual jitter of the true state with +-2 px measurement noise is about 1 px, 2 mm, 0.2 deg).
name: case7_noisy_miscalibrated
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
controller_camera: {fx: 850.0, fy: 1150.0, cx: 230.0, cy: 276.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [-0.4, 0.0, -2.1], rpy_deg: [8.0, 6.0, 70.0]}
max_steps: 6000
noise_px: 2.0
seed: 0
controller:   # the controller node's parameters, by their names (docs/parameters.md)
  method: soco
  rate_hz: 10.0   # Δt = 0.1 s
  lambda: 0.99
  gain: 0.125
  alpha: -1.0
  converged_feature_px: 2.0
  converged_position_m: 0.02
  converged_rotation_deg: 1.0
target: {dot_diameter: 0.03, polarity: dark_on_light}
