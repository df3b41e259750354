<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>teleop_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up: the teleop CLI, offline closed-loop runner and scenarios, launch-free graph harness, parameter files, bag record/replay.</description>
  <maintainer email="teleop@example.org">teleop developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>teleop_core</exec_depend>
  <exec_depend>teleop_sim</exec_depend>
  <exec_depend>teleop_master</exec_depend>
  <exec_depend>teleop_slave</exec_depend>
  <exec_depend>teleop_channel</exec_depend>
  <exec_depend>teleop_estimator</exec_depend>
  <exec_depend>teleop_hardware</exec_depend>
  <exec_depend>rclpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
