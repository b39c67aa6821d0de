# Experiment 1 of the paper (exp1_translation.yaml: the same camera, poses, gains and convergence
# thresholds) with one fiducial marker as the target instead of the four dots: an AprilTag tag36h11,
# id 8, its black square 30 mm across, so that its 4 outer corners are at the dots' +-15 mm. The target
# points are the corners in the marker's order (vision.fiducial: top-left, top-right, bottom-right,
# bottom-left as printed; tag frame x right, y up, z out of the print towards the camera). At the
# desired pose (0.18 m) the square is about 230 px across and its quiet zone stays in the image.
#   make demo CASE=exp1_translation_apriltag
#   socovs-target print config/cases/exp1_translation_apriltag.yaml
name: exp1_translation_apriltag
camera: {width: 640, height: 480, fx: 1395.92, fy: 1397.88, cx: 296.54, cy: 266.04}
target_points: [[-0.015, 0.015, 0.0], [0.015, 0.015, 0.0], [0.015, -0.015, 0.0], [-0.015, -0.015, 0.0]]
desired_pose: {xyz: [-0.0142, -0.00848, 0.17982], rpy_deg: [179.73, -3.06, -1.36]}
initial_pose_in_desired: {xyz: [-0.010, -0.015, -0.065], rpy_deg: [0.0, 0.0, 0.0]}
max_steps: 3000
noise_px: 0.0
seed: 0
controller:   # the controller node's parameters, by their names (docs/parameters.md)
  method: soco
  rate_hz: 5.0   # Δt = 0.2 s
  lambda: 0.975
  gain: 0.075
  alpha: -1.0
  converged_feature_px: 0.5
  converged_position_m: 0.0005
  converged_rotation_deg: 0.1
target: {fiducial: {family: apriltag_36h11, id: 8, size: 0.030}}
