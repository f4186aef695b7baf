"""Names the nodes share: topics and services, and the size limits every node enforces.

Topic and service names are relative (a namespace or remapping moves them all), except /clock,
/diagnostics and TF's: absolute because use_sim_time nodes, ROS's diagnostic_aggregator and
every TF tool listen exactly there.
"""
STATE_TOPIC = "state"
#: The states a display needs (ChainState): the first of each 1/display_rate_hz of sim time,
#: off the state topic's hot path (every reader of ``state`` costs the simulator's publish()).
DISPLAY_STATE_TOPIC = "state_display"
COMMAND_TOPIC = "joint_command"
#: Position mode's timed commands (trajectory_msgs/JointTrajectory, ros2_control's convention).
TRAJECTORY_TOPIC = "joint_trajectory"
JOINT_STATES_TOPIC = "joint_states"
DIAGNOSTICS_TOPIC = "/diagnostics"
CLOCK_TOPIC = "/clock"
#: The robot of ROS's conventions (model.robot_description): TF on the absolute topics every
#: TF tool listens to (frames prefixed per robot), the URDF and odometry relative, as
#: robot_state_publisher and the usual odometry publishers name them.
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
ROBOT_DESCRIPTION_TOPIC = "robot_description"
ODOM_TOPIC = "odom"

#: Largest chain the nodes accept (simulator start-up, parameters, reset service, state
#: messages to controllers): bounds memory and the time of one step (~2 ms of RK4 at 100).
MAX_LINKS = 100
