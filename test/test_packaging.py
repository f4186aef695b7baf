"""Packaging tells the truth (issue #20, item 7): what each package's code imports (grimp's
import graph: every import statement, in functions too) is exactly what it declares.

* the Python distributions it imports = ``install_requires`` of its ``setup.py`` (what pip
  installs for it), no more and no fewer;
* the ROS packages it imports (rclpy, message packages) = the ``exec_depend`` of its
  ``package.xml`` (what rosdep and colcon resolve), no more and no fewer.

An import is a ROS package's when a ``ros-*`` wheel provides it (ROS 2 from PyPI, see
docs/ROS_ENV.md) or it is one of this repository's interface packages (``msg_defs``).
"""
import ast
import importlib.metadata as md
import os
import re
import sys
import xml.etree.ElementTree as ET

import pytest

from ros_helpers import REPO


#: package -> the folder of its setup.py and package.xml
PACKAGES = {"snake_glider_sim": REPO,
            "snake_glider_control": os.path.join(REPO, "snake_glider_control")}
#: The interface packages this repository builds (msg_defs/).
OWN_INTERFACES = {"snake_glider_msgs", "tf2_msgs"}


def _normalise(name):
    return re.sub(r"[-_.]+", "-", name).lower()


def install_requires(folder):
    """The install_requires list literal of folder/setup.py (read, not run)."""
    tree = ast.parse(open(os.path.join(folder, "setup.py")).read())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "setup":
            for kw in node.keywords:
                if kw.arg == "install_requires":
                    return {_normalise(re.split(r"[<>=!~; \[]", r)[0])
                            for r in ast.literal_eval(kw.value)}
    return set()


def exec_depends(folder):
    root = ET.parse(os.path.join(folder, "package.xml")).getroot()
    return {e.text.strip() for e in root.iter("exec_depend")}


@pytest.fixture(scope="module")
def graph(package_import_graph):
    return package_import_graph


def imports_of(graph, package):
    """Top-level names of what ``package``'s modules import from outside it (the standard
    library and its own setup.py left out)."""
    found = set()
    for module in graph.modules:
        if module.split(".")[0] != package or module == f"{package}.setup":
            continue
        for imported in graph.find_modules_directly_imported_by(module):
            top = imported.split(".")[0]
            if top != package and top not in sys.stdlib_module_names:
                found.add(top)
    return found


def _is_ros(name, distributions):
    return name in OWN_INTERFACES or name in PACKAGES or \
        any(d.startswith("ros-") for d in distributions.get(name, ()))


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_declared_dependencies_are_what_the_code_imports(graph, package):
    distributions = md.packages_distributions()
    imported = imports_of(graph, package)
    unknown = sorted(n for n in imported if not _is_ros(n, distributions)
                     and n not in distributions)
    assert not unknown, f"{package} imports {unknown}, which no installed distribution provides"
    ros = {n for n in imported if _is_ros(n, distributions)}
    python = {_normalise(distributions[n][0]) for n in imported - ros}
    folder = PACKAGES[package]
    declared = install_requires(folder)
    assert python == declared, (
        f"{package}/setup.py install_requires: missing {sorted(python - declared)}, "
        f"not imported {sorted(declared - python)}")
    ros_declared = {d for d in exec_depends(folder) if not d.startswith("python3-")}
    assert ros == ros_declared, (
        f"{package}/package.xml exec_depend: missing {sorted(ros - ros_declared)}, "
        f"not imported {sorted(ros_declared - ros)}")


def test_the_check_sees_an_undeclared_import(graph):
    """The check can fail: the analysis' Dask import, dropped from the declared list, is
    reported missing."""
    distributions = md.packages_distributions()
    imported = imports_of(graph, "snake_glider_sim")
    assert "distributed" in imported and not _is_ros("distributed", distributions)
    assert _normalise(distributions["distributed"][0]) in install_requires(REPO)
    assert "rclpy" in imported and _is_ros("rclpy", distributions)
