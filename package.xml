<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ckcm_ros</name>
  <version>0.1.0</version>
  <description>6-DOF closed-kinematic-chain (Stewart-platform) end-effector for the slave arms of a
    dual-arm telerobot (Nguyen and Pooran 1989): kinematics, inverse dynamics, simulated actuators,
    MCAP recording, replay and analysis.</description>
  <maintainer email="ckcm_ros@example.com">ckcm_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip-only on most distributions: install with `pip install mcap` (tests: rosbags, mcap-ros2-support) -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <!-- Ruckig's Python bindings (jerk-limited motion generation) are on PyPI, not in the ROS or distribution
       archives (ros-jazzy-ruckig is the C++ library only): the rosdep pip key, `pip install ruckig` -->
  <exec_depend>python3-ruckig-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
