<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>socovs_ros</name>
  <version>0.1.0</version>
  <description>
    Visual servoing of an eye-in-hand arm by second-order conic optimization (SOCO,
    Nematollahi, Vakanski and Janabi-Sharifi), with IBVS and PBVS baselines, a dot-target
    feature tracker and a mock camera/robot. The Clarabel solver and the rosbags reader
    (socovs-track --bag) are pip dependencies (pip install clarabel rosbags); they have no
    rosdep key.
  </description>
  <maintainer email="socovs@example.com">socovs_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-cryptography</exec_depend>
  <!-- clarabel: pip install clarabel (no rosdep key) -->
  <!-- rosbags (socovs-demo's rosbag2 recording): pip install rosbags (not declared as a rosdep key here) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
