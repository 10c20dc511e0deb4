<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rrr_ilc</name>
  <version>0.1.0</version>
  <description>Frequency-domain iterative learning control, reserved and empty today (planned: FRFs, ZPETC learning filter, robustness filter, the ILC node; issues #11, #12).</description>
  <maintainer email="maintainers@rrr-robot.invalid">RRR stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <!-- no code yet: it declares no dependencies until it imports something -->
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
