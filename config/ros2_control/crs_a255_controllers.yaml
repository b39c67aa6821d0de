# ros2_control for the CRS-A255 (config/robots/crs_a255.urdf, its <ros2_control> section): the
# controller_manager, the joint_state_broadcaster and the JointGroupVelocityController that takes
# visual_servo_controller's joint velocities (through command_watchdog) on
# forward_velocity_controller/commands. `/**/name` matches the node in any namespace (launch
# argument `namespace`). Start them with launch/socovs_real.launch.py, or by hand:
#   ros2 run controller_manager ros2_control_node --ros-args --params-file THIS_FILE
#   ros2 run controller_manager spawner joint_state_broadcaster forward_velocity_controller
/**/controller_manager:
  ros__parameters:
    update_rate: 100               # Hz; joint_states at this rate (the servo reads them at 30 Hz)
    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster
    forward_velocity_controller:
      type: velocity_controllers/JointGroupVelocityController

/**/joint_state_broadcaster:
  ros__parameters:
    # exactly the chain's joints: visual_servo_controller refuses a joint_states with more (a gripper's)
    joints: [waist, shoulder, elbow, wrist_pitch, tool_roll]
    interfaces: [position, velocity]

/**/forward_velocity_controller:
  ros__parameters:
    # the command order: the chain base_link -> tool0 of the URDF, as visual_servo_controller publishes
    joints: [waist, shoulder, elbow, wrist_pitch, tool_roll]
