# Case 4 of the paper: a pure rotation of (almost) 180 deg about the optical axis with the points near
# the image border (same 1.05 m distance and 10..500 px bounds as Case 2; 179 deg as in Case 3).
# IBVS retreats without end, PBVS loses the points, SOCO must retreat just enough to turn inside the bounds.
name: case4_rot180_border
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.0, 0.0, -1.05], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [0.0, 0.0, -1.05], rpy_deg: [0.0, 0.0, 179.0]}
dt: 0.1
max_steps: 3000
noise_px: 0.0
seed: 0
image_bounds: {min: [10.0, 10.0], max: [500.0, 500.0]}
convergence: {feature_px: 0.5, position_m: 0.001, rotation_deg: 0.1}
controller: {method: soco, lambda: 0.99, alpha: auto, gain: 0.125}
target: {dot_diameter: 0.02, polarity: dark_on_light}
