# The simulation target: 4 coplanar points on a 0.5 m square (±0.25 m), in the order of the
# simulation cases' target_points. With the simulation camera (f·k = 1000 px) the dots are 40-61 px
# across at 1.5 m; distinct diameters (ratio 1.15) let the tracker order them without a prior.
points:
  - [0.25, -0.25, 0.0]
  - [0.25, 0.25, 0.0]
  - [-0.25, 0.25, 0.0]
  - [-0.25, -0.25, 0.0]
dot_diameters: [0.060, 0.069, 0.079, 0.091]   # metres
polarity: dark_on_light
