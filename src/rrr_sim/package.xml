<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrr_sim</name>
  <version>0.1.0</version>
  <description>Simulated RRR robot plant: rigid-body dynamics, friction, base flexibility, delay, encoders, homing sensors.</description>
  <maintainer email="maintainers@rrr-robot.invalid">RRR stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- import pinocchio: the ROS package ros-jazzy-pinocchio (pip: pin) -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rrr_common</exec_depend>
  <exec_depend>rrr_kinematics</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
