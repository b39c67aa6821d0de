<?xml version="1.0"?>
<!--
  CRS Robotics A255, 5-DOF articulated arm (waist, shoulder, elbow, wrist pitch, tool roll).

  Joint speed limits: A255 Robot Arm User Guide (UMI-33-255-A, 99-04-23), "Joint Speeds at 100%
  Program Speed": waist, shoulder, elbow 3.67 rad/s; wrist pitch 11.8 rad/s; tool roll 23.6 rad/s.

  NOMINAL (not from the guide): the searchable copy of the guide gave the speed and torque tables
  but not the dimensions or ranges of motion, so the geometry and the ranges below are nominal
  values, to be replaced by the specification chapter's figures or a calibration:
    base plane to shoulder axis 0.254 m, shoulder to elbow 0.254 m, elbow to wrist pitch 0.254 m
    (the 10-inch links the A255 is known for), wrist pitch axis to tool flange 0.0508 m. Check against
    the published technical specifications (reach 559 mm [22 in], joint 1 axis to tool flange):
    0.254 + 0.254 + 0.0508 = 0.5588 m, the reach of this model stretched out (shoulder 90, elbow -90 deg);
    ranges waist +-175 deg, shoulder -10..+110 deg, elbow -125..+60 deg, wrist pitch +-110 deg,
    tool roll +-180 deg.

  Zero pose of this model: upper arm vertical, forearm and tool horizontal along +x of base_link
  (z up). Shoulder, elbow and wrist pitch turn about +y: positive lowers the arm forward. tool0 has
  its z axis along the tool roll axis (out of the flange), its x axis down at the zero pose.
-->
<robot name="crs_a255">
  <link name="base_link"/>
  <link name="waist_link"/>
  <link name="upper_arm_link"/>
  <link name="forearm_link"/>
  <link name="wrist_link"/>
  <link name="flange_link"/>
  <link name="tool0"/>

  <joint name="waist" type="revolute">
    <parent link="base_link"/>
    <child link="waist_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543" upper="3.0543" velocity="3.67" effort="6.4"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <parent link="waist_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.254" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.1745" upper="1.9199" velocity="3.67" effort="6.4"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 0 0.254" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1817" upper="1.0472" velocity="3.67" effort="6.4"/>
  </joint>
  <joint name="wrist_pitch" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_link"/>
    <origin xyz="0.254 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9199" upper="1.9199" velocity="11.8" effort="1.4"/>
  </joint>
  <joint name="tool_roll" type="revolute">
    <parent link="wrist_link"/>
    <child link="flange_link"/>
    <origin xyz="0.0508 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.1416" upper="3.1416" velocity="23.6" effort="0.71"/>
  </joint>
  <joint name="tool0_fixed" type="fixed">
    <parent link="flange_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>

  <!--
    ros2_control (config/ros2_control/crs_a255_controllers.yaml): velocity commands, position and
    velocity states, one <joint> per joint of the chain in the command order.
    HARDWARE SLOT: mock_components/GenericSystem is fake hardware (it integrates the velocity command,
    calculate_dynamics). For the real arm, replace the <plugin> line by your A255 driver's
    hardware_interface plugin and add its <param>s (port, ...), or start launch/socovs_real.launch.py
    with hardware_plugin:=<your plugin>, which substitutes that line. The initial positions (fake
    hardware only) are the a255_exp3_rot60 case's initial_joints: the camera above its target.
  -->
  <ros2_control name="crs_a255" type="system">
    <hardware>
      <plugin>mock_components/GenericSystem</plugin>
      <param name="calculate_dynamics">true</param>
    </hardware>
    <joint name="waist">
      <command_interface name="velocity">
        <param name="min">-3.67</param>
        <param name="max">3.67</param>
      </command_interface>
      <state_interface name="position">
        <param name="initial_value">0.01568</param>
      </state_interface>
      <state_interface name="velocity"/>
    </joint>
    <joint name="shoulder">
      <command_interface name="velocity">
        <param name="min">-3.67</param>
        <param name="max">3.67</param>
      </command_interface>
      <state_interface name="position">
        <param name="initial_value">0.6593</param>
      </state_interface>
      <state_interface name="velocity"/>
    </joint>
    <joint name="elbow">
      <command_interface name="velocity">
        <param name="min">-3.67</param>
        <param name="max">3.67</param>
      </command_interface>
      <state_interface name="position">
        <param name="initial_value">-0.08455</param>
      </state_interface>
      <state_interface name="velocity"/>
    </joint>
    <joint name="wrist_pitch">
      <command_interface name="velocity">
        <param name="min">-11.8</param>
        <param name="max">11.8</param>
      </command_interface>
      <state_interface name="position">
        <param name="initial_value">0.99605</param>
      </state_interface>
      <state_interface name="velocity"/>
    </joint>
    <joint name="tool_roll">
      <command_interface name="velocity">
        <param name="min">-23.6</param>
        <param name="max">23.6</param>
      </command_interface>
      <state_interface name="position">
        <param name="initial_value">2.64511</param>
      </state_interface>
      <state_interface name="velocity"/>
    </joint>
  </ros2_control>
</robot>
