<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>snake_glider_sim</name>
  <version>0.1.0</version>
  <description>n-chain flying-snake glider model (Jafari et al. 2017) and its ROS 2 simulator, recorder, replay and glide nodes</description>
  <maintainer email="snake-glider@example.org">snake_glider developers</maintainer>
  <license>MIT</license>

  <!-- ROS (the nodes in snake_glider_sim/nodes) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>snake_glider_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <!-- (the recorder reads message layouts from the rosidl definitions: nodes/common.py) -->
  <exec_depend>rosidl_parser</exec_depend>
  <!-- the model library -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- No rosdep keys, install with pip (requirements.txt pins them): control (python-control,
       LQR design), numba (compiled model), threadpoolctl (one BLAS thread in the model's
       solves), mcap and mcap-ros2-support (record, replay), rerun-sdk (replay, live .rrd); the studies (snake_glider_sim.analysis) also use
       matplotlib, tqdm, dask and distributed. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
