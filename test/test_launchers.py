"""The launchers over real processes: glide and replay own what they start.

glide and ``replay --serve`` are started in their own session with a unique tag in their
environment; every process they start inherits the tag (whatever session or group it moves
to), so "nothing left behind" is checked by scanning /proc for the tag and for the session.
"""
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import uuid

import pytest

from ros_helpers import REPO, new_domain, ros_env

pytestmark = pytest.mark.ros

EXAMPLE = os.path.join(REPO, "bags", "example", "lqr_n3_3s")  # a rosbag2 bag folder
EXAMPLE_MCAP = os.path.join(EXAMPLE, "lqr_n3_3s_0.mcap")
TAG_VAR = "SNAKE_GLIDER_LAUNCHER_TAG"
ROS2_RUN = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_sim"]


def _stat(pid):
    with open(f"/proc/{pid}/stat") as fh:
        return fh.read().rsplit(")", 1)[1].split()  # state, ppid, pgrp, session, ...


def processes_of(tag, sid):
    """[(pid, cmdline)] of live processes carrying ``tag`` or in session ``sid``."""
    found = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            fields = _stat(name)
            if fields[0] in "ZX":
                continue
            with open(f"/proc/{name}/environ", "rb") as fh:
                mine = f"{TAG_VAR}={tag}".encode() in fh.read().split(b"\0")
            if mine or int(fields[3]) == sid:
                with open(f"/proc/{name}/cmdline", "rb") as fh:
                    found.append((int(name), fh.read().replace(b"\0", b" ").decode()[:160]))
        except (OSError, IndexError):
            continue
    return found


class Launched:
    """``ros2 run snake_glider_sim EXE ARGS`` in a new session, tagged."""

    def __init__(self, exe, args, domain=None):
        self.tag = uuid.uuid4().hex
        env = ros_env(domain if domain is not None else 0)
        if domain is None:
            del env["ROS_DOMAIN_ID"]
        env[TAG_VAR] = self.tag
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(ROS2_RUN + [exe, *args], env=env, cwd=REPO,
                                     start_new_session=True, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)

    def wait_handlers(self, timeout=20.0):
        """Until the launcher has its own SIGTERM handler (its first line of code has run)."""
        while time.monotonic() - self.t0 < timeout:
            try:
                with open(f"/proc/{self.proc.pid}/status") as fh:
                    caught = int([line for line in fh if line.startswith("SigCgt")][0]
                                 .split()[1], 16)
            except (OSError, IndexError):
                return
            if caught & (1 << (signal.SIGTERM - 1)):
                return
            time.sleep(0.005)

    def finish(self, timeout=90):
        out, _ = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out

    def leftovers(self, grace=1.0):
        deadline = time.monotonic() + grace
        left = processes_of(self.tag, self.proc.pid)
        while left and time.monotonic() < deadline:
            time.sleep(0.05)
            left = processes_of(self.tag, self.proc.pid)
        return left

    def kill_all(self):
        """Teardown after a failed check: nothing of this launch may survive the test."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()
        for pid, _ in processes_of(self.tag, self.proc.pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.fixture
def launch():
    launched = []

    def start(exe, *args, domain=None):
        launched.append(Launched(exe, list(args), domain))
        return launched[-1]
    yield start
    for item in launched:
        item.kill_all()


def assert_one_clean_line(out, prefix):
    lines = out.strip().splitlines()
    assert "Traceback" not in out and "KeyboardInterrupt" not in out \
        and "ExternalShutdownException" not in out, out
    assert len(lines) == 1 and lines[0].startswith(prefix), out


class StateWatch:
    """An in-test node on ``domain`` subscribed to the absolute topic ``topic``."""

    def __init__(self, domain, topic):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from snake_glider_msgs.msg import ChainState

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE",
                              ros_env(domain)["FASTDDS_DEFAULT_PROFILES_FILE"])
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain)
        self.node = Node("launcher_test_watch", context=self.context)
        self.states = []
        self.node.create_subscription(ChainState, topic, self.states.append, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def wait_for_time(self, t_s, timeout, proc):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout and proc.poll() is None:
            self.executor.spin_once(timeout_sec=0.05)
            if self.states and self.states[-1].header.stamp.sec + \
                    self.states[-1].header.stamp.nanosec * 1e-9 >= t_s:
                return True
        return False

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def bag_topics(folder):
    from mcap.reader import make_reader

    mcaps = [f for f in os.listdir(folder) if f.endswith(".mcap")]
    assert len(mcaps) == 1, os.listdir(folder)
    with open(os.path.join(folder, mcaps[0]), "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = summary.statistics.channel_message_counts
    return {c.topic: counts.get(cid, 0) for cid, c in summary.channels.items()}


def bag_end_time(folder):
    from mcap.reader import make_reader

    mcap = [f for f in os.listdir(folder) if f.endswith(".mcap")][0]
    with open(os.path.join(folder, mcap), "rb") as fh:
        return make_reader(fh).get_summary().statistics.message_end_time


# --- glide: a stop signal at any moment stops everything it started ----------------------

@pytest.mark.parametrize("sig,delay", [(signal.SIGINT, 0.3), (signal.SIGTERM, 0.3),
                                       (signal.SIGINT, 1.5), (signal.SIGTERM, 1.5)],
                         ids=["SIGINT-0.3s", "SIGTERM-0.3s", "SIGINT-1.5s", "SIGTERM-1.5s"])
def test_glide_signalled_during_start_up_leaves_nothing(tmp_path, launch, sig, delay):
    g = launch("glide", "--duration", "1", "--no-rrd", "--output", str(tmp_path / "bag"),
               "--domain-id", str(new_domain()))
    g.wait_handlers()  # (before glide's first line runs, Python's defaults act)
    time.sleep(max(0.0, delay - (time.monotonic() - g.t0)))
    assert g.proc.poll() is None, g.finish()[1]
    g.proc.send_signal(sig)
    rc, out = g.finish(timeout=60)
    assert rc == 128 + sig, out
    assert_one_clean_line(out, f"glide: interrupted by {sig.name}")
    assert g.leftovers() == []


@pytest.mark.parametrize("sig,ns_args,ns", [
    (signal.SIGINT, ["--namespace", "/robot1"], "/robot1"),
    (signal.SIGTERM, ["--ros-args", "-r", "__ns:=/robot2"], "/robot2")],
    ids=["SIGINT-namespace", "SIGTERM-ros-args-ns"])
def test_glide_signalled_mid_glide_stops_cleanly(tmp_path, launch, sig, ns_args, ns):
    """Mid-glide: a watcher on the domain from ROS_DOMAIN_ID (no --domain-id) sees the
    namespaced state; after the signal the bag is finished and nothing is left."""
    domain = new_domain()
    watch = StateWatch(domain, f"{ns}/state")
    try:
        bag = tmp_path / "bag"
        g = launch("glide", "--duration", "60", "--real-time-factor", "1", "--no-rrd",
                   "--output", str(bag), *ns_args, domain=domain)
        assert watch.wait_for_time(0.5, 90, g.proc), f"no {ns}/state seen"
        g.proc.send_signal(sig)
        rc, out = g.finish(timeout=60)
    finally:
        watch.close()
    assert rc == 128 + sig, out
    # (the sim time is in the line once glide's own monitor has a state: the watcher here is
    # a subscriber too, so the sim may start before the monitor is up)
    assert_one_clean_line(out, f"glide: interrupted by {sig.name} during the glide")
    assert "stopped sim (0), lqr (0), record (0)" in out, out
    assert g.leftovers() == []
    topics = bag_topics(bag)  # the recorder finished the bag: it has a summary
    assert topics.get(f"{ns}/state", 0) >= 50 and "/state" not in topics, topics
    assert f"{ns}/joint_command" in topics and "/clock" in topics, topics


def test_glide_domain_namespace_and_outputs(tmp_path, launch):
    """ROS_DOMAIN_ID is used; --namespace moves sim, controller, recorder and glide's own
    monitor (else the run would not complete); the bag folder, <folder>.rrd and
    <folder>_logs are where the summary says."""
    domain = new_domain()
    bag = tmp_path / "run"
    g = launch("glide", "--duration", "1", "--namespace", "robot1", "--output", str(bag),
               domain=domain)
    rc, out = g.finish(timeout=120)
    assert rc == 0, out
    assert "Traceback" not in out
    assert f"ROS domain {domain} (ROS_DOMAIN_ID), namespace /robot1" in out, out
    assert f"bag:   {bag}" in out and f"Rerun: {bag}.rrd" in out, out
    assert (bag / "metadata.yaml").is_file() and os.path.getsize(f"{bag}.rrd") > 1000
    assert (tmp_path / "run_logs" / "sim.log").is_file()
    topics = bag_topics(bag)
    assert topics.get("/robot1/state", 0) >= 101 and "/state" not in topics, topics
    assert topics.get("/clock", 0) > 0, topics
    assert bag_end_time(bag) < 10e9  # log_time is sim time (use_sim_time), not wall time
    assert g.leftovers() == []


def test_two_robots_on_one_domain(tmp_path, launch):
    """The README's two-robot snippet: two glides on one domain in /robot1 and /robot2, the
    second without a /clock of its own; each bag has its own robot's topics."""
    domain = new_domain()
    g1 = launch("glide", "--duration", "1", "--no-rrd", "--namespace", "/robot1",
                "--output", str(tmp_path / "robot1"), domain=domain)
    g2 = launch("glide", "--duration", "1", "--no-rrd", "--namespace", "/robot2", "--no-clock",
                "--controller", "torque_undulation", "--output", str(tmp_path / "robot2"),
                domain=domain)
    (rc1, out1), (rc2, out2) = g1.finish(timeout=120), g2.finish(timeout=120)
    assert rc1 == 0 and rc2 == 0, (out1, out2)
    t1, t2 = bag_topics(tmp_path / "robot1"), bag_topics(tmp_path / "robot2")
    assert t1.get("/robot1/state", 0) >= 101 and "/robot2/state" not in t1, t1
    assert t2.get("/robot2/state", 0) >= 101 and "/robot1/state" not in t2, t2
    assert bag_end_time(tmp_path / "robot1") < 10e9  # sim time from its own /clock
    assert bag_end_time(tmp_path / "robot2") > 1e18  # wall time: no clock of its own
    assert g1.leftovers() == [] and g2.leftovers() == []


@pytest.mark.parametrize("case", ["mcap_name", "exists", "rrd_exists", "logs_exist",
                                  "rrd_symlink", "duration", "ros_args", "namespace",
                                  "long_namespace", "stall_timeout", "domain"])
def test_glide_refuses_bad_arguments_in_one_line(tmp_path, launch, case):
    (tmp_path / "taken").mkdir()
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    (tmp_path / "r.rrd").write_text("an older replay")
    (tmp_path / "l_logs").mkdir()
    (tmp_path / "s.rrd").symlink_to(precious)
    args = {"mcap_name": ["--output", str(tmp_path / "x.mcap")],
            "exists": ["--output", str(tmp_path / "taken")],
            # the .rrd and the logs folder are outputs too: not written over either
            "rrd_exists": ["--output", str(tmp_path / "r")],
            "logs_exist": ["--output", str(tmp_path / "l")],
            # and never through a symbolic link, --overwrite or not
            "rrd_symlink": ["--output", str(tmp_path / "s"), "--overwrite"],
            "duration": ["--duration", "nan"],
            "ros_args": ["--ros-args", "-p", "n_links:=4"],
            "namespace": ["--namespace", "/1robot"],
            # (300 characters: the children started, then glide died with a traceback)
            "long_namespace": ["--namespace", "r" * 300],
            "stall_timeout": ["--stall-timeout-s", "0"],
            "domain": []}[case]
    g = launch("glide", "--duration", "1", *args,
               domain=None if case != "domain" else "x")
    rc, out = g.finish(timeout=60)
    assert rc == 2, out
    assert_one_clean_line(out, "glide: error:")
    assert g.leftovers() == []
    assert precious.read_text() == "keep me"
    assert (tmp_path / "r.rrd").read_text() == "an older replay"


def test_second_glide_on_a_busy_domain_is_refused(tmp_path, launch):
    """Two glides on one domain and namespace would share one state topic: the second (or
    whichever sees two publishers first) stops instead of reporting the other's glide."""
    domain = new_domain()
    g1 = launch("glide", "--duration", "1e5", "--no-rrd", "--output", str(tmp_path / "a"),
                domain=domain)
    try:
        # (until the first glide's sim publishes, not a fixed time: its start-up takes several
        # seconds on a loaded 2-core machine, and the second must come after it)
        watch = StateWatch(domain, "/state")
        try:
            assert watch.wait_for_time(0.0, 90, g1.proc), g1.proc.poll()
        finally:
            watch.close()
        g2 = launch("glide", "--duration", "3", "--no-rrd", "--output", str(tmp_path / "b"),
                    domain=domain)
        rc, out = g2.finish(timeout=120)
        assert g2.leftovers() == []
    finally:
        if g1.proc.poll() is None:
            g1.proc.send_signal(signal.SIGTERM)
        rc1, out1 = g1.finish(timeout=60)
    assert g1.leftovers() == []
    # Usually the second sees the first's states before its own sim is up; on a loaded
    # machine the first can see the second's publisher first: then it is the one to stop.
    refused = [o for r, o in ((rc, out), (rc1, out1))
               if r != 0 and "another simulator publishes /state" in o]
    assert refused, (out, out1)


# --- replay --serve: stopping it stops the rerun server and frees the ports ---------------

def free_ports(n):
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def listening(ports):
    out = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout
    return sorted(line.split()[3] for line in out.splitlines()
                  if int(line.split()[3].rsplit(":", 1)[1]) in ports)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_serve_stops_its_server_and_frees_the_ports(tmp_path, launch, sig):
    grpc, web = free_ports(2)
    srv = launch("replay", EXAMPLE, "--serve", "--grpc-port", str(grpc), "--web-port", str(web))
    t0 = time.monotonic()
    while listening([grpc, web]) != sorted([f"127.0.0.1:{grpc}", f"127.0.0.1:{web}"]):
        assert srv.proc.poll() is None, srv.finish()[1]
        assert time.monotonic() - t0 < 60, listening([grpc, web])
        time.sleep(0.2)
    # The ports are taken: a second server says so in one line, at once.
    second = launch("replay", EXAMPLE, "--serve", "--grpc-port", str(grpc), "--web-port",
                    str(web))
    rc2, out2 = second.finish(timeout=60)
    assert rc2 == 2 and f"127.0.0.1:{grpc} (--grpc-port) is not free" in out2, out2
    assert_one_clean_line(out2, "replay: error:")
    srv.proc.send_signal(sig)
    rc, out = srv.finish(timeout=30)
    assert rc == 0 and "Traceback" not in out, out
    assert srv.leftovers() == []
    assert listening([grpc, web]) == []
    for port in (grpc, web):  # free for the next server
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port))


# --- replay never writes over its input ---------------------------------------------------

@pytest.mark.parametrize("case", ["same_file", "same_file_via_link", "into_bag_folder_mcap",
                                  "into_bag_folder", "over_a_recording", "directory",
                                  "proc", "missing_directory"])
def test_replay_refuses_output(tmp_path, launch, case):
    rec = tmp_path / "rec.mcap"
    shutil.copy(EXAMPLE_MCAP, rec)
    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(EXAMPLE_MCAP, bag / "bag_0.mcap")
    other = tmp_path / "other.mcap"
    shutil.copy(EXAMPLE_MCAP, other)
    (tmp_path / "link.mcap").symlink_to(rec)
    src, out, msg = {
        "same_file": (rec, rec, "is the input"),
        "same_file_via_link": (rec, tmp_path / "link.mcap", "is the input"),
        "into_bag_folder_mcap": (bag, bag / "bag_0.mcap", "inside the input bag folder"),
        "into_bag_folder": (bag, bag / "view.rrd", "inside the input bag folder"),
        "over_a_recording": (rec, other, "is an MCAP recording"),
        "directory": (rec, tmp_path, "is a directory"),
        "proc": (rec, "/proc/x", "cannot write"),
        "missing_directory": (rec, tmp_path / "no" / "x.rrd", "no directory"),
    }[case]
    before = {p: open(p, "rb").read() for p in (rec, bag / "bag_0.mcap", other)}
    r = launch("replay", str(src), "--output", str(out))
    rc, text = r.finish(timeout=120)
    assert rc == 2, text
    assert_one_clean_line(text, "replay: error:")
    assert msg in text, text
    assert {p: open(p, "rb").read() for p in before} == before
    assert sorted(os.listdir(bag)) == ["bag_0.mcap"]
