# Case 1 of the paper (section 5): a combination of translational and rotational camera motion.
# The paper gives no numerical poses; this initial pose (0.4 m sideways, 0.8 m further away, rotated
# 15/-10/45 deg) was chosen so that SOCO, IBVS and PBVS all converge inside the image, which makes
# the paths comparable (Figs. 4-6): SOCO's camera path ~ PBVS's, its image paths ~ IBVS's.
name: case1_general
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]
desired_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 0.0]}
initial_pose: {xyz: [-0.4, 0.0, -2.1], rpy_deg: [8.0, 6.0, 70.0]}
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
