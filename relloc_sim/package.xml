<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>relloc_sim</name>
  <version>0.1.0</version>
  <description>Simulator, bag tools, dataset importers and evaluation for relloc: multi-robot scenarios with the thesis' sensor models, rosbag2 recording/replay, an offline runner and accuracy/consistency metrics.</description>
  <maintainer email="relloc-dev@example.com">relloc developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>relloc_msgs</exec_depend>
  <exec_depend>relloc_filters</exec_depend>
  <exec_depend>relloc_fuser</exec_depend>
  <exec_depend>relloc_sensor_driver</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags (bag reading/writing without the ROS runtime) has no rosdep key:
       it is pip-only, pinned in requirements.txt (scripts/setup.sh installs it). -->

  <test_depend>tf2_msgs</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-psutil</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
