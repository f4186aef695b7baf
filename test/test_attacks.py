"""Attacks on the simulator and controller nodes, per surface, over real processes.

Each surface is a table of attacks against ONE process (start-up attacks necessarily one
process each, run a few at a time): services (reset, step, pause/resume), parameters
(start-up, params file, run time), commands, state messages to controllers. Every attack
checks that the node is still alive and publishing, that the reply or log line names the
problem, and that no published state carries a non-finite number. Extreme finite values
(1e300, 1e-300, -0.0, huge integers) are part of every table.
"""
import math
import os
import subprocess
import sys
import time

import pytest

from ros_helpers import REPO, Monitor, error_lines, new_domain, ros_env, start, stamp, stop
from ros_helpers import executor as _executor, spin_for as _spin_for

pytestmark = pytest.mark.ros

BIG_U32 = 4294967295


# ---------------------------------------------------------------------------- helpers


class _Services:
    """Clients created once per process under test (creating one per call costs ~0.3 s)."""

    def __init__(self, mon):
        self.mon, self.clients = mon, {}

    def call(self, srv_type, name, request, timeout=30):
        client = self.clients.get(name)
        if client is None:
            client = self.clients[name] = self.mon.node.create_client(srv_type, name)
            assert client.wait_for_service(timeout_sec=timeout), name
        future = client.call_async(request)
        ex = _executor(self.mon)
        ex.spin_until_future_complete(future, timeout_sec=timeout)
        ex.remove_node(self.mon.node)
        assert future.done(), f"{name} did not answer"
        return future.result()


def _numbers(m):
    """Every float of a ChainState."""
    out = [m.head_position.x, m.head_position.y, m.head_position.z, m.orientation.x,
           m.orientation.y, m.orientation.z, m.orientation.w]
    for v in (m.head_velocity, m.angular_velocity, m.com_velocity, m.wind_velocity):
        out += [v.x, v.y, v.z]
    for arr in (m.euler, m.roll_pitch_yaw, m.shape_angle, m.shape_rate, m.joint_position,
                m.joint_velocity, m.joint_effort, m.angle_of_attack, m.sweep):
        out += list(arr)
    for p in list(m.link_points) + list(m.aero_force):
        out += [p.x, p.y, p.z]
    return out


def _alive_and_publishing(mon, proc, what, seconds=0.4, patience_s=10.0):
    """The node is alive and publishes a new state within ``seconds`` (or, on a loaded
    machine, within ``patience_s``), every one of them finite."""
    assert proc.poll() is None, f"node died after {what}"
    n = len(mon.states)
    _spin_for(mon, seconds)
    t0 = time.monotonic()
    while len(mon.states) <= n and time.monotonic() - t0 < patience_s:
        _spin_for(mon, 0.05)
    assert len(mon.states) > n, f"no state published after {what}"
    for m in mon.states[n - 1 if n else 0:]:
        assert all(math.isfinite(v) for v in _numbers(m)), f"non-finite state after {what}"


def _all_finite(mon):
    bad = [m for m in mon.states if not all(math.isfinite(v) for v in _numbers(m))]
    assert not bad, f"{len(bad)} published states carry a non-finite number"


def _rss_mib(pid):
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


# ---------------------------------------------------------------------------- start-up
def _params_file(tmp, name, text):
    path = os.path.join(tmp, name)
    with open(path, "w") as fh:
        fh.write(text)
    return path


# (ros args, text the one-line error must contain). Paths of params files are made below.
STARTUP_ATTACKS = [
    (["-p", "n_links:=10000"], "n_links must be in 2..100"),
    (["-p", f"n_links:={BIG_U32}"], "n_links must be in 2..100"),
    (["-p", "n_links:=99999999999999999999"], "expecting type 'INTEGER'"),
    (["-p", "real_time_factor:=1e-300"], "real_time_factor must be in 0.001..1000 or 0"),
    (["-p", "real_time_factor:=1e300"], "real_time_factor must be in"),
    (["-p", "rate_hz:=1e300"], "rate_hz must be in 0.1..10000"),
    (["-p", "rate_hz:=-0.0"], "rate_hz must be in"),
    (["-p", "step_dt:=1e-300"], "step_dt must be in"),
    (["-p", "rate_hz:=0.1", "-p", "step_dt:=1e-5"], "at most 10000 RK4 steps per publish period"),
    (["-p", "rate_hz:=0.1", "-p", "real_time_factor:=0.001"], "wall-clock publish period"),
    (["-p", "command_timeout_s:=1e300"], "command_timeout_s must be in"),
    (["-p", "max_effort:=1e300"], "max_effort must be in"),
    (["-p", "velocity_deviation:=1e150"], "velocity_deviation must be in -0.9..10"),
    (["-p", "phi_i_deg:=-1e300"], "phi_i_deg must be in"),
    (["-p", "end_time_s:=-1e-300"], "end_time_s must be in"),
    (["-p", "min_subscribers:=9223372036854775807"], "min_subscribers must be in 0..1000"),
    (["-p", "passive_frequency_hz:=1e-300"], "passive_frequency_hz must be in"),
    (["-p", "divergence_deg:=-0.0"], "divergence_deg must be in"),
    (["-p", "coefficient_file:=/etc/passwd"], "parameter coefficient_file"),
    # the sim is the clock: on sim time it would wait for itself forever
    (["-p", "use_sim_time:=true"], "use_sim_time must be false for the simulator"),
    (["-p", "rerun_rrd:=/nonexistent_dir/run.rrd"], "parameter rerun_rrd: cannot write"),
    (["-p", "wind_x_m_s:=1e300"], "wind_x_m_s must be in -100..100"),
    (["-p", "wind_x_m_s:=70.0", "-p", "wind_z_m_s:=-80.0"], "the wind's magnitude must not exceed"),
    (["-p", "gusts:=3,10,sideways,4"], "DIRECTION 'sideways' must be lateral"),
    (["--params-file", "/nonexistent/params.yaml"], "file not found"),
    (["--params-file", "{tmp}/malformed.yaml"], "not valid YAML"),
    (["--params-file", "{tmp}/big_n.yaml"], "n_links must be in 2..100"),
]


@pytest.fixture(scope="module")
def startup_results(tmp_path_factory):
    """Run every start-up attack (a few processes at a time: each is a short-lived sim)."""
    tmp = str(tmp_path_factory.mktemp("params"))
    _params_file(tmp, "malformed.yaml", "sim:\n  ros__parameters:\n    n_links: [1, 2\n")
    _params_file(tmp, "big_n.yaml", "sim:\n  ros__parameters:\n    n_links: 10000\n")
    results, queue, running = {}, list(enumerate(STARTUP_ATTACKS)), []
    while queue or running:
        while queue and len(running) < 4:
            i, (args, _) = queue.pop(0)
            cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_sim",
                   "sim", "--ros-args"] + [a.format(tmp=tmp) for a in args]
            running.append((i, subprocess.Popen(cmd, env=ros_env(new_domain()), cwd=REPO,
                                                stdout=subprocess.PIPE,
                                                stderr=subprocess.PIPE, text=True)))
        i, proc = running.pop(0)
        try:
            out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        results[i] = (proc.returncode, err)
    return results


@pytest.mark.parametrize("index", range(len(STARTUP_ATTACKS)),
                         ids=[" ".join(a) for a, _ in STARTUP_ATTACKS])
def test_startup_attack_exits_2_with_one_line_error(startup_results, index):
    rc, err = startup_results[index]
    lines = error_lines(err)
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert STARTUP_ATTACKS[index][1] in lines[0], err
    assert "root:" not in err  # never the content of the file it was pointed at


# ---------------------------------------------------------------------------- run time
# (parameter, value, text the refusal must contain: rclpy's own for a number outside the
# range of its descriptor and for a read-only parameter, the sim's rules for the rest)
RUNTIME_ATTACKS = [
    ("real_time_factor", 1e-300, "real_time_factor must be in"),
    ("real_time_factor", 1e300, "real_time_factor out of range"),
    ("real_time_factor", -0.5, "real_time_factor out of range"),
    ("rate_hz", 1e-300, "rate_hz out of range"),
    ("rate_hz", -0.0, "rate_hz out of range"),
    ("rate_hz", float("nan"), "rate_hz out of range"),
    ("step_dt", 1e-300, "step_dt out of range"),
    ("step_dt", 0.5, "must not exceed the publish period"),
    ("max_effort", 1e300, "max_effort out of range"),
    ("command_timeout_s", -0.0, "command_timeout_s out of range"),
    ("divergence_deg", 1e300, "divergence_deg out of range"),
    ("end_time_s", float("inf"), "end_time_s out of range"),
    ("min_subscribers", 2 ** 63 - 1, "min_subscribers out of range"),
    ("passive_frequency_hz", 1e-300, "passive_frequency_hz out of range"),
    ("velocity_deviation", 1e150, "velocity_deviation out of range"),
    ("phi_i_deg", float("nan"), "phi_i_deg out of range"),
    ("n_links", 5, "read-only parameter: n_links"),
    ("n_links", BIG_U32, "read-only parameter: n_links"),
    ("command_mode", "position", "read-only parameter: command_mode"),
    ("publish_clock", False, "read-only parameter: publish_clock"),
    ("rerun_rrd", "x" * 100000, "read-only parameter: rerun_rrd"),
    ("initial_condition", "bogus", "initial_condition must be one of"),
    ("coefficient_file", "/etc/passwd", "first line is not a header"),
    ("coefficient_file", "/nonexistent/table.csv", "file not found"),
    ("use_sim_time", True, "use_sim_time must be false for the simulator"),
    ("wind_y_m_s", -1e300, "wind_y_m_s out of range"),
    ("wind_z_m_s", float("inf"), "wind_z_m_s out of range"),
    ("gusts", "1,1e-300,vertical,0", "gust 1: gust duration length_m / encounter_speed_m_s"),
    ("gusts", "x" * 100000, "gusts must be a string of at most 4096 characters"),
]


def _param_msg(name, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    if isinstance(value, bool):
        v = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, int):
        v = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    elif isinstance(value, float):
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    else:
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    return Parameter(name=name, value=v)


def _value(pv):
    return {1: pv.bool_value, 2: pv.integer_value, 3: pv.double_value,
            4: pv.string_value}[pv.type]


def test_runtime_parameter_attacks_are_refused_and_keep_old_values(tmp_path):
    from rcl_interfaces.srv import GetParameters, SetParameters

    domain = new_domain()
    sim = start("snake_glider_sim", "sim", {"wait_for_command": "false",
                                            "initial_condition": "fixed_point"},
                domain, tmp_path / "sim.log")
    mon = Monitor(domain)
    srv = _Services(mon)
    try:
        assert mon.spin_until(lambda m: True, 60)
        names = sorted({name for name, _, _ in RUNTIME_ATTACKS})
        before = srv.call(GetParameters, "/sim/get_parameters", GetParameters.Request(names=names))
        old = {n: _value(v) for n, v in zip(names, before.values)}
        for name, value, text in RUNTIME_ATTACKS:
            r = srv.call(SetParameters, "/sim/set_parameters",
                         SetParameters.Request(parameters=[_param_msg(name, value)]))
            what = f"set {name} := {str(value)[:20]}"
            assert not r.results[0].successful, what
            assert text in r.results[0].reason, (what, r.results[0].reason)
            assert "root:" not in r.results[0].reason
            _alive_and_publishing(mon, sim, what, seconds=0.1)
        after = srv.call(GetParameters, "/sim/get_parameters", GetParameters.Request(names=names))
        assert {n: _value(v) for n, v in zip(names, after.values)} == old
        # A type change is rclpy's to refuse; the node lives on.
        r = srv.call(SetParameters, "/sim/set_parameters",
                     SetParameters.Request(parameters=[_param_msg("rate_hz", "fast")]))
        assert not r.results[0].successful
        # Accepted changes take effect: rate_hz 50 -> states 0.02 s apart.
        r = srv.call(SetParameters, "/sim/set_parameters",
                     SetParameters.Request(parameters=[_param_msg("rate_hz", 50.0),
                                                       _param_msg("phi_i_deg", -0.0)]))
        assert all(x.successful for x in r.results), r
        mon.states.clear()

        def steps():
            return [round(stamp(b) - stamp(a), 6) for a, b in zip(mon.states, mon.states[1:])]

        # (until the newest states are 0.02 s apart: on a loaded machine states of the old
        # rate may still be queued, and fewer than 0.5 s worth of new ones come in 0.5 s)
        _spin_for(mon, 0.5)
        mon.spin_until(lambda m: len(steps()) >= 5 and
                       all(s == pytest.approx(0.02) for s in steps()[-5:]), 30)
        assert steps() and all(s == pytest.approx(0.02) for s in steps()[-5:]), steps()
        _alive_and_publishing(mon, sim, "the accepted changes")
        _all_finite(mon)
    finally:
        mon.close()
        assert stop(sim) == 0


# ---------------------------------------------------------------------------- services
# (Reset request fields, text the refusal must contain)
RESET_ATTACKS = [
    (dict(n_links=BIG_U32), "n_links must be in 2..100"),
    (dict(n_links=101), "n_links must be in 2..100"),
    (dict(n_links=1), "n_links must be in 2..100"),
    (dict(to_fixed_point=True, n_links=BIG_U32), "n_links must be in 2..100"),
    (dict(velocity_deviation=1e150), "velocity_deviation must be in -0.9..10"),
    (dict(velocity_deviation=-1.0), "velocity_deviation must be in"),
    (dict(phi_i_deg=float("nan")), "phi_i_deg must be in"),
    (dict(psi_i_deg=float("inf")), "psi_i_deg must be in"),
    (dict(phi_i_deg=1e300), "phi_i_deg must be in"),
    (dict(psi_i_deg=-1e300), "psi_i_deg must be in"),
]


def test_service_attacks(tmp_path):
    from snake_glider_msgs.srv import Reset, Step
    from std_srvs.srv import Trigger

    domain = new_domain()
    log = tmp_path / "sim.log"
    # (waits for a command: nothing moves, and topples, before the test steps it)
    sim = start("snake_glider_sim", "sim", {}, domain, log)
    mon = Monitor(domain)
    srv = _Services(mon)
    try:
        assert mon.spin_until(lambda m: True, 60)
        r = srv.call(Step, "step", Step.Request(steps=5))
        assert not r.success and "needs a paused simulator" in r.message
        assert srv.call(Trigger, "pause", Trigger.Request()).success
        for fields, text in RESET_ATTACKS:
            req = Reset.Request(phi_i_deg=30.0, psi_i_deg=40.0, velocity_deviation=0.02)
            for k, v in fields.items():
                setattr(req, k, v)
            r = srv.call(Reset, "reset", req)
            assert not r.success and text in r.message, (fields, r.message)
            _alive_and_publishing(mon, sim, f"reset {fields}", seconds=0.1)
            assert mon.states[-1].n_links == 3
        for steps in (10 ** 9, BIG_U32):
            r = srv.call(Step, "step", Step.Request(steps=steps))
            assert not r.success and "at most 1000 per call" in r.message, r.message
            _alive_and_publishing(mon, sim, f"step {steps}", seconds=0.1)
        # The paper's perturbed start without a controller topples within 3 s: step stops
        # there, says how far it got, warns once, and the chain stays frozen.
        r = srv.call(Reset, "reset", Reset.Request(phi_i_deg=30.0, psi_i_deg=40.0,
                                                   velocity_deviation=0.02))
        assert r.success
        r = srv.call(Step, "step", Step.Request(steps=300))
        assert not r.success and "diverged after" in r.message and r.step < 300, r.message
        r2 = srv.call(Step, "step", Step.Request(steps=10))
        assert not r2.success and "reset first" in r2.message and r2.step == r.step
        assert srv.call(Trigger, "resume", Trigger.Request()).success
        # (the states the step published before the toppling may still be in this reader's
        # queue on a loaded machine: from the first frozen one on, every state is frozen)
        assert mon.spin_until(lambda m: m.status == 1, 10)
        mon.states.clear()
        _spin_for(mon, 0.5)
        mon.spin_until(lambda m: len(mon.states) > 10, 30)  # (fewer in 0.5 s when loaded)
        assert len(mon.states) > 10 and all(m.status == 1 for m in mon.states)
        assert len({tuple(m.euler) for m in mon.states}) == 1  # frozen while running too
        assert all(abs(v) <= math.radians(90) for v in mon.states[-1].euler[:2])
        # Accepted resets at both ends of the n_links range, then back.
        for n in (2, 100, 3):
            r = srv.call(Reset, "reset", Reset.Request(to_fixed_point=True, n_links=n))
            assert r.success, r.message
            assert mon.spin_until(lambda m: m.n_links == n, 10), n
        for i in range(20):  # pause / resume in quick succession
            name = "pause" if i % 2 == 0 else "resume"
            assert srv.call(Trigger, name, Trigger.Request()).success
        _alive_and_publishing(mon, sim, "pause/resume")
        _all_finite(mon)
    finally:
        mon.close()
        assert stop(sim) == 0
    assert log.read_text().count("chain toppled") == 1  # warned once, not per step


# ---------------------------------------------------------------------------- commands
def _command(**kw):
    from snake_glider_msgs.msg import JointCommand

    c = JointCommand(mode=kw.pop("mode", 0),
                     joint_names=list(kw.pop("names", ["joint_1", "joint_2"])), **kw)
    return c


def _command_attacks():
    """(name, message or raw bytes, refusal kind counted on /diagnostics)."""
    from rclpy.serialization import serialize_message

    attacks = [
        ("nan effort", _command(effort=[float("nan"), 0.0]), "non_finite"),
        ("inf effort", _command(effort=[0.0, float("-inf")]), "non_finite"),
        ("1e300 effort", _command(effort=[1e300, -1e300]), "effort_clamped"),
        ("1e-300 effort", _command(effort=[1e-300, -0.0]), None),
        ("no names", _command(names=[], effort=[]), "wrong_joint_count"),
        ("short effort", _command(effort=[0.0]), "wrong_joint_count"),
        ("long effort", _command(effort=[0.0] * 50), "wrong_joint_count"),
        ("unknown names", _command(names=["joint_1", "tail"], effort=[0.0, 0.0]),
         "unknown_joint_names"),
        ("duplicate names", _command(names=["joint_1", "joint_1"], effort=[0.0, 0.0]),
         "unknown_joint_names"),
        ("position mode", _command(mode=1, position=[0.0, 0.0], velocity=[0.0, 0.0],
                                   acceleration=[0.0, 0.0]), "wrong_mode"),
        ("mode 255", _command(mode=255, effort=[0.0, 0.0]), "wrong_mode"),
        ("1 MB frame_id", _command(effort=[0.0, 0.0]), "oversized"),
        ("1e5 names", _command(names=["joint_1"] * 100000, effort=[0.0, 0.0]), "oversized"),
        ("garbage bytes", b"\x00\x01\x00\x00" + b"\xff" * 64, None),
    ]
    attacks[11][1].header.frame_id = "x" * 1_000_000
    return [(n, m if isinstance(m, bytes) else serialize_message(m), k) for n, m, k in attacks]


def test_command_attacks_and_flood(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import serialize_message
    from snake_glider_msgs.msg import JointCommand

    domain = new_domain()
    log = tmp_path / "sim.log"
    sim = start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                            "wait_for_command": "false"}, domain, log)
    mon = Monitor(domain)
    diags = []
    mon.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub = mon.node.create_publisher(JointCommand, "joint_command", 10)
    try:
        assert mon.spin_until(lambda m: True, 60)
        while pub.get_subscription_count() < 1:
            _spin_for(mon, 0.1)
        attacks = _command_attacks()
        for name, raw, _ in attacks:
            for _ in range(2):
                pub.publish(raw)
                _spin_for(mon, 0.03)
            _alive_and_publishing(mon, sim, f"command {name}", seconds=0.05)
        # Flood: a million joint names at 3 msg/s, a million efforts at 60 msg/s, 3 s each.
        names = serialize_message(_command(names=["joint_1"] * 1_000_000, effort=[0.0, 0.0]))
        efforts = serialize_message(_command(effort=[0.0] * 1_000_000))
        _spin_for(mon, 1.0)
        rss0 = _rss_mib(sim.pid)
        rates, during = [], []
        for raw, hz in ((names, 3), (efforts, 60)):
            n0, t0 = len(mon.states), time.monotonic()
            while time.monotonic() - t0 < 3.0:
                pub.publish(raw)
                _spin_for(mon, 1.0 / hz)
            during.append(len(mon.states) - n0)
            rates.append(during[-1] / (time.monotonic() - t0))
        _spin_for(mon, 1.5)
        rss1 = _rss_mib(sim.pid)
        print(f"flood: sim RSS {rss0:.1f} -> {rss1:.1f} MiB; states/s during the floods "
              f"{rates[0]:.0f}, {rates[1]:.0f} (100 Hz nominal)")
        # The simulator keeps publishing through each flood (its rate there depends on the
        # machine and its load: printed, not asserted; benchmarks/ measure).
        assert min(during) > 0, rates
        assert rss1 - rss0 < 40, (rss0, rss1)
        _alive_and_publishing(mon, sim, "the flood")
        assert mon.spin_until(lambda m: len(diags) > 0 and stamp(m) > 0, 5)
        _spin_for(mon, 1.1)
        counts = {kv.key: kv.value for kv in diags[-1].status[0].values}
        for _, _, kind in attacks:
            if kind is not None:
                assert int(counts[kind]) >= 2, (kind, counts)
        assert int(counts["oversized"]) >= 10, counts  # (DDS may drop some of the flood)
        assert int(counts["callback_errors"]) == 0, counts
        _all_finite(mon)
    finally:
        mon.close()
        assert stop(sim) == 0
    text = log.read_text()
    assert "command refused (oversized)" in text and "too many joint names or values" in text
    assert text.count("(oversized)") == 1  # logged once, then only counted


# ---------------------------------------------------------------------------- controllers
def _state(n, **kw):
    from snake_glider_msgs.msg import ChainState

    m = ChainState(n_links=n, status=0)
    m.joint_names = [f"joint_{k}" for k in range(1, n)]
    m.shape_angle = [0.0] * (n - 1)
    m.shape_rate = [0.0] * (n - 1)
    m.euler = [0.1, 0.1, 0.0]
    m.head_velocity.x = 8.0
    m.header.stamp.sec = 1
    for k, v in kw.items():
        setattr(m, k, v)
    return m


def _state_attacks(min_links):
    """(name, message or raw bytes, expectation): None = may be answered (finitely); "" =
    refused; a text = refused, and the log line says it (the first of each kind of refusal:
    later ones of that kind within 5 s are only counted)."""
    from rclpy.serialization import serialize_message

    attacks = [
        (f"n_links {min_links - 1}", _state(min_links - 1), f"n_links={min_links - 1}"),
        ("n_links 2**32-1", _state(3, n_links=BIG_U32), ""),
        ("n_links 0", _state(3, n_links=0), ""),
        ("n_links 101", _state(3, n_links=101), ""),
        ("short shape", _state(3, shape_angle=[0.0]), "theta must have 2 elements"),
        ("long shape rate", _state(3, shape_rate=[0.0] * 40), ""),
        ("nan euler", _state(3, euler=[float("nan"), 0.0, 0.0]), ""),
        ("inf shape", _state(3, shape_angle=[float("inf"), 0.0]), ""),
        ("1e300 velocity", _state(3), None),
        ("1e5 joint names", _state(3, joint_names=["joint_1"] * 100000), "bytes, larger"),
        ("garbage bytes", b"\x00\x01\x00\x00" + b"\xff" * 64, None),
    ]
    attacks[8][1].head_velocity.y = 1e300
    return [(n, m if isinstance(m, bytes) else serialize_message(m), t) for n, m, t in attacks]


@pytest.mark.parametrize("controller, min_links", [("lqr", 3), ("kinematic_gait", 2)])
def test_state_attacks_on_controllers(tmp_path, controller, min_links):
    from rclpy.serialization import serialize_message
    from snake_glider_msgs.msg import ChainState, JointCommand

    domain = new_domain()
    log = tmp_path / "ctrl.log"
    # (the gait's one-command-per-state interface: the state checks come before either)
    params = {"command_interface": "joint_command"} if controller == "kinematic_gait" else {}
    proc = start("snake_glider_control", controller, params, domain, log)
    mon = Monitor(domain)
    commands = []
    mon.node.create_subscription(JointCommand, "joint_command", commands.append, 100)
    pub = mon.node.create_publisher(ChainState, "state", 10)

    def answered(state, timeout):
        n = len(commands)
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout and len(commands) == n:
            pub.publish(state)
            _spin_for(mon, 0.1)
        return commands[-1] if len(commands) > n else None

    def settle():
        """Until no command has come for 0.3 s: the answers to good states published
        repeatedly by answered() may still be on their way (a loaded machine), and must not be
        taken for answers to the next attack."""
        while True:
            n = len(commands)
            _spin_for(mon, 0.3)
            if len(commands) == n:
                return

    try:
        good = serialize_message(_state(3))
        first = answered(good, 90)  # (start-up: imports, law for n = 3)
        assert first is not None and len(first.joint_names) == 2
        for name, raw, text in _state_attacks(min_links):
            settle()
            n = len(commands)
            pub.publish(raw)
            _spin_for(mon, 0.2)
            t0 = time.monotonic()  # (a loaded machine: the refusal may not be logged yet)
            while text and text not in log.read_text() and time.monotonic() - t0 < 30:
                _spin_for(mon, 0.1)
            assert proc.poll() is None, f"{controller} died on state {name}"
            if text is not None:
                assert len(commands) == n, f"{controller} answered state {name}"
                assert text in log.read_text(), (name, log.read_text()[-2000:])
            for c in commands[n:]:
                vals = list(c.effort) + list(c.position) + list(c.velocity) + \
                    list(c.acceleration)
                assert all(math.isfinite(v) for v in vals), name
            # Still answering a good state after the attack.
            assert answered(good, 30) is not None, f"{controller} silent after state {name}"
        # n changes legitimately (parameter n_links 0): the law is rebuilt for n = 4.
        cmd = answered(serialize_message(_state(4)), 30)
        assert cmd is not None and len(cmd.joint_names) == 3
    finally:
        mon.close()
        assert stop(proc) == 0
    assert "Traceback" not in log.read_text()
