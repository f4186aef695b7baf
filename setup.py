"""snake_glider: the n-chain flying-snake glider model and its ROS 2 nodes (ament_python)."""
from setuptools import find_packages, setup

PACKAGE = "snake_glider_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["snake_glider_sim", "snake_glider_sim.*",
                                    "snake_glider_control", "snake_glider_control.*"]),
    package_data={"snake_glider_sim": ["data/*.csv"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["numpy", "scipy", "control", "pyyaml"],
    zip_safe=True,
    maintainer="snake_glider developers",
    maintainer_email="snake-glider@example.org",
    description="n-chain flying-snake glider model (Jafari et al. 2017) and ROS 2 simulator",
    license="MIT",
    entry_points={"console_scripts": []},
)
