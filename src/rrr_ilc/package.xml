<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrr_ilc</name>
  <version>0.1.0</version>
  <description>Learning over repeated trials: identification of the dynamic model (batch adaptive law, least squares, session folders), frequency-domain ILC (FRFs, ZPETC learning filters, robustness filters, the learning law and its guard), the ILC coordinator node ilc_node and the commands rrr-identify, rrr-frf, rrr-ilc-design, rrr-learn and the main job rrr-main.</description>
  <maintainer email="maintainers@rrr-robot.invalid">RRR stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rrr_common</exec_depend>
  <exec_depend>rrr_kinematics</exec_depend>
  <exec_depend>rrr_control</exec_depend>
  <exec_depend>rrr_sim</exec_depend>
  <exec_depend>rrr_trajectory</exec_depend>
  <exec_depend>rrr_bringup</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
