# The intrinsics ViSP's own examples assume for its 384x288 image sequences (no calibration ships with
# them): px = py = 600, u0 = 192, v0 = 144, no distortion. An assumption, about 10 % off at worst.
image_width: 384
image_height: 288
camera_name: visp_384x288
camera_matrix: {rows: 3, cols: 3, data: [600.0, 0.0, 192.0, 0.0, 600.0, 144.0, 0.0, 0.0, 1.0]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0.0, 0.0, 0.0, 0.0, 0.0]}
rectification_matrix: {rows: 3, cols: 3, data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]}
projection_matrix: {rows: 3, cols: 4, data: [600.0, 0.0, 192.0, 0.0, 0.0, 600.0, 144.0, 0.0, 0.0, 0.0, 1.0, 0.0]}
