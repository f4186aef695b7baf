<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>snake_glider_control</name>
  <version>0.1.0</version>
  <description>Controller nodes (LQR, torque undulation, kinematic gait, heading) for the snake_glider simulator</description>
  <maintainer email="snake-glider@example.org">snake_glider developers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>snake_glider_msgs</exec_depend>
  <!-- the heading controller's goal topic: std_msgs/Float64 -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- the model library (controller design) and the nodes' common helpers -->
  <exec_depend>snake_glider_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
