"""Fault injection over real processes (each test its own ROS_DOMAIN_ID): bad commands, bad
parameters, divergence, a killed controller, killed recorders, network exposure."""
import math
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from ros_helpers import (REPO, Monitor, bag_mcap, new_domain, published_count, ros_env, start,
                         stamp, stop)
from ros_helpers import call_service, error_lines, executor as _executor, spin_for as _spin_for

pytestmark = pytest.mark.ros


def _call(mon, srv_type, name, request, timeout=30):
    return call_service(mon, srv_type, name, request, timeout)


def test_bad_commands_are_refused_counted_and_logged_once(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from snake_glider_msgs.msg import JointCommand

    domain = new_domain()
    log = tmp_path / "sim.log"
    sim = start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                            "wait_for_command": "false", "max_effort": 0.01},
                domain, log)
    mon = Monitor(domain)
    diags = []
    mon.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub = mon.node.create_publisher(JointCommand, "joint_command", 10)
    try:
        assert mon.spin_until(lambda m: stamp(m) > 0.1, 30)
        while pub.get_subscription_count() < 1:
            _spin_for(mon, 0.1)

        def cmd(names=("joint_1", "joint_2"), effort=(0.0, 0.0), mode=0, t=1.0, **kw):
            c = JointCommand(mode=mode, joint_names=list(names), effort=list(effort), **kw)
            c.header.stamp.sec, c.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
            return c

        now = stamp(mon.states[-1])  # stamps as a controller would: a state's time
        good = cmd(t=now)
        bad = {
            "wrong_joint_count": cmd(names=("joint_1",), effort=(0.0,)),
            "unknown_joint_names": cmd(names=("joint_1", "tail")),
            "non_finite": cmd(effort=(float("nan"), 0.0)),
            "wrong_mode": cmd(mode=1, position=[0.0, 0.0], velocity=[0.0, 0.0],
                              acceleration=[0.0, 0.0]),
            "out_of_order_stamp": cmd(t=now / 2),
            "effort_clamped": cmd(effort=(1.0, -1.0), t=now),
        }
        pub.publish(good)
        _spin_for(mon, 0.3)
        for _ in range(5):
            for kind, msg in bad.items():
                if kind == "non_finite":
                    msg.effort = [float("inf") if _ % 2 else float("nan"), 0.0]
                pub.publish(msg)
                _spin_for(mon, 0.03)  # (a burst would overflow the DDS queue, not our count)
        n_before = len(mon.states)
        _spin_for(mon, 2.5)

        def counted():  # (the newest /diagnostics counts every refusal sent)
            counts = {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}
            return all(int(counts.get(kind, 0)) >= 5 for kind in bad)

        # (a loaded machine: fewer states in 2.5 s, the newest counts not yet published)
        t0 = time.monotonic()
        while (len(mon.states) <= n_before + 50 or not counted()) and \
                time.monotonic() - t0 < 30:
            _spin_for(mon, 0.1)
        assert len(mon.states) > n_before + 50  # still publishing
        for m in mon.states:  # never a non-finite number in the state
            values = list(m.euler) + list(m.joint_effort) + list(m.shape_angle) + \
                [m.head_velocity.x, m.head_velocity.y, m.head_velocity.z]
            assert all(math.isfinite(v) for v in values)
        # The clamped command was applied at the limit (before the watchdog zeroed it).
        assert max(abs(e) for m in mon.states for e in m.joint_effort) == pytest.approx(0.01)
        counts = {kv.key: kv.value for kv in diags[-1].status[0].values}
        for kind in bad:
            assert int(counts[kind]) >= 5, (kind, counts)
        assert int(counts["accepted"]) >= 1
        # WARN for the refusals (level is a byte); ERROR if the uncontrolled chain toppled
        # meanwhile (a slow machine: the test then outlasts the fixed point's instability)
        st = diags[-1].status[0]
        if counts["status"] == "diverged":
            assert st.level == b"\x02" and st.message.startswith("diverged"), st
        else:
            assert st.level == b"\x01" and "commands refused or clamped" in st.message, st
    finally:
        mon.close()
        assert stop(sim) == 0
    text = log.read_text()
    for kind in bad:
        assert text.count(f"({kind})") == 1, kind  # logged once per kind, not flooding


@pytest.mark.parametrize("param, message", [
    ("n_links:=1", "n_links must be in 2..100"),
    ("rate_hz:=-5.0", "rate_hz must be in 0.1..10000"),
    ("real_time_factor:=-0.5", "real_time_factor must be in 0.001..1000 or 0"),
    ("coefficient_file:=/nonexistent/table.csv", "file not found"),
    ("n_links:=abc", "expecting type 'INTEGER'"),
])
def test_bad_startup_parameters_exit_with_one_line_error(param, message):
    r = subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                        "snake_glider_sim", "sim", "--ros-args", "-p", param],
                       capture_output=True, text=True, env=ros_env(new_domain()), timeout=60,
                       cwd=REPO)
    assert r.returncode == 2
    err = error_lines(r.stderr)
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], r.stderr


def test_runtime_parameter_change_rejected_keeps_old_value(tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    domain = new_domain()
    sim = start("snake_glider_sim", "sim", {}, domain, tmp_path / "sim.log")
    mon = Monitor(domain)
    try:
        bad = Parameter(name="real_time_factor",
                        value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                             double_value=-2.0))
        r = _call(mon, SetParameters, "/sim/set_parameters",
                  SetParameters.Request(parameters=[bad]))
        assert not r.results[0].successful and "real_time_factor" in r.results[0].reason
        g = _call(mon, GetParameters, "/sim/get_parameters",
                  GetParameters.Request(names=["real_time_factor"]))
        assert g.values[0].double_value == 1.0
        ok = Parameter(name="real_time_factor",
                       value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.0))
        r = _call(mon, SetParameters, "/sim/set_parameters", SetParameters.Request(parameters=[ok]))
        assert r.results[0].successful
    finally:
        mon.close()
        assert stop(sim) == 0


@pytest.mark.parametrize("on_divergence", ["freeze", "reset"])
def test_divergence_is_reported_and_sim_keeps_publishing(tmp_path, on_divergence):
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    domain = new_domain()
    sim = start("snake_glider_sim", "sim", {"wait_for_command": "false", "real_time_factor": 4.0,
                                            "on_divergence": on_divergence}, domain,
                tmp_path / "sim.log")
    mon = Monitor(domain)
    clocks = []
    mon.node.create_subscription(Clock, "/clock", clocks.append, 100)
    try:
        if on_divergence == "freeze":
            assert mon.spin_until(lambda m: m.status == 1, 60), "never diverged"
            frozen = mon.states[-1]
            n, c = len(mon.states), len(clocks)
            _spin_for(mon, 1.0)
            t0 = time.monotonic()  # (4 x 100 Hz: ~400 of each in 1 s, fewer when loaded)
            while (len(mon.states) - n <= 100 or len(clocks) - c <= 100) and \
                    time.monotonic() - t0 < 30:
                _spin_for(mon, 0.1)
            later = mon.states[-1]
            assert len(mon.states) - n > 100 and len(clocks) - c > 100
            assert later.status == 1 and list(later.euler) == list(frozen.euler)
            assert stamp(later) > stamp(frozen)  # /clock and stamps go on
            assert _call(mon, Trigger, "pause", Trigger.Request()).success  # services answer
        else:
            assert mon.spin_until(lambda m: stamp(m) > 0.3, 60)
            # Topples, then starts again from the initial condition (stamps back to 0).
            assert mon.spin_until(lambda m: any(stamp(a) > stamp(b) + 0.2 for a, b in
                                                zip(mon.states[-60:-1], mon.states[-59:])), 60)
            assert all(m.status == 0 for m in mon.states)
    finally:
        mon.close()
        assert stop(sim) == 0
    assert "chain toppled" in (tmp_path / "sim.log").read_text()


def test_killed_controller_watchdog_then_new_controller_takes_over(tmp_path):
    from snake_glider_msgs.msg import JointCommand
    from snake_glider_msgs.srv import Reset

    domain = new_domain()
    log = tmp_path / "sim.log"
    sim = start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                            "command_timeout_s": 0.3}, domain, log)
    lqr = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr1.log")
    mon = Monitor(domain)
    lqr2 = None
    try:
        assert mon.spin_until(lambda m: stamp(m) > 1.0, 60)
        lqr.send_signal(signal.SIGKILL)
        lqr.wait()
        t_kill = time.time()  # (the clock of the log lines' time stamps)
        assert mon.spin_until(lambda m: all(e == 0.0 for e in m.joint_effort), 30)
        # Soon after the timeout, by the simulator's own time stamp of its watchdog line (not
        # when this monitor gets the zero torques: its delivery lags on a loaded 2-core
        # machine, CI measured 0.99 s). No lower bound: the last command reached the
        # simulator some unknown time before the kill (0.24 s seen).
        tripped = re.findall(r"\[(\d+\.\d+)\] \[[^]]*\]: no command for 0\.3 s",
                             log.read_text())
        assert tripped, log.read_text()[-2000:]
        assert float(tripped[-1]) - t_kill < 0.3 + 2.0
        commands = []
        mon.node.create_subscription(JointCommand, "joint_command", commands.append, 100)
        lqr2 = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr2.log")
        # Wait for the new controller's first command, not a fixed time: its start-up (imports,
        # fixed point, LQR gains) takes several seconds on a loaded 2-core machine.
        assert mon.spin_until(lambda m: len(commands) > 0, 90), "second controller never commanded"
        r = _call(mon, Reset, "reset", Reset.Request(to_fixed_point=True))
        assert r.success
        mon.states.clear()
        assert mon.spin_until(lambda m: stamp(m) > 3.0, 60)
        late = mon.states[-1]
        assert late.status == 0 and max(abs(v) for v in late.euler[:2]) < math.radians(5)
        assert any(abs(e) > 0 for m in mon.states for e in m.joint_effort)  # commanded again
    finally:
        mon.close()
        if lqr2 is not None:
            stop(lqr2)
        assert stop(sim) == 0


def _count_states_front_to_back(path):
    from snake_glider_sim.ros.bag import ReplayError
    from snake_glider_sim.ros.rrd import _read_states

    try:
        states, warning = _read_states(str(path))
    except ReplayError:
        return 0, None
    return len(states), warning


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGKILL"])
def test_recorder_signals(tmp_path, sig):
    from mcap.reader import make_reader

    domain = new_domain()
    folder = tmp_path / "rec"
    out = bag_mcap(folder)
    rec = start("snake_glider_sim", "record", {"output": str(folder), "chunk_size": 16384},
                domain, tmp_path / "rec.log")
    time.sleep(2.0)
    sim = start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                            "wait_for_command": "false",
                                            "min_subscribers": 2}, domain, tmp_path / "sim.log")
    mon = Monitor(domain)
    try:
        assert mon.spin_until(lambda m: stamp(m) > 2.0, 60)
        n_seen = len(mon.states)
        rec.send_signal(getattr(signal, sig))
        rec.wait(timeout=20)
    finally:
        mon.close()
        stop(sim)
    n_file, warning = _count_states_front_to_back(out)
    if sig == "SIGKILL":
        # Every completed chunk survives; at most one chunk (16 KiB here) of messages is
        # lost, i.e. chunk_size / (state + joint_states + clock bytes per period) periods.
        assert warning is not None or n_file >= n_seen
        assert n_file >= n_seen - 16384 // 1000 - 5, (n_file, n_seen)
    else:
        assert rec.returncode == 0
        with open(out, "rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None and summary.statistics is not None  # finished file
        assert warning is None and n_file >= n_seen - 2


def _domain_below_ephemeral_ports():
    """A fresh domain whose RTPS ports (7400 + 250 d up to 250 more) lie below the kernel's
    ephemeral ports: every participant also binds two UDP sockets on ephemeral ports (one on
    the eth0 address: Fast DDS's own, docs/failure_behaviour.md), and in a higher domain one
    of those can fall inside the RTPS range by chance (seen: domain 192, 192.0.2.2:55575)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as fh:
            low = int(fh.read().split()[0])
    except (OSError, ValueError, IndexError):
        low = 32768  # (Linux's default)
    for _ in range(232):
        domain = new_domain()
        if 7400 + 250 * (domain + 1) <= low:
            return domain
    pytest.skip(f"no ROS domain has its RTPS ports below the ephemeral ports ({low}..)")


def test_network_exposure_localhost_only(tmp_path):
    """DDS discovery is limited to localhost and the Rerun server binds 127.0.0.1."""
    domain = _domain_below_ephemeral_ports()
    sim = start("snake_glider_sim", "sim", {}, domain, tmp_path / "sim.log")
    try:
        # The RTPS locators (ports 7400 + 250 * domain + ...) are bound to loopback only.
        # Polled: the node binds them only once its (slow, on 2 cores) start-up is done.
        base = 7400 + 250 * domain
        rtps = []
        for _ in range(120):
            time.sleep(0.5)
            sockets = subprocess.run(["ss", "-uanpH"], capture_output=True, text=True).stdout
            rtps = [line.split()[3] for line in sockets.splitlines()
                    if f"pid={sim.pid}," in line
                    and base <= int(line.split()[3].rsplit(":", 1)[1]) < base + 250]
            if len(rtps) >= 2 and "real-time factor" in (tmp_path / "sim.log").read_text():
                break
        # Read after start-up: right after fork the environment is not the exec'd one yet.
        env = open(f"/proc/{sim.pid}/environ", "rb").read().split(b"\0")
        assert b"ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in env
        assert rtps and all(addr.startswith("127.0.0.1:") for addr in rtps), rtps
    finally:
        stop(sim)
    example = os.path.join(REPO, "bags", "example", "lqr_n3_3s")
    # Free ports (the defaults 9876/9090 may be taken by anything on the machine).
    import socket

    socks = [socket.socket() for _ in range(2)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    grpc, web = (str(s.getsockname()[1]) for s in socks)
    for s in socks:
        s.close()

    def bound():
        lines = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout
        return sorted(addr for addr in (line.split()[3] for line in lines.splitlines())
                      if addr.rsplit(":", 1)[1] in (grpc, web))

    srv = subprocess.Popen([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                            "snake_glider_sim", "replay", example, "--serve", "--grpc-port",
                            grpc, "--web-port", web, "--output", str(tmp_path / "serve.rrd")],
                           env=ros_env(0), cwd=REPO, start_new_session=True,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        ports = []
        for _ in range(120):
            time.sleep(0.5)
            ports = bound()
            if len(ports) == 2 or srv.poll() is not None:
                break
        assert ports == sorted([f"127.0.0.1:{grpc}", f"127.0.0.1:{web}"]), ports
    finally:
        srv.send_signal(signal.SIGINT)
        try:
            out, _ = srv.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            srv.kill()
            out, _ = srv.communicate()
    # Stopping replay stopped its rerun server: nothing is left in its session, ports free.
    assert srv.returncode == 0 and "Traceback" not in out, out
    session = []
    for name in os.listdir("/proc"):
        try:
            fields = open(f"/proc/{name}/stat").read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] not in "ZX" and int(fields[3]) == srv.pid:
            session.append(name)
    assert session == [] and bound() == [], (session, bound())


def test_load_1khz_as_fast_as_possible_records_everything(tmp_path):
    """Short version of benchmarks/soak.py: 1 kHz of sim time, no real-time pacing."""
    from mcap.reader import make_reader

    domain = new_domain()
    folder = tmp_path / "load"
    out = bag_mcap(folder)
    rec = start("snake_glider_sim", "record", {"output": str(folder)}, domain,
                tmp_path / "rec.log")
    time.sleep(2.0)
    sim_log = tmp_path / "sim.log"
    sim = start("snake_glider_sim", "sim", {"rate_hz": 1000.0, "real_time_factor": 0.0,
                                            "initial_condition": "fixed_point",
                                            "wait_for_command": "false", "min_subscribers": 1,
                                            "end_time_s": 4.0}, domain, sim_log)
    t0 = time.monotonic()
    while "run complete" not in sim_log.read_text() and time.monotonic() - t0 < 300:
        time.sleep(0.5)
    time.sleep(1.0)
    assert stop(sim) == 0
    assert stop(rec) == 0
    published = published_count(sim_log)
    assert published == 4000  # 4000 periods of 1 ms (stamps 0.001 .. 4.000 s)
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        ids = {c.topic: cid for cid, c in summary.channels.items()}
        assert summary.statistics.channel_message_counts[ids["/state"]] == published
        meta = {m.name: m.metadata for m in reader.iter_metadata()}["snake_glider_run"]
    assert meta["dropped_states"] == "0"


def test_wait_for_nodes_holds_the_first_state_until_the_named_subscriber_is_there(tmp_path):
    """min_subscribers alone can be met by an onlooker while the recorder still connects
    (the bag then misses the first states): wait_for_nodes names who must be there."""
    from snake_glider_msgs.msg import ChainState

    domain = new_domain()
    sim = start("snake_glider_sim", "sim", {"wait_for_command": "false", "min_subscribers": 1,
                                            "initial_condition": "fixed_point",
                                            "wait_for_nodes": "late_recorder"},
                domain, tmp_path / "sim.log")
    mon = Monitor(domain)  # the onlooker: meets min_subscribers
    try:
        _spin_for(mon, 6.0)
        assert mon.states == [], "published before the named subscriber was there"
        late = mon.node.__class__("late_recorder", context=mon.context)
        got = []
        late.create_subscription(ChainState, "state", got.append, 10)
        ex = _executor(mon)
        ex.add_node(late)
        t0 = time.monotonic()
        while not got and time.monotonic() - t0 < 30:
            ex.spin_once(timeout_sec=0.05)
        ex.remove_node(late)
        ex.remove_node(mon.node)
        # (the first period: step 1, or 0 when the initial state is published first)
        assert got and got[0].step <= 1, "no state, or not from the start, for late_recorder"
        late.destroy_node()
    finally:
        mon.close()
        assert stop(sim) == 0
