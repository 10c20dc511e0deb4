<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrr_trajectory</name>
  <version>0.1.0</version>
  <description>Operational-space tip trajectories: start-up segment, circles, writing task (exciting trajectories: planned, issue #10).</description>
  <maintainer email="maintainers@rrr-robot.invalid">RRR stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip: Hershey-Fonts, no rosdep key (checked ros/rosdistro rosdep/python.yaml and
       base.yaml @8468e88, 2026-08-22; named like rosdep's pip keys): give rosdep install
       this key in skip-keys, then pip install Hershey-Fonts (README) -->
  <exec_depend>python3-hershey-fonts-pip</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rrr_common</exec_depend>
  <exec_depend>rrr_kinematics</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
