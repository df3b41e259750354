<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>teleop_core</name>
  <version>0.1.0</version>
  <description>ROS-free building blocks: device parameters, control blocks, contact models, estimators, delay models, bag I/O, the topic contract.</description>
  <maintainer email="teleop@example.org">teleop developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
