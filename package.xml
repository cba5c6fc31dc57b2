<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nsb_transport</name>
  <version>0.1.0</version>
  <description>Null-space-based path-following control for cooperative payload transport with
    several rotorcraft: X-Cell .60 testbed, flexible cables, LiDAR, controller and adaptation.</description>
  <maintainer email="nsb-transport@example.com">nsb_transport developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every third-party module the package imports has its key here (test/test_package_xml.py).
       Keys ending in -pip that rosdistro lacks are in rosdep/nsb_transport.yaml. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>nsb_transport_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-backports-zstd-pip</exec_depend>
  <!-- nsb-transport sweep: Dask clusters and the results table -->
  <exec_depend>python3-distributed-pip</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>
  <!-- the live view: the Foxglove WebSocket server -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-mcap-pip</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>rcl_interfaces</test_depend>
  <test_depend>rosidl_adapter</test_depend>
  <test_depend>python3-websockets-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
