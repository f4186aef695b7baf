# A command to the simulator's joints, addressed by name (ros2_control style).
# MODE_EFFORT: effort[] holds joint torques, N m.
# MODE_POSITION: the shape is prescribed (kinematic undulation): position[] (joint angles
# q_k, rad), velocity[] (rad/s) and acceleration[] (rad/s^2) are all required.

uint8 MODE_EFFORT=0
uint8 MODE_POSITION=1

std_msgs/Header header
uint8 mode
string[] joint_names
float64[] effort
float64[] position
float64[] velocity
float64[] acceleration
