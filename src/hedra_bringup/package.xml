<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hedra_bringup</name>
  <version>0.1.0</version>
  <description>Launch files, bringup configs, one-process runner and demo of the HEDRA arm.</description>
  <maintainer email="hedra-dev@example.com">HEDRA developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>hedra_common</exec_depend>
  <exec_depend>hedra_msgs</exec_depend>
  <exec_depend>hedra_ik</exec_depend>
  <exec_depend>hedra_driver</exec_depend>
  <exec_depend>hedra_gripper</exec_depend>
  <exec_depend>hedra_sim</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/hedra.launch.py only (system ROS install; not on PyPI) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- Recording (MCAP) and the live view: from PyPI (requirements.txt: mcap,
       mcap-ros2-support, viser); no rosdep keys for them. -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
