<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>teleop_runtime</name>
  <version>0.1.0</version>
  <description>The rclpy layer of teleop: process session (start, spin, stop, teardown), parameter declarations, diagnostics, QoS of the topic contract.</description>
  <maintainer email="teleop@example.org">teleop developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>teleop_core</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
