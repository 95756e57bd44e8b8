<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sonar_fusion_experiments</name>
  <version>0.1.0</version>
  <description>The paper's experiment harness (Table 1, the live demo, start/goal pairs, fuse_world) and the launch file and views that start the simulator, a mapper and a planner together.</description>
  <maintainer email="maintainers@sonar-fusion.org">sonar-fusion maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sonar_fusion_common</exec_depend>
  <exec_depend>sonar_sim</exec_depend>
  <exec_depend>fusion_mapper</exec_depend>
  <exec_depend>astar_planner</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
