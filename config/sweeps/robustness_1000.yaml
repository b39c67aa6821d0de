# The Monte Carlo study of docs/robustness.md (issue #9): 1,000 random border tasks, four methods.
# Every task: the paper's camera (1000 px, 512x512) and +-0.25 m square (from `base`), the 10..500 px
# bounds of (3.22); the goal straight above the target with its image `goal_margin_px` inside the
# bounds; the start turned about the optical axis by up to +-180 deg, tilted by up to +-8 deg in roll
# and pitch, moved by up to +-5 cm sideways, at the depth that puts its image `start_margin_px` inside
# the bounds (near the border); the controller believes fx, fy within +-10% and cx, cy within +-20 px
# of the truth (depth errors follow from the pose estimated with these intrinsics), uniform pixel noise
# up to `noise_px`, and the loop's commands act 33 ms late. Robust SOCO's model covers all of it.
# λ = 0.95 (and max_steps 600) keeps the study to minutes on 2 cores; IBVS/PBVS keep gain 0.125.
name: robustness_1000
tasks: 1000
seed: 2026
base: ../cases/case2_rot90_border.yaml
max_steps: 600
controller: {lambda: 0.95, gain: 0.125}
methods:
  nominal SOCO: {method: soco}
  robust SOCO: {method: soco, uncertainty_focal_rel: 0.1, uncertainty_principal_px: 20.0,
                uncertainty_depth_rel: 0.2, uncertainty_noise_px: 1.0, uncertainty_latency_s: 0.033}
  IBVS: {method: ibvs}
  PBVS: {method: pbvs}
draw:
  rotation_deg: 180
  tilt_deg: 8
  translation_m: 0.05
  start_margin_px: [1.0, 30.0]
  goal_margin_px: [2.0, 30.0]
  focal_rel: 0.1
  principal_px: 20.0
  noise_px: [0.0, 1.0]
  latency_s: 0.033
