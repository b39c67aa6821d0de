# Case 8 of the paper: pure translation along the optical axis (from 2.5 m to 1.5 m in front of the
# target) with Case 7's +-2 px noise and miscalibrated intrinsics. Convergence is judged on the true,
# noise-free state, with thresholds sized to the noise as in Case 7.
name: case8_noisy_translation
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
controller_camera: {fx: 850.0, fy: 1150.0, cx: 230.0, cy: 276.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [0.0, 0.0, -2.5], rpy_deg: [0.0, 0.0, 0.0]}
dt: 0.1
max_steps: 6000
noise_px: 2.0
seed: 0
convergence: {feature_px: 2.0, position_m: 0.02, rotation_deg: 1.0}
controller: {method: soco, lambda: 0.99, alpha: auto, gain: 0.125}
target: {dot_diameter: 0.03, polarity: dark_on_light}
