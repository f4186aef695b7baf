"""snake_glider_control as its own ament_python package (colcon): the controller nodes.

In a colcon workspace this directory is a package of its own (package.xml + this file), so
colcon installs the Python package ``snake_glider_control`` and its executables once, under
``install/snake_glider_control``; the root setup.py then leaves it out (it packages it only
for the pip route, ``pip install -e .``). The package's modules live in this directory itself,
hence ``package_dir={"snake_glider_control": "."}`` (distutils leaves this setup.py out of it).
"""
import os
import runpy

from setuptools import setup

PACKAGE = "snake_glider_control"
# realpath: colcon may run a symlink of this file (--symlink-install)
_HERE = os.path.dirname(os.path.realpath(__file__))

# The one list of executables (snake_glider_sim/ament_layout.py), read without importing.
# (runpy compiles it in memory: no __pycache__ is written into the source tree)
EXECUTABLES = runpy.run_path(os.path.join(_HERE, os.pardir, "snake_glider_sim",
                                          "ament_layout.py"))["EXECUTABLES"]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    package_dir={PACKAGE: "."},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["numpy"],
    zip_safe=True,
    maintainer="snake_glider developers",
    maintainer_email="snake-glider@example.org",
    description="Controller nodes (LQR, torque undulation, kinematic gait, heading) for the "
                "snake_glider simulator",
    license="MIT",
    # console scripts land in lib/snake_glider_control (setup.cfg), where `ros2 run` looks
    entry_points={"console_scripts": [
        f"{name} = {target}" for name, target in EXECUTABLES[PACKAGE].items()]},
)
