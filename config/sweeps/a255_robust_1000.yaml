# Robust against nominal joint-space SOCO on the CRS-A255 (issue #15 part 3), 1,000 random tasks, with
# the errors left after a calibration (docs/real_robot.md): every task is a255_border_rot90 (from
# `base`): the 80 mm square 0.30 m away, tilted 30 deg, the tool roll turned 90 deg from the goal, the
# points starting 1-8 px inside the 10 px bounds of (3.22), the ideal drive, joint space, 10 Hz. The
# start: every joint of the case's initial_joints moved by up to +-0.03 rad (redrawn until the points
# are inside the bounds and the joints 0.02 rad inside their ranges). The controller believes fx, fy
# within +-1% and cx, cy within +-2 px of the truth (depth errors follow from the pose estimated with
# these intrinsics), a hand-eye off by up to 0.5 deg (about a random axis) and 2 mm (along one), joint
# positions off by up to +-0.002 rad each; uniform pixel noise up to `noise_px`; every command acts up
# to 20 ms late. Robust SOCO's bounds cover all of it. λ = 0.95 and max_steps 600, as robustness_1000.
# a255_robust_harsh.yaml draws larger errors (2%, 5 px, 1 deg / 3 mm, 5 mrad, 50 ms).
name: a255_robust_1000
tasks: 1000
seed: 2027
base: ../cases/a255_border_rot90.yaml
max_steps: 600
controller: {lambda: 0.95}
methods:
  nominal: {method: soco}
  robust: {method: soco, uncertainty_focal_rel: 0.01, uncertainty_principal_px: 2.0,
           uncertainty_depth_rel: 0.05, uncertainty_noise_px: 0.3, uncertainty_latency_s: 0.02,
           uncertainty_hand_eye_deg: 0.5, uncertainty_hand_eye_m: 0.002, uncertainty_joint_rad: 0.002}
draw:
  joint_start_rad: 0.03
  start_margin_px: [1.0, 8.0]
  focal_rel: 0.01
  principal_px: 2.0
  noise_px: [0.0, 0.3]
  latency_s: [0.0, 0.02]
  hand_eye_deg: 0.5
  hand_eye_m: 0.002
  joint_offset_rad: 0.002
