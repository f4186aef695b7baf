"""Attacks through the environment variables the nodes read, over real processes: each
node refuses a bad value with one line naming the variable and exits 2, before rcl or Fast
DDS start (before: ROS_DOMAIN_ID=99999 gave Fast DDS's multi-line errors and exit 1; a
FASTDDS_DEFAULT_PROFILES_FILE naming a missing file started the node without the
localhost-only profile, listening on every interface)."""
import subprocess
import sys

import pytest

from ros_helpers import REPO, new_domain, ros_env

pytestmark = pytest.mark.ros

NODES = [("snake_glider_sim", "sim"), ("snake_glider_sim", "record"),
         ("snake_glider_sim", "markers"), ("snake_glider_control", "lqr"),
         ("snake_glider_control", "kinematic_gait")]
ATTACKS = [
    ("ROS_DOMAIN_ID", "99999", "ROS_DOMAIN_ID must be an integer 0..232, got '99999'"),
    ("ROS_DOMAIN_ID", "233", "ROS_DOMAIN_ID must be an integer 0..232"),
    ("ROS_DOMAIN_ID", "-1", "ROS_DOMAIN_ID must be an integer 0..232"),
    ("ROS_DOMAIN_ID", "1e3", "ROS_DOMAIN_ID must be an integer 0..232"),
    ("ROS_DOMAIN_ID", "9" * 100000, "(100000 characters)"),
    ("ROS_DOMAIN_ID", "abc", "ROS_DOMAIN_ID must be an integer 0..232"),
    ("FASTDDS_DEFAULT_PROFILES_FILE", "/nonexistent/profile.xml", "is not a readable file"),
    ("FASTDDS_DEFAULT_PROFILES_FILE", "/proc", "is not a readable file"),
    ("ROS_LOG_DIR", "/proc/x", "failed to initialize logging"),
]


def _run(package, exe, var, value):
    env = ros_env(new_domain())
    env[var] = value
    proc = subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                           package, exe], env=env, cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    return proc.returncode, proc.stdout + proc.stderr


def _check(rc, out, exe, var, message):
    lines = out.strip().splitlines()
    assert rc == 2, (exe, var, out[-2000:])
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], \
        (exe, var, out[-2000:])
    assert "Traceback" not in out and len(lines[0]) < 400, (exe, var)


@pytest.mark.parametrize("var, value, message", ATTACKS,
                         ids=[f"{v}-{x[:12]}" for v, x, _ in ATTACKS])
def test_bad_environment_sim_one_line_exit_2(var, value, message):
    rc, out = _run("snake_glider_sim", "sim", var, value)
    _check(rc, out, "sim", var, message)


@pytest.mark.parametrize("package, exe", NODES[1:], ids=[e for _, e in NODES[1:]])
def test_every_node_checks_its_environment_the_same_way(package, exe):
    """Every node starts through runtime.run_node: one attack per variable each."""
    for var, value, message in (ATTACKS[0], ATTACKS[6]):
        rc, out = _run(package, exe, var, value)
        _check(rc, out, exe, var, message)
