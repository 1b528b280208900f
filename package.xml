<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vtdp_ros</name>
  <version>0.1.0</version>
  <description>Gentle manipulation from VLM-planned force-aware atomic skills, distilled into a
    visual-tactile point-cloud diffusion policy (VT-DP), as a ROS 2 Jazzy node graph for a UR5 with
    two GelSight Mini pads and a RealSense D415, in PyBullet simulation or on hardware.</description>
  <maintainer email="maintainers@vtdp.invalid">VT-DP maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
