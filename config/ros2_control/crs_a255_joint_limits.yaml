# Joint limits of the CRS-A255 in ros2_control's joint_limits format (joint_limits_interface; MoveIt
# reads the same keys under robot_description_planning). The values are the URDF's <limit> tags
# (config/robots/crs_a255.urdf: ranges NOMINAL, speeds from the A255 user guide);
# test/test_ros2_control_static.py checks that the two agree. No acceleration limits are published for
# the A255: the max_acceleration values below are NOMINAL servoing limits (not from a datasheet), chosen
# well below what the drives reach (full speed in ~1 s on every joint): 2 rad/s² on the three major axes,
# 4 on the wrist pitch, 8 on the tool roll. The controller keeps |q̇ₖ - q̇ₖ₋₁| <= max_acceleration Δt and
# brakes at them before each range (joint_limits_file, scenario robot.joint_limits; core.joint_limits).
joint_limits:
  waist:
    has_position_limits: true
    min_position: -3.0543
    max_position: 3.0543
    has_velocity_limits: true
    max_velocity: 3.67
    has_acceleration_limits: true
    max_acceleration: 2.0
    has_effort_limits: true
    max_effort: 6.4
  shoulder:
    has_position_limits: true
    min_position: -0.1745
    max_position: 1.9199
    has_velocity_limits: true
    max_velocity: 3.67
    has_acceleration_limits: true
    max_acceleration: 2.0
    has_effort_limits: true
    max_effort: 6.4
  elbow:
    has_position_limits: true
    min_position: -2.1817
    max_position: 1.0472
    has_velocity_limits: true
    max_velocity: 3.67
    has_acceleration_limits: true
    max_acceleration: 2.0
    has_effort_limits: true
    max_effort: 6.4
  wrist_pitch:
    has_position_limits: true
    min_position: -1.9199
    max_position: 1.9199
    has_velocity_limits: true
    max_velocity: 11.8
    has_acceleration_limits: true
    max_acceleration: 4.0
    has_effort_limits: true
    max_effort: 1.4
  tool_roll:
    has_position_limits: true
    min_position: -3.1416
    max_position: 3.1416
    has_velocity_limits: true
    max_velocity: 23.6
    has_acceleration_limits: true
    max_acceleration: 8.0
    has_effort_limits: true
    max_effort: 0.71
