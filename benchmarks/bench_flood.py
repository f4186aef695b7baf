"""Command-flood benchmark: what a flood of invalid joint commands costs the lockstep loop.
Not a test: prints.

    .venv/bin/python benchmarks/bench_flood.py [--seconds 8] [--rate-hz 720]

A lockstep simulator (as fast as possible, n = 3) with the LQR controller; from this process
a flood of invalid JointCommand messages on ``joint_command`` (unknown joint names: they are
deserialised and checked before being refused). Printed side by side, measured by this
process over the same kind of window: states per wall second without and with the flood, the
ratio, the watchdog trips and the refusals counted on ``/diagnostics``.
"""
import argparse
import os
import signal
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, "test"))
from ros_helpers import Monitor, start, stop  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--rate-hz", type=float, default=720.0)
    ap.add_argument("--domain", type=int, default=181)
    args = ap.parse_args()
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import serialize_message
    from snake_glider_msgs.msg import ChainState, JointCommand

    logs = os.path.join(REPO, "build", "bench_flood")
    os.makedirs(logs, exist_ok=True)
    sim = start("snake_glider_sim", "sim", {"lockstep": "true", "real_time_factor": 0.0,
                                            "initial_condition": "fixed_point"},
                args.domain, os.path.join(logs, "sim.log"))
    lqr = start("snake_glider_control", "lqr", {}, args.domain, os.path.join(logs, "lqr.log"))
    mon = Monitor(args.domain)
    try:
        diags = []
        mon.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
        # (the monitor's own state subscription would be one more reader: only stamps here)
        stamps = []
        mon.node.create_subscription(ChainState, "state", lambda m: stamps.append(
            m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), 1000)
        pub = mon.node.create_publisher(JointCommand, "joint_command", 10)
        bad = JointCommand()
        bad.mode = JointCommand.MODE_EFFORT
        bad.joint_names = ["no_such_joint_1", "no_such_joint_2"]
        bad.effort = [0.0, 0.0]
        raw = serialize_message(bad)
        ex = SingleThreadedExecutor(context=mon.context)
        ex.add_node(mon.node)

        def window(flood):
            n0, t0 = len(stamps), time.monotonic()
            next_pub, sent = t0, 0
            while time.monotonic() - t0 < args.seconds:
                now = time.monotonic()
                while flood and next_pub <= now:
                    pub.publish(raw)
                    sent += 1
                    next_pub += 1.0 / args.rate_hz
                ex.spin_once(timeout_sec=0.0005 if flood else 0.02)
            wall = time.monotonic() - t0
            return (len(stamps) - n0) / wall, sent / wall

        t0 = time.monotonic()
        while len(stamps) < 100 and time.monotonic() - t0 < 120:
            ex.spin_once(timeout_sec=0.05)
        if len(stamps) < 100:
            raise SystemExit("bench_flood: the lockstep glide did not start")

        def counts():
            ex.spin_once(timeout_sec=0.01)
            t1 = time.monotonic()
            while time.monotonic() - t1 < 1.2:   # (diagnostics at 1 Hz: a fresh one)
                ex.spin_once(timeout_sec=0.05)
            kv = {k.key: k.value for k in diags[-1].status[0].values} if diags else {}
            return int(kv.get("watchdog_trips", 0)), int(kv.get("unknown_joint_names", 0))

        quiet, _ = window(False)
        trips0, refused0 = counts()
        flooded, sent = window(True)
        trips1, refused1 = counts()
        again, _ = window(False)
        print(f"lockstep n = 3 + lqr, {args.seconds:g} s windows, flood of invalid commands "
              f"(unknown joint names) at {sent:.0f}/s:")
        print(f"  states per wall second: no flood {quiet:.0f}, flood {flooded:.0f}, "
              f"no flood again {again:.0f}")
        print(f"  kept during the flood: {100 * flooded / quiet:.0f} % (goal >= 80 %)")
        print(f"  watchdog trips during the flood: {trips1 - trips0}; refused "
              f"{refused1 - refused0} of {sent * args.seconds:.0f} sent")
        ex.remove_node(mon.node)
    finally:
        mon.close()
        stop(lqr)
        stop(sim)


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(143))
    main()
