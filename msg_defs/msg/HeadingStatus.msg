# What the heading controller (ros2 run snake_glider_control heading) is doing, published with
# each of its commands, stamped with the state's time. Heading (snake_glider_sim.model.heading):
# atan2(V_Y, V_X) of the centre-of-mass velocity, inertial frame (Z up), counter-clockwise seen
# from above, rad.

std_msgs/Header header
bool turning                  # the turn input is on (law undulation) / the error is outside the hold band (yaw_feedback)
int8 direction                # +1 turning left (counter-clockwise), -1 right, 0 holding
float64 heading               # measured heading, rad, wrapped to [-pi, pi)
float64 goal_heading          # goal heading, rad, wrapped to [-pi, pi)
float64 heading_error         # goal - heading, wrapped to [-pi, pi), rad
float64 amplitude             # normalised torque-undulation amplitude applied now (0: off)
float64 frequency_hz          # its frequency, Hz (0: off)
bool long_way                 # the current turn goes the long way round: no input turns this chain the short way
bool blocked                  # outside the hold band, but no input turns this chain towards the goal (held, not reached)
