"""ROS 2 controller nodes for the snake_glider simulator: lqr, torque_undulation, kinematic_gait.

Each is a thin adapter: it designs its controller with the model library
(snake_glider_sim.model) at start-up, turns ChainState messages into the model's state
vector, and publishes JointCommand messages. None of them knows the simulator's internals.
"""
