<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mira_bringup</name>
  <version>0.1.0</version>
  <description>Parameters, launch files and a process launcher for the MIRA cell.</description>
  <maintainer email="mira-cell@example.com">MIRA cell team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>mira_sim_bridge</exec_depend>
  <exec_depend>mira_perception</exec_depend>
  <exec_depend>mira_policy</exec_depend>
  <exec_depend>mira_executor</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
