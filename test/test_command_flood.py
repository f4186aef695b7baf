"""A flood of invalid commands against a lockstep simulator with a real controller: the
watchdog never trips while the controller answers, the states keep coming, every refusal is
counted. (Before: ~720 invalid commands per second took a lockstep sim + lqr from 536 to 84
states per second and tripped the watchdog 5 times: with a history of one command, each bad
one pushed the controller's answer out before the sim took it. The cost in states per second
is measured by benchmarks/bench_flood.py, not asserted here.)"""
import time

import pytest

from ros_helpers import Monitor, new_domain, start, stamp, stop
from ros_helpers import executor as _executor

pytestmark = pytest.mark.ros


def test_flood_of_invalid_commands_never_trips_the_watchdog(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import serialize_message
    from snake_glider_msgs.msg import JointCommand

    domain = new_domain()
    # (command_timeout_s 1.5 s, not the default 0.5 s: on a loaded 2-core machine the
    # controller alone can be descheduled for half a second; the displaced answers of the
    # old design cost 0.2 s each, several in a row, and still tripped it)
    sim = start("snake_glider_sim", "sim", {"lockstep": "true", "real_time_factor": 0.0,
                                            "initial_condition": "fixed_point",
                                            "command_timeout_s": 1.5},
                domain, tmp_path / "sim.log")
    lqr = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr.log")
    mon = Monitor(domain)
    diags = []
    mon.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub = mon.node.create_publisher(JointCommand, "joint_command", 10)
    bad = JointCommand()
    bad.mode = JointCommand.MODE_EFFORT
    bad.joint_names = ["no_such_joint_1", "no_such_joint_2"]
    bad.effort = [0.0, 0.0]
    raw = serialize_message(bad)
    try:
        assert mon.spin_until(lambda m: stamp(m) > 1.0, 120), (tmp_path / "sim.log").read_text()
        ex = _executor(mon)
        sent = 0

        def window(flood, seconds=1.5):
            """Sim time the lockstep glide advances in ``seconds`` of wall time."""
            nonlocal sent
            t_a, t0 = stamp(mon.states[-1]), time.monotonic()
            next_pub = t0
            while time.monotonic() - t0 < seconds:
                while flood and next_pub <= time.monotonic():
                    pub.publish(raw)
                    sent += 1
                    next_pub += 1.0 / 720           # a 720/s flood
                ex.spin_once(timeout_sec=0.0005)
            return stamp(mon.states[-1]) - t_a
        # Interleaved windows with and without the flood, so that a change of the machine's
        # load meanwhile weighs on both alike.
        quiet = flooded = 0.0
        for _ in range(3):
            quiet += window(False)
            flooded += window(True)

        def counts():
            kv = {k.key: k.value for k in diags[-1].status[0].values} if diags else {}
            return {k: int(kv.get(k, 0)) for k in ("watchdog_trips", "unknown_joint_names",
                                                    "callback_errors")}
        # (a fresh diagnostics message, published after the flood)
        n_diag, t1 = len(diags), time.monotonic()
        while (len(diags) < n_diag + 2) and time.monotonic() - t1 < 30:
            ex.spin_once(timeout_sec=0.05)
        ex.remove_node(mon.node)
        c = counts()
        print(f"flood: {sent} sent; sim time advanced {quiet:.2f} s without, {flooded:.2f} s "
              f"with the flood in equal wall time; {c}")
        assert c["watchdog_trips"] == 0, c
        assert c["callback_errors"] == 0, c
        assert c["unknown_joint_names"] > 0, c            # refused and counted
        # The controller's answers are not lost to the flood: the glide goes on at a good
        # part of its pace. (A loose bound, relative within this run: the old design kept
        # 5 % (sim time 1.01 -> 1.26 s in 5 s); this one 59 to 109 % on a loaded machine;
        # benchmarks/bench_flood.py measures it.)
        assert flooded >= 0.25 * quiet, (flooded, quiet)
        assert sim.poll() is None and lqr.poll() is None
    finally:
        mon.close()
        assert stop(lqr) == 0
        assert stop(sim) == 0
