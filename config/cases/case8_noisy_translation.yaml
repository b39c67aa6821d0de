# Case 8 of the paper: pure translation along the optical axis (from 2.5 m to 1.5 m in front of the
# target) with Case 7's +-2 px noise and miscalibrated intrinsics. Convergence is judged on the true,
# noise-free state, with thresholds sized to the noise as in Case 7.
name: case8_noisy_translation
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
controller_camera: {fx: 850.0, fy: 1150.0, cx: 230.0, cy: 276.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [0.0, 0.0, -2.5], rpy_deg: [0.0, 0.0, 0.0]}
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
