# Point Grey Firefly MV, 640x480, as calibrated in the paper (section 6): u0 = 296.54, v0 = 266.04,
# fk_u = 1395.92, fk_v = 1397.88 (f = 8.3 mm). The paper gives no distortion coefficients: zeros here;
# replace them by your own calibration (ROS camera_calibration format, monocular).
image_width: 640
image_height: 480
camera_name: firefly_mv
camera_matrix:
  rows: 3
  cols: 3
  data: [1395.92, 0.0, 296.54, 0.0, 1397.88, 266.04, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [1395.92, 0.0, 296.54, 0.0, 0.0, 1397.88, 266.04, 0.0, 0.0, 0.0, 1.0, 0.0]
