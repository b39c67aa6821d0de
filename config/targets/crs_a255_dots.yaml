# The paper's experimental target (section 6, Fig. 18b): 4 coplanar circular dots on a 30 mm square,
# centres at (±15, ±15, 0) mm in the object frame, in the paper's order. Distinct diameters (ratio
# >= 1.14 between sizes) let the tracker tell the dots apart without a prior: with the Firefly MV
# (fx 1395.92 px) they are 22-36 px across at 0.25 m and 37-60 px at 0.15 m.
points:
  - [0.015, 0.015, 0.0]
  - [0.015, -0.015, 0.0]
  - [-0.015, -0.015, 0.0]
  - [-0.015, 0.015, 0.0]
dot_diameters: [0.0040, 0.0048, 0.0056, 0.0064]   # metres
polarity: dark_on_light
