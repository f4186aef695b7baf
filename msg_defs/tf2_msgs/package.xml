<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.0.1</version>
  <description>
    The messages of tf2 (ros2/geometry2, Kilted), rebuilt from their standard definitions for
    a venv of ROS 2 PyPI wheels, which has no tf2_msgs: TFMessage and TF2Error only (the
    FrameGraph service and LookupTransform action are not needed here). The type hashes equal
    the distribution's (checked by test/test_tf.py against rosbags' Kilted typestore).
  </description>
  <maintainer email="snake-glider@example.org">snake_glider developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
