"""glide notices a stalled child within seconds and has no fixed wall-clock limit; it writes
only what it is asked to (its nodes' ROS logs go under the run's logs folder)."""
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from ros_helpers import REPO, new_domain, ros_env
from test_launchers import Launched, StateWatch, assert_one_clean_line

pytestmark = pytest.mark.ros


def test_progress_watch_names_a_stopped_child_and_a_standing_clock():
    """The watch itself, over real processes: a child stopped with SIGSTOP is named after
    STOPPED_CHILD_S; a sim time that stands still is a stall after the timeout, a paused one
    is not; moving time is never one."""
    from snake_glider_sim.ros.launch import STOPPED_CHILD_S, Progress

    class Children:  # (the shape of launch.Children.procs: name, Popen, log)
        procs = []

    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    Children.procs = [("controller", sleeper, None)]
    try:
        watch = Progress(Children, stall_timeout_s=1.0)
        t, t0 = 0.0, time.monotonic()
        while time.monotonic() - t0 < 2.0:              # moving time: never a stall
            t += 0.01
            assert watch.check(t, False) is None
            time.sleep(0.05)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:              # paused: not a stall either
            assert watch.check(t, True) is None
            time.sleep(0.05)
        got, t0 = None, time.monotonic()
        while got is None and time.monotonic() - t0 < 10:   # standing still: a stall
            got = watch.check(t, False)
            time.sleep(0.05)
        assert got and "stood still" in got and "1 s" in got, got
        assert time.monotonic() - t0 >= 1.0 - 0.1
        watch = Progress(Children, stall_timeout_s=1e6)
        os.kill(sleeper.pid, signal.SIGSTOP)
        got, t0 = None, time.monotonic()
        while got is None and time.monotonic() - t0 < 30:
            t += 0.01
            got = watch.check(t, False)
            time.sleep(0.05)
        assert got and got.startswith("controller (pid") and "stopped" in got, got
        assert time.monotonic() - t0 >= STOPPED_CHILD_S - 0.3
    finally:
        os.kill(sleeper.pid, signal.SIGKILL)
        sleeper.wait()


def test_glide_with_a_stopped_controller_stops_everything_and_says_which(tmp_path):
    """SIGSTOP to the controller mid-glide (before: nothing printed for 610 s, then "no end
    of the glide within 600 s")."""
    domain = new_domain()
    g = Launched("glide", ["--duration", "1e5", "--no-rrd", "--no-markers",
                           "--output", str(tmp_path / "bag")], domain)
    try:
        watch = StateWatch(domain, "/state")
        try:
            assert watch.wait_for_time(0.5, 120, g.proc), g.proc.poll()
        finally:
            watch.close()
        pids = [p for p in _children_named(g, "lqr")]
        assert pids, "no lqr process found"
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        rc, out = g.finish(timeout=120)
        took = time.monotonic() - t_stop
        assert rc == 1, out
        assert_one_clean_line(out, "glide: error: glide did not complete: lqr (pid")
        assert "is stopped" in out, out
        print(f"glide stopped {took:.1f} s after the SIGSTOP")
        assert g.leftovers() == []
    finally:
        g.kill_all()


def _children_named(g, name):
    """pids of the launch's processes running the ``name`` executable."""
    from test_launchers import processes_of

    return [pid for pid, cmd in processes_of(g.tag, g.proc.pid)
            if re.search(rf"[ /]{name} --ros-args", cmd)]


def test_glide_writes_nothing_into_the_current_directory(tmp_path):
    """Run from an empty directory with ROS_LOG_DIR unset (before: a build/ros_log folder
    appeared there): the directory stays empty, the nodes' ROS logs are under the run's
    logs folder."""
    cwd = tmp_path / "here"
    cwd.mkdir()
    env = ros_env(new_domain())
    del env["ROS_LOG_DIR"]
    env["HOME"] = str(tmp_path / "home")  # (~/.ros is where rcl would put its own)
    proc = subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                           "snake_glider_sim", "glide", "--duration", "0.5", "--no-rrd",
                           "--no-markers", "--output", str(tmp_path / "out" / "bag")],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert sorted(os.listdir(cwd)) == [], os.listdir(cwd)
    logs = tmp_path / "out" / "bag_logs"
    assert (logs / "ros_log").is_dir() and any((logs / "ros_log").iterdir())
    assert not (tmp_path / "home" / ".ros").exists()
