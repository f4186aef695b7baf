"""Helpers for the ROS 2 integration tests: real processes on a private ROS_DOMAIN_ID."""
import os
import re
import signal
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_next_domain = [10 + (os.getpid() % 50) * 4]


def new_domain():
    _next_domain[0] += 1
    return _next_domain[0] % 230 + 1


def ros_env(domain):
    # (rclpy in the test process may leave odd entries in os.environ; pass only valid names)
    env = {k: v for k, v in os.environ.items() if "=" not in k and k}
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTDDS_DEFAULT_PROFILES_FILE=os.path.join(
                   REPO, "snake_glider_sim", "data", "fastdds_localhost.xml"),
               ROS_LOG_DIR=os.path.join(REPO, "build", "ros_log"),
               # rerun CLIs started through rerun_env.analytics_off_env: analytics off there
               SNAKE_GLIDER_RERUN_HOME=os.path.join(REPO, "build", "rerun_home"))
    return env


#: A log line of Fast DDS itself (time, then [CATEGORY Level], in ANSI colours on a terminal or
#: not), e.g. "[RTPS_TRANSPORT_SHM Error] Failed init_port" for a shared-memory port that a
#: killed process left in /dev/shm on this machine: the middleware's, not the node's output.
_ANSI = r"(?:\x1b\[[0-9;]*m)*"
FASTDDS_LOG_LINE = re.compile(rf"^{_ANSI}\d{{4}}-\d\d-\d\d \d\d:\d\d:\d\d\.\d+ {_ANSI}\["
                              rf"{_ANSI}[A-Z_]+{_ANSI} (?:Error|Warning|Info)\]")


def error_lines(stderr):
    """A process's non-blank stderr lines, Fast DDS's own log lines (FASTDDS_LOG_LINE) left
    out: what the tests of one-line refusals count."""
    return [line for line in stderr.splitlines()
            if line.strip() and not FASTDDS_LOG_LINE.match(line)]


def start(package, exe, params, domain, log_path, ros_args=()):
    """``ros2 run package exe --ros-args -p k:=v ... *ros_args`` (e.g. ``("-r", "__ns:=/r1")``)."""
    cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", package, exe, "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    cmd += list(ros_args)
    log = open(log_path, "w")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=ros_env(domain),
                            cwd=REPO)


def stop(proc, sig=signal.SIGINT, timeout=60):
    """Stop a node as glide and ros2 launch do: ``sig`` (SIGINT), then SIGTERM, then SIGKILL,
    waiting ``timeout`` s after each of the first two (it only bounds the wait: a clean exit
    can take tens of seconds on a loaded 2-core machine). A node that exits cleanly on the
    SIGTERM returns 0 and passes; one that needs SIGKILL returns -9 and fails its test.
    (Fresh-clone CI: a controller twice gave no sign of its SIGINT, for 20 s on a machine at
    load ~10 and for 60 s with one core busy; the cause is open, see issue #19.)"""
    for s_ in (sig, signal.SIGTERM):
        if proc.poll() is not None:
            break
        proc.send_signal(s_)
        try:
            proc.wait(timeout=timeout if s_ == sig else 30)
        except subprocess.TimeoutExpired:
            print(f"ros_helpers.stop: pid {proc.pid} still running {timeout if s_ == sig else 30}"
                  f" s after {signal.Signals(s_).name}", file=sys.stderr)
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    return proc.returncode


def bag_mcap(folder):
    """The MCAP file of a bag folder written by ``record`` (``<folder>/<name>_0.mcap``)."""
    folder = os.fspath(folder)
    return os.path.join(folder, os.path.basename(os.path.normpath(folder)) + "_0.mcap")


def published_count(sim_log):
    with open(sim_log) as fh:
        m = re.findall(r"published (\d+) state messages", fh.read())
    return int(m[-1]) if m else None


class Monitor:
    """An in-test rclpy node that keeps the latest ChainState (and all of them)."""

    def __init__(self, domain):
        os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                          FASTDDS_DEFAULT_PROFILES_FILE=ros_env(domain)[
                              "FASTDDS_DEFAULT_PROFILES_FILE"])
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from snake_glider_msgs.msg import ChainState

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain)
        self.node = Node("test_monitor", context=self.context)
        self.states = []
        self.node.create_subscription(ChainState, "state", self.states.append, 1000)

    def spin_until(self, predicate, timeout):
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=self.context)
        ex.add_node(self.node)
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            ex.spin_once(timeout_sec=0.05)
            if self.states and predicate(self.states[-1]):
                ex.remove_node(self.node)
                return True
        ex.remove_node(self.node)
        return False

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def executor(mon):
    """A single-threaded executor over a Monitor's node (remove the node when done)."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=mon.context)
    ex.add_node(mon.node)
    return ex


def spin_for(mon, seconds):
    """Spin a Monitor's node for ``seconds`` of wall time."""
    ex = executor(mon)
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        ex.spin_once(timeout_sec=0.02)
    ex.remove_node(mon.node)


def stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def call_service(mon, srv_type, name, request, timeout=60):
    """Call the service ``name`` from a Monitor's node and return its response (asserts that
    it is there and answers within ``timeout`` s)."""
    client = mon.node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=timeout), name
    future = client.call_async(request)
    ex = executor(mon)
    ex.spin_until_future_complete(future, timeout_sec=timeout)
    ex.remove_node(mon.node)
    mon.node.destroy_client(client)
    assert future.done(), f"{name} did not answer"
    return future.result()


FOXGLOVE = os.path.join(REPO, "test", "foxglove")


def foxglove_decode(mcap_path):
    """Every message of an MCAP file decoded by Foxglove's parsers (test/foxglove/decode.mjs,
    run with Node): the JSON it prints (counts, errors, first message of each topic)."""
    import json
    import shutil

    import pytest

    if shutil.which("node") is None or not os.path.isdir(os.path.join(FOXGLOVE, "node_modules")):
        pytest.fail("node and test/foxglove/node_modules are needed (make setup installs them)")
    r = subprocess.run(["node", os.path.join(FOXGLOVE, "decode.mjs"), str(mcap_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-2000:])
    return json.loads(r.stdout)


def without_repeats(items):
    """``items`` without the repeats of a message straight after it: while it waits for a
    command the sim repeats its state (the same bytes: the initial one until the first
    command, how many times depending on start-up; any other whose answer is late on a
    loaded machine)."""
    return [x for i, x in enumerate(items) if i == 0 or x != items[i - 1]]
