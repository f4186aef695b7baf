# State of the n-chain glider, published by the simulator at a fixed rate.
# header.stamp is simulation time; header.frame_id is the inertial frame ("world").
# Frames and signs (README "Frames and signs"): inertial Z up; body x along link 1 towards
# the head, z dorsal (chain-plane normal), y = z x x. Joint k joins links k and k+1.

uint8 STATUS_RUNNING=0
uint8 STATUS_DIVERGED=1     # |phi| or |psi| reached the divergence angle: integration stopped
uint8 STATUS_PAUSED=2
uint8 STATUS_FAILED=3       # the integrator failed: integration stopped

std_msgs/Header header
uint8 status
uint64 step                          # publish periods integrated since the last reset (1/rate_hz of sim time each, of step_dt RK4 steps)
uint32 n_links
string[] joint_names                 # joint_1 .. joint_{n-1}

geometry_msgs/Point head_position    # inertial, m
geometry_msgs/Quaternion orientation # link-1 (body) frame, inertial from body
float64[3] euler                     # (phi, psi, chi): 3-2-1 Euler angles of link 1, rad
float64[3] roll_pitch_yaw            # velocity-aligned frame x'-y'-z' (paper sec. 2.5), rad
geometry_msgs/Vector3 head_velocity      # body frame, m/s
geometry_msgs/Vector3 angular_velocity   # of link 1, body frame, rad/s
geometry_msgs/Vector3 com_velocity       # centre of mass, inertial frame, m/s

float64[] shape_angle                # theta_2..theta_n, relative to link 1, rad
float64[] shape_rate                 # rad/s
float64[] joint_position             # q_k = theta_{k+1} - theta_k, rad
float64[] joint_velocity             # rad/s
float64[] joint_effort               # applied joint torques tau_k, N m

geometry_msgs/Point[] link_points    # n+1 joint positions, head first, inertial, m
float64[] angle_of_attack            # per link (at its centre), rad
float64[] sweep                      # per link, rad
geometry_msgs/Vector3[] aero_force   # per link, inertial frame, N

geometry_msgs/Vector3 wind_velocity  # air velocity at the stamp (steady wind + gusts), inertial, m/s
