<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrr_control</name>
  <version>0.1.0</version>
  <description>Computed-torque control with PD or H-infinity feedback, state estimation, homing, the torque-level PD of the identification trials, model selection (identified | nominal | plant_truth).</description>
  <maintainer email="maintainers@rrr-robot.invalid">RRR stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- import control: pip python-control, rosdep pip key (ros/rosdistro rosdep/python.yaml @8468e88) -->
  <exec_depend>python-control-pip</exec_depend>
  <!-- import slycot: pip slycot, rosdep pip key (ros/rosdistro rosdep/python.yaml @8468e88) -->
  <exec_depend>python-slycot-pip</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rrr_common</exec_depend>
  <exec_depend>rrr_kinematics</exec_depend>
  <!-- rrr_sim.truth: controller_node.model_params = plant_truth (evaluation only, lazy import) -->
  <exec_depend>rrr_sim</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
