<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>teleop_sim</name>
  <version>0.1.0</version>
  <description>Simulated 1-DOF linear motor with operator and environment models, and the sim device node.</description>
  <maintainer email="teleop@example.org">teleop developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>teleop_core</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
