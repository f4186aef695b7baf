"""Re-running the paper's studies (figures 3 to 8) on the model library; no ROS here.

``python -m snake_glider_sim.analysis <study> ...``: see :mod:`snake_glider_sim.analysis.cli`.
"""
