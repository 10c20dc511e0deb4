<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrr_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the RRR node graph as processes, trial runner and the simulated demo job.</description>
  <maintainer email="maintainers@rrr-robot.invalid">RRR stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <!-- rrr_sim: its plant_node is started by the graph (bringup.yaml); the other rrr_* are
       imported too -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- import rosbags: pip rosbags, rosdep pip key (ros/rosdistro rosdep/python.yaml @8468e88) -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rrr_common</exec_depend>
  <exec_depend>rrr_control</exec_depend>
  <exec_depend>rrr_kinematics</exec_depend>
  <exec_depend>rrr_sim</exec_depend>
  <exec_depend>rrr_trajectory</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
