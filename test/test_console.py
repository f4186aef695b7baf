"""A console that tells the user what is happening (issue #19, item 4), over real processes:
the simulator says that it waits for a controller and on which topic, who starts commanding,
a status line at console_period_s (sim time, rate, what it does), resets and topples; glide's
summary prints commands and paths that work from the directory it was run in."""
import os
import shlex
import subprocess
import sys
import time

import pytest

from ros_helpers import REPO, Monitor, call_service, executor, new_domain, ros_env, start, stop

pytestmark = pytest.mark.ros


def _wait_for_text(path, text, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if text in path.read_text():
            return True
        time.sleep(0.1)
    return False


def _flying_lines(path):
    """The status lines that say flying, after the first command's line."""
    text = path.read_text()
    after = text.split("first command, from", 1)[-1]
    return [x for x in after.splitlines() if "real time, flying" in x]


def test_sim_console_tells_waiting_flying_reset_and_toppled(tmp_path):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    from snake_glider_msgs.srv import Reset

    domain = new_domain()
    log = tmp_path / "sim.log"
    sim = start("snake_glider_sim", "sim", {"console_period_s": 0.5,
                                            "initial_condition": "fixed_point"},
                domain, log, ("-r", "__ns:=/by_hand"))
    lqr = None
    mon = Monitor(domain)
    try:
        assert _wait_for_text(log, "first state published; waiting for a controller on "
                                   "/by_hand/joint_command (effort mode)", 120), log.read_text()
        assert _wait_for_text(log, "0.00x real time, waiting for a controller: no command "
                                   "yet on /by_hand/joint_command (effort mode)", 30), \
            log.read_text()
        lqr = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr.log",
                    ("-r", "__ns:=/by_hand"))
        assert _wait_for_text(log, "first command, from /by_hand/lqr on /by_hand/joint_command:"
                                   " flying", 120), log.read_text()
        # The first "flying" line's console period began while waiting (no states then): the
        # second is flight throughout. Its figures must agree with each other whatever the
        # machine's speed: states/s = rate_hz (100) x the real-time factor, to the printed
        # digits (states/s rounded to 0.5, the factor to 0.005, i.e. 0.5 states/s); and a
        # real-time run is not faster than real time (a tick of jitter in 0.5 s: 102).
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and len(_flying_lines(log)) < 2:
            time.sleep(0.1)
        lines = _flying_lines(log)
        assert len(lines) >= 2, log.read_text()
        rate = float(lines[1].split(" states/s")[0].split(", ")[-1])
        factor = float(lines[1].split("x real time")[0].split(", ")[-1])
        assert 0 < rate < 150, lines[1]
        assert abs(rate - 100.0 * factor) <= 1.0 + 1e-9, lines[1]
        # A reset by the service, then a topple (stop the controller; not waiting for the
        # next one's first command; reset tilted).
        assert stop(lqr) == 0
        r = call_service(mon, SetParameters, "/by_hand/sim/set_parameters",
                         SetParameters.Request(parameters=[Parameter(
                             "wait_for_command", value=False).to_parameter_msg()]))
        assert r.results[0].successful, r.results[0].reason
        client = mon.node.create_client(Reset, "/by_hand/reset")
        assert client.wait_for_service(timeout_sec=60)
        future = client.call_async(Reset.Request(phi_i_deg=60.0, psi_i_deg=60.0))
        ex = executor(mon)
        ex.spin_until_future_complete(future, timeout_sec=60)
        ex.remove_node(mon.node)
        assert future.result().success
        assert _wait_for_text(log, "reset (service) to phi_i 60 deg, psi_i 60 deg, velocity "
                                   "deviation 0, n_links 3: t = 0", 30), log.read_text()
        assert _wait_for_text(log, "state frozen until a reset (on_divergence freeze)", 60), \
            log.read_text()
        assert _wait_for_text(log, "real time, toppled (frozen until a reset)", 30)
    finally:
        mon.close()
        codes = [stop(sim)]
        if lqr is not None:
            stop(lqr)
    assert codes == [0]


def test_glide_summary_commands_work_from_the_current_directory(tmp_path):
    """glide run from a directory that is not the repository: the printed paths and commands
    (bag, logs, replay with the venv's ros2) work from there."""
    here = tmp_path / "elsewhere"
    here.mkdir()
    ros2 = os.path.join(os.path.dirname(sys.executable), "ros2")
    r = subprocess.run([ros2, "run", "snake_glider_sim", "glide", "--duration", "0.5",
                        "--output", "g", "--no-rrd", "--no-markers"],
                       cwd=here, env=ros_env(new_domain()), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = {x.split(":", 1)[0].strip(): x.split(":", 1)[1].strip()
             for x in r.stdout.splitlines() if x.startswith("  ") and ":" in x}
    assert lines["bag"].split()[0] == "g" and os.path.isdir(here / "g")
    assert os.path.isdir(here / lines["logs"])
    replay = shlex.split(lines["replay"].replace("out.rrd", "replayed.rrd"))
    assert os.access(os.path.join(here, replay[0]), os.X_OK) or os.path.isabs(replay[0])
    rr = subprocess.run(replay, cwd=here, env=ros_env(0), capture_output=True, text=True,
                        timeout=600)
    assert rr.returncode == 0, rr.stderr[-3000:]
    assert (here / "replayed.rrd").stat().st_size > 0
    assert REPO not in lines["bag"]
