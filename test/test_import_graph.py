"""The package's layering, from its import graph (issue #20, item 5).

The graph is grimp's (the import-linter project's graph builder): every ``import`` statement
of every module, at module level and inside functions alike, so an import hidden in a
function cannot hide a circle. Its circles are the strongly connected components of that
graph (SciPy's), each named with one of its cycles.
"""
import os
import sys

import numpy as np
import pytest

from ros_helpers import REPO

grimp = pytest.importorskip("grimp")

PACKAGES = ("snake_glider_sim", "snake_glider_control")
#: What the ROS interfaces come from (nodes only): rclpy and the message packages.
ROS = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "std_srvs", "diagnostic_msgs",
       "visualization_msgs", "nav_msgs", "trajectory_msgs", "rosgraph_msgs", "rcl_interfaces",
       "builtin_interfaces", "tf2_msgs", "snake_glider_msgs", "rosidl_parser",
       "ament_index_python")


@pytest.fixture(scope="module")
def graph(package_import_graph):
    return package_import_graph


def _internal(graph, packages=PACKAGES):
    return sorted(m for m in graph.modules if m.split(".")[0] in packages)


def circles(graph, packages=PACKAGES):
    """Each import circle among the packages' modules: the modules of one strongly connected
    component of more than one module, as a list of module names."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    mods = _internal(graph, packages)
    index = {m: i for i, m in enumerate(mods)}
    edges = [(index[a], index[b]) for a in mods
             for b in graph.find_modules_directly_imported_by(a) if b in index]
    rows, cols = zip(*edges) if edges else ((), ())
    adjacency = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(mods), len(mods)))
    _, label = connected_components(adjacency, directed=True, connection="strong")
    found = []
    for lab in np.unique(label):
        members = [mods[i] for i in np.flatnonzero(label == lab)]
        if len(members) > 1:  # (a module importing itself is no circle)
            found.append(members)
    return found


def _cycle(graph, members):
    """One cycle through the first member of a circle, as 'a -> b -> ... -> a' with the line
    numbers of the imports."""
    start = members[0]
    others = [m for m in members if m != start]
    for m in others:
        if start in graph.find_modules_directly_imported_by(m):
            back = graph.find_shortest_chain(importer=start, imported=m) or (start, m)
            chain = list(back) + [start]
            steps = []
            for a, b in zip(chain, chain[1:]):
                lines = [d["line_number"] for d in graph.get_import_details(importer=a,
                                                                            imported=b)]
                steps.append(f"{a} (line {lines[0] if lines else '?'})")
            return " -> ".join(steps + [start])
    return ", ".join(members)


def test_no_import_circle_anywhere_in_the_packages(graph):
    found = circles(graph)
    assert not found, "import circles:\n" + "\n".join(_cycle(graph, c) for c in found)


def test_the_circle_check_sees_a_circle_inside_a_function(tmp_path):
    """The check can fail: a two-module package whose circle is closed by an import inside a
    function is found."""
    pkg = tmp_path / "circlepkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("def f():\n    from . import a\n    return a\n")
    sys.path.insert(0, str(tmp_path))
    try:
        g = grimp.build_graph("circlepkg", cache_dir=None)
    finally:
        sys.path.remove(str(tmp_path))
    assert circles(g, ("circlepkg",)) == [["circlepkg.a", "circlepkg.b"]]
    assert _cycle(g, ["circlepkg.a", "circlepkg.b"]) == \
        "circlepkg.a (line 1) -> circlepkg.b (line 2) -> circlepkg.a"


@pytest.mark.parametrize("library", ["snake_glider_sim.model", "snake_glider_sim.analysis"])
def test_the_model_library_and_the_studies_import_nothing_of_ros(graph, library):
    """The model is a library without ROS (and the studies run on it alone): no chain of
    imports from it reaches rclpy, a message package or the nodes."""
    for target in ROS + ("snake_glider_sim.nodes",):
        if target not in graph.modules:
            continue
        chain = graph.find_shortest_chain(importer=library, imported=target, as_packages=True)
        assert chain is None, f"{library} reaches {target}: {' -> '.join(chain)}"


def test_the_model_library_imports_nothing_above_it(graph):
    """The model library is the bottom floor: no module of it imports the nodes, the
    analysis, the controllers or the package's top-level modules."""
    above = [m for m in _internal(graph) if not m.startswith("snake_glider_sim.model")
             and m not in ("snake_glider_sim",)]
    bad = sorted({(a, b) for a in _internal(graph) if a.startswith("snake_glider_sim.model")
                  for b in graph.find_modules_directly_imported_by(a) if b in above})
    assert not bad, bad


def test_every_module_file_is_in_the_graph(graph):
    """The graph covers the packages' files (a module grimp did not read would be a hole in
    the checks above)."""
    files = set()
    for pkg in PACKAGES:
        for folder, _, names in os.walk(os.path.join(REPO, pkg)):
            if "__pycache__" in folder:
                continue
            for name in names:
                if name.endswith(".py"):
                    rel = os.path.relpath(os.path.join(folder, name), REPO)[:-3]
                    mod = rel.replace(os.sep, ".")
                    files.add(mod[:-len(".__init__")] if mod.endswith(".__init__") else mod)
    assert files <= set(graph.modules), sorted(files - set(graph.modules))


def test_nothing_outside_the_model_library_imports_the_kernels_or_its_private_names(graph):
    """The model's public API is what the nodes, the analysis and the controllers use: none
    of their modules imports the compiled kernels or a ``_name`` of the model library."""
    bad = []
    for module in _internal(graph):
        if module.startswith("snake_glider_sim.model"):
            continue
        for imported in graph.find_modules_directly_imported_by(module):
            if not imported.startswith("snake_glider_sim.model"):
                continue
            for d in graph.get_import_details(importer=module, imported=imported):
                line = d["line_contents"]
                names = line.split(" import ", 1)[-1]
                if imported.startswith("snake_glider_sim.model.kernels") or \
                        " import kernels" in line or \
                        any(n.strip(" ()").startswith("_") for n in names.split(",")):
                    bad.append(f"{module} line {d['line_number']}: {line}")
    assert not bad, bad


def test_nothing_outside_the_model_library_reads_a_private_attribute_of_a_model():
    """No ``model._x`` (or ``self.model._x``, ``m._x``) outside the model library: the nodes
    use the model's public methods and the simulator core."""
    import ast

    bad = []
    for pkg in PACKAGES:
        for folder, _, names in os.walk(os.path.join(REPO, pkg)):
            if "__pycache__" in folder or os.sep + "model" in folder[len(REPO):]:
                continue
            for name in names:
                if not name.endswith(".py"):
                    continue
                path = os.path.join(folder, name)
                for node in ast.walk(ast.parse(open(path).read())):
                    if isinstance(node, ast.Attribute) and node.attr.startswith("_") and \
                            not node.attr.startswith("__"):
                        v = node.value
                        owner = v.attr if isinstance(v, ast.Attribute) else \
                            getattr(v, "id", None)
                        if owner in ("model", "m", "still", "plant"):
                            bad.append(f"{os.path.relpath(path, REPO)}:{node.lineno} "
                                       f"{owner}.{node.attr}")
    assert not bad, bad


def test_the_executables_are_leaves_and_the_plumbing_imports_no_executable(graph):
    """``snake_glider_sim.nodes`` holds only the executables (item 4): no module of the
    packages imports one of them (what nodes share lives in snake_glider_sim.ros), and the
    ROS plumbing reaches no executable through any chain of imports."""
    execs = [m for m in _internal(graph) if m.startswith("snake_glider_sim.nodes.")]
    assert execs
    bad = sorted((a, b) for a in _internal(graph) for b in
                 graph.find_modules_directly_imported_by(a)
                 if b in execs and a != b)
    assert not bad, bad
    for target in execs:
        chain = graph.find_shortest_chain(importer="snake_glider_sim.ros", imported=target,
                                          as_packages=True)
        assert chain is None, " -> ".join(chain)


#: Longest module of the packages, lines (issue #20: rooms a newcomer can read).
MAX_MODULE_LINES = 500


def test_no_module_is_longer_than_the_limit():
    long = []
    for pkg in PACKAGES:
        for folder, _, names in os.walk(os.path.join(REPO, pkg)):
            for name in names:
                if name.endswith(".py") and "__pycache__" not in folder:
                    path = os.path.join(folder, name)
                    with open(path, encoding="utf-8") as fh:
                        n = sum(1 for _ in fh)
                    if n > MAX_MODULE_LINES:
                        long.append(f"{os.path.relpath(path, REPO)}: {n} lines")
    assert not long, long


def test_importing_the_ros_plumbing_and_the_nodes_changes_no_environment_variable():
    """No side effects at import (item 4): a fresh interpreter with a bare environment
    imports every module of snake_glider_sim.ros, snake_glider_sim.nodes and
    snake_glider_control and finds its environment as it was; the defaults the nodes need
    come from environment.apply_defaults, which run_node calls before rclpy.init."""
    import subprocess

    mods = []
    for pkg in ("snake_glider_sim/ros", "snake_glider_sim/nodes", "snake_glider_control"):
        for name in sorted(os.listdir(os.path.join(REPO, pkg))):
            if name.endswith(".py") and name not in ("setup.py",):
                mods.append(pkg.replace("/", ".") + ("" if name == "__init__.py"
                                                     else "." + name[:-3]))
    code = ("import os, importlib, json; before = dict(os.environ)\n"
            f"for m in {mods!r}: importlib.import_module(m)\n"
            "after = dict(os.environ)\n"
            "print(json.dumps({k: [before.get(k), after.get(k)] for k in set(before) | "
            "set(after) if before.get(k) != after.get(k)}))\n")
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": os.environ.get("HOME", "/"),
           "PYTHONPATH": REPO}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "{}", out.stdout
    # ... and the defaults are there when a node starts (what the import used to do):
    code = ("import os; from snake_glider_sim.ros import environment\n"
            "environment.apply_defaults(); print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], "
            "os.path.isfile(os.environ['FASTDDS_DEFAULT_PROFILES_FILE']))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.stdout.split() == ["LOCALHOST", "True"], out.stderr[-2000:]
