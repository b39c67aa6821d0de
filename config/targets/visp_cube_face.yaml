# One face of the cube of ViSP's `cube` image sequence (visp-images, see ../shared/real/README.md): 12
# equal white dots on a black square, 4 on each side with the corners shared, in order clockwise from
# the top-left corner as the first frame shows it. The scale is not known (it changes no pixel result):
# a spacing of 20 mm is assumed. The diameter is measured on the 80 frames: the dots' coverage areas
# mapped into the face's plane by the homography of their 12 centres give 0.440 x the spacing (median;
# 10-90 %: 0.432-0.448), so 8.8 mm.
points:
  - [-0.030, -0.030, 0.0]
  - [-0.010, -0.030, 0.0]
  - [0.010, -0.030, 0.0]
  - [0.030, -0.030, 0.0]
  - [0.030, -0.010, 0.0]
  - [0.030, 0.010, 0.0]
  - [0.030, 0.030, 0.0]
  - [0.010, 0.030, 0.0]
  - [-0.010, 0.030, 0.0]
  - [-0.030, 0.030, 0.0]
  - [-0.030, 0.010, 0.0]
  - [-0.030, -0.010, 0.0]
dot_diameter: 0.0088   # metres
polarity: light_on_dark
