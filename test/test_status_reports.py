"""Honest status (issue #19, item 5), over real processes: the heading controller says when a
goal cannot be reached the short way (the 3-chain turns only left: STUDIES.md), in its
status, log and diagnostics, with the relative goal frame by default (as glide --goal-deg);
the simulator's diagnostics say diverged (ERROR) after a topple; the watchdog is quiet while
the simulator is paused and wakes again after resume."""
import math
import time

import pytest

from ros_helpers import Monitor, call_service, executor, new_domain, spin_for, start, stop

pytestmark = pytest.mark.ros


def _spin_until(mon, done, timeout):
    ex = executor(mon)
    t0 = time.monotonic()
    while not done() and time.monotonic() - t0 < timeout:
        ex.spin_once(timeout_sec=0.05)
    ex.remove_node(mon.node)
    return done()


def _level(status):
    """DiagnosticStatus.level as an int (rclpy gives a byte)."""
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


def _ours(diags, suffix):
    """Our statuses (name ending ``suffix``) of the DiagnosticArrays received."""
    return [s for a in diags for s in a.status if s.name.endswith(suffix)]


def test_heading_reports_a_goal_it_cannot_reach_the_short_way(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64

    from snake_glider_msgs.msg import HeadingStatus

    domain = new_domain()
    hlog = tmp_path / "heading.log"
    # 30 deg to the right: the 3-chain has no right turn, and 30 < long_way_band (45 deg).
    heading = start("snake_glider_control", "heading", {"n_links": 3, "goal_heading_deg": -30.0,
                                                        "settle_s": 0.5}, domain, hlog)
    mon = Monitor(domain)
    statuses, diags = [], []
    mon.node.create_subscription(HeadingStatus, "heading_status", statuses.append, 1000)
    mon.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    goal_pub = mon.node.create_publisher(Float64, "heading_goal", 10)
    sim = start("snake_glider_sim", "sim", {"lockstep": "true", "real_time_factor": 1.0,
                                            "initial_condition": "fixed_point"},
                domain, tmp_path / "sim.log")
    try:
        assert _spin_until(mon, lambda: len(statuses) > 50, 180), hlog.read_text()[-2000:]
        first = statuses[5]
        # The default goal frame is relative to the first heading: -30 deg from there.
        h0 = statuses[0].heading
        goal = math.degrees(math.remainder(first.goal_heading - h0, 2 * math.pi))
        assert goal == pytest.approx(-30.0, abs=1e-6)
        assert first.blocked and not first.turning and not first.long_way
        assert _spin_until(mon, lambda: any(_level(s) == 1 and "not reachable" in s.message
                                            for s in _ours(diags, "/heading: heading")), 30)
        assert "no input that turns it right" in hlog.read_text()
        assert "holding the heading, goal not reached" in hlog.read_text()
        # 90 deg to the right (relative to the first heading): left, the long way round.
        n_before = len(statuses)
        goal_pub.publish(Float64(data=math.radians(-90.0)))
        assert _spin_until(mon, lambda: any(s.long_way for s in statuses[n_before:]), 60), \
            hlog.read_text()[-2000:]
        turn = next(s for s in statuses[n_before:] if s.long_way)
        assert turn.direction == 1 and turn.turning and not turn.blocked
        assert "turning left the long way round" in hlog.read_text()
        assert _spin_until(mon, lambda: any("long way" in s.message and _level(s) == 1
                                            for s in _ours(diags, "/heading: heading")), 30)
    finally:
        mon.close()
        codes = [stop(sim), stop(heading)]
    assert codes == [0, 0]


def test_sim_diagnostics_say_diverged_and_the_watchdog_sleeps_while_paused(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    domain = new_domain()
    mon = Monitor(domain)
    diags = []
    mon.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    sim_log = tmp_path / "sim.log"
    sim = start("snake_glider_sim", "sim", {"command_timeout_s": 1.0,
                                            "initial_condition": "fixed_point"},
                domain, sim_log, ("-r", "__ns:=/paused"))
    lqr = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr.log",
                ("-r", "__ns:=/paused"))
    toppler = start("snake_glider_sim", "sim", {"wait_for_command": "false",
                                                "real_time_factor": 0.0, "phi_i_deg": 60.0,
                                                "psi_i_deg": 60.0, "publish_clock": "false"},
                    domain, tmp_path / "toppler.log", ("-r", "__ns:=/toppler"))
    try:
        def status(ns):
            mine = _ours(diags, f"/{ns}/sim: commands")
            return mine[-1] if mine else None

        def value(st, key):
            return next(v.value for v in st.values if v.key == key)

        # The toppler, uncontrolled, diverges: ERROR, "diverged".
        assert _spin_until(mon, lambda: status("toppler") is not None
                           and _level(status("toppler")) == 2, 120), status("toppler")
        st = status("toppler")
        assert st.message.startswith("diverged: |phi| or |psi| reached 80 deg")
        assert value(st, "status") == "diverged"
        # The LQR-controlled sim: running, then paused, then the controller stops.
        assert _spin_until(mon, lambda: status("paused") is not None
                           and int(value(status("paused"), "accepted")) > 20, 120)
        assert call_service(mon, Trigger, "/paused/pause", Trigger.Request()).success
        assert stop(lqr) == 0
        warned = sim_log.read_text().count("no command for")  # (0 unless very loaded)
        diags.clear()
        spin_for(mon, 4.0)  # 4 command timeouts
        st = status("paused")
        assert st is not None and st.message == "paused" and _level(st) == 0, st
        assert value(st, "watchdog_trips") == str(warned)
        assert sim_log.read_text().count("no command for") == warned
        # Resumed with no controller: the watchdog does its job again.
        assert call_service(mon, Trigger, "/paused/resume", Trigger.Request()).success
        assert _spin_until(mon, lambda: sim_log.read_text().count("no command for") > warned,
                           30)
        assert _spin_until(mon, lambda: status("paused").message.startswith("watchdog"), 30)
    finally:
        mon.close()
        codes = [stop(sim), stop(toppler)]
        stop(lqr)
    assert codes == [0, 0]


def test_the_watchdog_sleeps_in_lockstep_where_nothing_moves_without_a_command(tmp_path):
    """In lockstep the sim takes no step without the command of the current state: a
    controller that stops answering leaves the chain where it is, so no watchdog trips (a
    trip would only change the repeats of the waiting state, and with them a lockstep bag on
    a loaded machine). Switched to free running, the watchdog does its job again."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    domain = new_domain()
    mon = Monitor(domain)
    diags = []
    mon.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    sim_log = tmp_path / "sim.log"
    sim = start("snake_glider_sim", "sim", {"lockstep": "true", "real_time_factor": 1.0,
                                            "command_timeout_s": 0.1,
                                            "initial_condition": "fixed_point"},
                domain, sim_log, ("-r", "__ns:=/locked"))
    lqr = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr.log",
                ("-r", "__ns:=/locked"))
    try:
        def status():
            mine = _ours(diags, "/locked/sim: commands")
            return mine[-1] if mine else None

        def value(st, key):
            return next(v.value for v in st.values if v.key == key)

        assert _spin_until(mon, lambda: status() is not None
                           and int(value(status(), "accepted")) > 20, 120)
        assert stop(lqr) == 0
        diags.clear()
        spin_for(mon, 2.0)  # 20 command timeouts
        st = status()
        assert st is not None and value(st, "watchdog_trips") == "0", st
        assert not st.message.startswith("watchdog"), st.message
        assert "no command for" not in sim_log.read_text()
        r = call_service(mon, SetParameters, "/locked/sim/set_parameters",
                         SetParameters.Request(parameters=[Parameter(
                             "lockstep", value=False).to_parameter_msg()]))
        assert r.results[0].successful, r.results[0].reason
        assert _spin_until(mon, lambda: "no command for 0.1 s" in sim_log.read_text(), 30), \
            sim_log.read_text()[-2000:]
    finally:
        mon.close()
        codes = [stop(sim)]
        stop(lqr)
    assert codes == [0]
