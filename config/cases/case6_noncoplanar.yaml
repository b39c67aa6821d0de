# Case 6 of the paper: a pure 90 deg rotation about the optical axis with the paper's non-coplanar
# points (pose estimation switches from IPPE to SQPnP).
name: case6_noncoplanar
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.125], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.1], [-0.25, -0.25, -0.1]]
desired_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 90.0]}
dt: 0.1
max_steps: 3000
noise_px: 0.0
seed: 0
convergence: {feature_px: 0.5, position_m: 0.001, rotation_deg: 0.1}
controller: {method: soco, lambda: 0.99, alpha: auto, gain: 0.125}
target: {dot_diameter: 0.03, polarity: dark_on_light}
