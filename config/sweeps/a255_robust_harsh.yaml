# Robust against nominal joint-space SOCO on the CRS-A255 (issue #15 part 3), every error large at
# once: 100 random tasks (docs/robustness.md: robust SOCO holds the bounds and stalls at them).
# Every task: a255_border_rot90 (from `base`): the 80 mm square 0.30 m away, tilted 30 deg, the tool
# roll turned 90 deg from the goal, the points starting a few px inside the 10 px bounds of (3.22), the
# ideal drive, joint space, 10 Hz. The start: every joint of the case's initial_joints moved by up to
# +-0.03 rad (redrawn until the points are inside the bounds and the joints 0.02 rad inside their
# ranges). The controller believes fx, fy within +-2% and cx, cy within +-5 px of the truth (depth
# errors follow from the pose estimated with these intrinsics), a hand-eye off by up to 1 deg (about a
# random axis) and 3 mm (along one), joint positions off by up to +-0.005 rad each; uniform pixel noise
# up to `noise_px`; every command acts up to 50 ms (half a tick) late. Robust SOCO's bounds cover all
# of it. λ = 0.95 (and max_steps 600) as robustness_1000: 142 ticks on the case without errors.
name: a255_robust_harsh
tasks: 100
seed: 2027
base: ../cases/a255_border_rot90.yaml
max_steps: 600
controller: {lambda: 0.95}
methods:
  nominal: {method: soco}
  robust: {method: soco, uncertainty_focal_rel: 0.02, uncertainty_principal_px: 5.0,
           uncertainty_depth_rel: 0.1, uncertainty_noise_px: 0.5, uncertainty_latency_s: 0.05,
           uncertainty_hand_eye_deg: 1.0, uncertainty_hand_eye_m: 0.003, uncertainty_joint_rad: 0.005}
draw:
  joint_start_rad: 0.03
  start_margin_px: [1.0, 8.0]
  focal_rel: 0.02
  principal_px: 5.0
  noise_px: [0.0, 0.5]
  latency_s: [0.0, 0.05]
  hand_eye_deg: 1.0
  hand_eye_m: 0.003
  joint_offset_rad: 0.005
