"""One hand-off of the lockstep loop on this machine: the latency from a ``publish()`` in one
process to the ``take`` in another (the way the nodes' hot loops take: ros/hot_loop.py's wait
on one subscription, then a raw take), for two readers of one topic, in the order the writer
matched them. Not a test: prints.

    .venv/bin/python benchmarks/bench_handoff.py [--seconds 6]

Reader A is discovered before the writer is created, reader B after it has matched A (Fast
DDS then serves its matched readers in that order inside ``publish()``). The writer sends a
state-sized message (2652 bytes, n = 20) every 2 ms carrying its CLOCK_MONOTONIC time; each
reader takes it and notes the difference (one machine: one monotonic clock). A lockstep period
holds two such hand-offs (the state to the controller, its command back to the simulator),
each with the recorder as a second reader.
"""
import argparse
import os
import struct
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

READER = r"""
import struct, sys, time
from snake_glider_sim.ros import environment
environment.apply_defaults()
import numpy as np
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from snake_glider_msgs.msg import ChainState
rclpy.init()
node = Node("handoff_reader_" + sys.argv[1])
sub = node.create_subscription(ChainState, "handoff", lambda m: None, 100, raw=True)
ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
lat = []
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    ws.clear_entities()
    with sub.handle:
        ws.add_subscription(sub.handle)
    ws.wait(100_000_000)
    while True:
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, True)
        if got is None:
            break
        lat.append((time.monotonic_ns() - struct.unpack_from("<q", got[0], 8)[0]) / 1e3)
lat = np.array(lat[50:])
print(f"reader {sys.argv[1]} (matched {sys.argv[3]}): {len(lat)} messages, latency p50 "
      f"{np.median(lat):.0f} us, mean {lat.mean():.0f} us, "
      f"p99 {np.percentile(lat, 99):.0f} us", flush=True)
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="sending time, s")
    args = ap.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_stack import env_for, stop_all  # (the stack benchmark's environment and stop)

    env = env_for(int(os.environ.get("ROS_DOMAIN_ID", "175")))
    env["PYTHONPATH"] = os.pathsep.join([REPO] + [p for p in os.environ.get(
        "PYTHONPATH", "").split(os.pathsep) if p])
    os.environ.update({k: v for k, v in env.items() if k.startswith(("ROS_", "FAST"))})
    sys.path.insert(0, REPO)
    from snake_glider_sim.ros import environment

    environment.apply_defaults()
    import rclpy
    from rclpy.node import Node

    from snake_glider_msgs.msg import ChainState

    life = str(args.seconds + 12.0)
    readers = [subprocess.Popen([sys.executable, "-c", READER, "A", life, "first"],
                                env=env, cwd=REPO)]
    try:
        time.sleep(3.0)  # (A's process up and discovered before the writer exists)
        rclpy.init()
        node = Node("handoff_writer")
        pub = node.create_publisher(ChainState, "handoff", 100)
        t0 = time.monotonic()
        while pub.get_subscription_count() < 1 and time.monotonic() - t0 < 30:
            time.sleep(0.01)
        if pub.get_subscription_count() < 1:
            raise SystemExit("reader A was not matched within 30 s")
        readers.append(subprocess.Popen([sys.executable, "-c", READER, "B",
                                         str(args.seconds + 8.0), "second"], env=env, cwd=REPO))
        while pub.get_subscription_count() < 2 and time.monotonic() - t0 < 60:
            time.sleep(0.01)
        if pub.get_subscription_count() < 2:
            raise SystemExit("reader B was not matched within 60 s")
        time.sleep(2.0)
        raw = bytearray(b"\x00\x01\x00\x00" + bytes(2648))
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            struct.pack_into("<q", raw, 8, time.monotonic_ns())
            pub.publish(bytes(raw))
            time.sleep(0.002)
        for p in readers:
            p.wait(timeout=60)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        stop_all(readers)


if __name__ == "__main__":
    main()
