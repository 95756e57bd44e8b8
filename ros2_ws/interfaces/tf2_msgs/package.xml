<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.19</version>
  <description>
    tf2_msgs of ROS 2 Jazzy (messages and services of tf2), built from its interface definitions
    where no binary package of it can be installed (a PyPI-only ROS 2). A ROS 2 distribution's own
    tf2_msgs takes its place wherever there is one.
  </description>
  <maintainer email="maintainers@sonar-fusion.org">sonar-fusion maintainers</maintainer>
  <license>BSD-3-Clause</license>
  <url type="website">https://github.com/ros2/geometry2</url>
  <author>Eitan Marder-Eppstein</author>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
