# Case 2 of the paper: a pure 90 deg rotation about the optical axis with the initial and desired
# image points close to the image border. At 1.05 m the +-0.25 m square spans 18..494 px (14..498 px turned by 1 deg), just inside
# the 10..500 px bounds of constraint (3.22). PBVS turns the points on circles through the corners and
# loses them; IBVS moves them on straight lines (along the square's edges); SOCO keeps them inside.
name: case2_rot90_border
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.0, 0.0, -1.05], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [0.0, 0.0, -1.05], rpy_deg: [0.0, 0.0, 90.0]}
dt: 0.1
max_steps: 3000
noise_px: 0.0
seed: 0
image_bounds: {min: [10.0, 10.0], max: [500.0, 500.0]}
convergence: {feature_px: 0.5, position_m: 0.001, rotation_deg: 0.1}
controller: {method: soco, lambda: 0.99, alpha: auto, gain: 0.125}
target: {dot_diameter: 0.02, polarity: dark_on_light}
