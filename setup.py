"""snake_glider: the n-chain flying-snake glider model and its ROS 2 nodes (ament_python)."""
import os
import runpy

from setuptools import find_packages, setup

# The one list of executables (snake_glider_sim/ament_layout.py), read without importing the
# package (its dependencies need not be installed yet).
# (runpy compiles it in memory: no __pycache__ is written into the source tree)
EXECUTABLES = runpy.run_path(os.path.join(os.path.dirname(os.path.realpath(__file__)),
                                          "snake_glider_sim", "ament_layout.py"))["EXECUTABLES"]

PACKAGE = "snake_glider_sim"

# colcon sets COLCON=1 for every process it starts ("so subprocesses can identify they are
# invoked by this command", colcon_core/command.py). In a colcon workspace snake_glider_control
# is a package of its own (snake_glider_control/setup.py), so this one installs only
# snake_glider_sim; the pip route (`pip install -e .`, `make setup`) installs both Python
# packages from here, and snake_glider_sim.ament_layout writes both ament layouts.
IN_COLCON = os.environ.get("COLCON") == "1"
PACKAGES = ["snake_glider_sim", "snake_glider_sim.*"]
if not IN_COLCON:
    PACKAGES += ["snake_glider_control", "snake_glider_control.*"]
SCRIPTS = [f"{name} = {target}" for name, target in EXECUTABLES[PACKAGE].items()]
# (The minimal `ros2` command of the pip environment, ros2 run only, is written into the
# venv's bin/ by snake_glider_sim.ament_layout: as a console script here it would land in
# lib/snake_glider_sim with some pips, where it does not belong.)

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=PACKAGES),
    package_data={"snake_glider_sim": ["data/*.csv", "data/*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    # (what the code imports, checked by test/test_packaging.py; requirements.txt pins them)
    install_requires=["numpy", "scipy", "control", "pyyaml", "threadpoolctl", "numba", "mcap",
                      "mcap-ros2-support", "rerun-sdk", "matplotlib", "tqdm", "distributed"],
    zip_safe=True,
    maintainer="snake_glider developers",
    maintainer_email="snake-glider@example.org",
    description="n-chain flying-snake glider model (Jafari et al. 2017) and ROS 2 simulator",
    license="MIT",
    entry_points={"console_scripts": SCRIPTS},
)
