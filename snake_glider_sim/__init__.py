"""snake_glider: the n-chain flying-snake glider (Jafari et al. 2017).

``snake_glider_sim.model`` is the physics library (no ROS); ``snake_glider_sim.nodes`` the ROS 2
adapters (sim, record, replay, glide); ``snake_glider_sim.studies`` analysis scripts that call
the library directly.
"""
