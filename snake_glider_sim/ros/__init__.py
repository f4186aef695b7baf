"""ROS 2 plumbing the nodes share (no executables here: those are snake_glider_sim.nodes and
snake_glider_control): names, environment, node runtime and signals, message bytes, parameter
rules, the MCAP bag format, process groups, Rerun and marker drawing. Importing any of it has
no side effects; the physics stays in snake_glider_sim.model.
"""
