"""snake_glider: the n-chain flying-snake glider model and its ROS 2 nodes (ament_python)."""
import importlib.util
import os

from setuptools import find_packages, setup

# The one list of executables (snake_glider_sim/ament_layout.py), read without importing the
# package (its dependencies need not be installed yet).
_spec = importlib.util.spec_from_file_location(
    "ament_layout", os.path.join(os.path.dirname(os.path.abspath(__file__)), "snake_glider_sim",
                                 "ament_layout.py"))
_layout = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_layout)
EXECUTABLES = _layout.EXECUTABLES

PACKAGE = "snake_glider_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["snake_glider_sim", "snake_glider_sim.*",
                                    "snake_glider_control", "snake_glider_control.*"]),
    package_data={"snake_glider_sim": ["data/*.csv"]},
    data_files=[
        ("share/ament_index/resource_index/packages",
         [f"resource/{PACKAGE}", "resource/snake_glider_control"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        # The second ROS package of this repository (controllers), so that
        # `ros2 run snake_glider_control <controller>` works after a colcon build too.
        ("share/snake_glider_control", ["snake_glider_control/package.xml"]),
        ("lib/snake_glider_control",
         [f"snake_glider_control/scripts/{name}" for name in EXECUTABLES["snake_glider_control"]]),
    ],
    install_requires=["numpy", "scipy", "control", "pyyaml"],
    zip_safe=True,
    maintainer="snake_glider developers",
    maintainer_email="snake-glider@example.org",
    description="n-chain flying-snake glider model (Jafari et al. 2017) and ROS 2 simulator",
    license="MIT",
    entry_points={"console_scripts": [
        "ros2 = snake_glider_sim.ros2_run:main",
    ] + [f"{name} = {target}" for name, target in EXECUTABLES["snake_glider_sim"].items()]},
)
