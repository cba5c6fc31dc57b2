<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>The TFMessage of ROS 2 Jazzy's tf2_msgs (geometry2), built by nsb_transport's set-up
    only where no tf2_msgs is installed (no PyPI wheel carries it). A ROS install keeps its own;
    COLCON_IGNORE keeps colcon from building this copy over it.</description>
  <maintainer email="nsb-transport@example.com">nsb_transport developers</maintainer>
  <license>BSD-3-Clause</license>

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
