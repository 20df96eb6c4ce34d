<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fj_control</name>
  <version>0.1.0</version>
  <description>Robust input modification on an observer-based state-feedback servo for
    industrial robots with elastic joints: control core, controller, plant-simulator,
    gain-server and CAN-bridge nodes.</description>
  <maintainer email="fj-control@example.com">fj_control developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a rosdep key: ROS packages of Jazzy's distribution.yaml, system and
       *-pip keys of rosdistro's rosdep/python.yaml (checked against ros/rosdistro master,
       2026-08), except python3-ruckig-pip, defined in rosdep/fj_control.yaml.
       test/test_dependencies.py checks that every third-party import has a key here. -->
  <build_depend>python3-setuptools</build_depend>

  <!-- ROS 2 -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>pinocchio</exec_depend>

  <!-- Python libraries -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-cvxpy-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>canopen-pip</exec_depend>
  <exec_depend>python3-ruckig-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>  <!-- progress bars (issue 17, fj_control.progress) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
