"""Attacks, round 3 (issue #18): the controller nodes' parameters (start-up and run time, over
real processes), the model library's constructors and entry points, the analysis CLI's
errors (huge grid, unreachable Dask scheduler, unwritable output, damaged resume cache).

Extreme finite values (1e300, 1e-300, -0.0, 2**63-1), NaN/inf and wrong types are part of
every table.
"""
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from ros_helpers import REPO, Monitor, error_lines, new_domain, ros_env, start, stop
from ros_helpers import spin_for as _spin_for
from test_attacks import BIG_U32, _param_msg, _Services, _state, _value

from snake_glider_sim.model import (ChainModel, ModelInputError, TravellingWaveGait,
                                    lqr_controller, simulate, simulate_batch,
                                    torque_undulation_controller)

BIG = 2 ** 63 - 1
NAN, INF = float("nan"), float("inf")


# ---------------------------------------------------------------------------- the library
@pytest.fixture(scope="module")
def lib():
    m3, m4 = ChainModel(3), ChainModel(4)
    return {"m3": m3, "m4": m4, "x3": m3.fixed_point().state, "lqr4": lqr_controller(m4),
            "fp4": m4.fixed_point(), "lqr3": lqr_controller(m3)}


def _zoh(m, x, t, c, **kw):
    from snake_glider_sim.model.zoh import simulate_zoh

    return simulate_zoh(m, x, t, c, **kw)


# (id, call(lib), text the ModelInputError must contain)
LIBRARY_ATTACKS = [
    ("ChainModel 100000", lambda L: ChainModel(100000), "n_links must be in 2..1000"),
    ("ChainModel 2**63-1", lambda L: ChainModel(BIG), "n_links must be in 2..1000"),
    ("ChainModel 1001", lambda L: ChainModel(1001), "n_links must be in 2..1000"),
    ("ChainModel 1e300", lambda L: ChainModel(1e300), "n_links must be an integer"),
    ("ChainModel -0.0", lambda L: ChainModel(-0.0), "n_links must be an integer"),
    ("ChainModel nan", lambda L: ChainModel(NAN), "n_links must be an integer"),
    ("ChainModel '3'", lambda L: ChainModel("3"), "n_links must be an integer"),
    ("ChainModel True", lambda L: ChainModel(True), "n_links must be an integer"),
    ("ChainModel params", lambda L: ChainModel(3, params="x"), "params must be a Parameters"),
    ("ChainModel aerodynamics", lambda L: ChainModel(3, aerodynamics="no"),
     "aerodynamics must be true or false"),
    ("ChainModel backend", lambda L: ChainModel(3, backend=["fast"]), "backend must be one of"),
    ("ChainModel wind", lambda L: ChainModel(3, wind=1e300), "wind must be a Wind"),
    ("lqr model None", lambda L: lqr_controller(None), "model must be a ChainModel"),
    ("lqr fixed point of n=4", lambda L: lqr_controller(L["m3"], L["fp4"]),
     "fixed_point has a state of shape (18,)"),
    ("lqr fixed point str", lambda L: lqr_controller(L["m3"], "fp"), "fixed_point must be"),
    ("lqr Q str", lambda L: lqr_controller(L["m3"], Q="abc"), "Q must be a numeric matrix"),
    ("lqr Q 1e300", lambda L: lqr_controller(L["m3"], Q=np.eye(12) * 1e300),
     "Q: entries must be at most"),
    ("lqr Q nan", lambda L: lqr_controller(L["m3"], Q=np.eye(12) * NAN), "must be finite"),
    ("lqr Q wrong size", lambda L: lqr_controller(L["m3"], Q=np.eye(3)), "Q must be 12 x 12"),
    ("lqr Q negative", lambda L: lqr_controller(L["m3"], Q=-np.eye(12)),
     "the LQR design failed"),
    ("lqr R zero", lambda L: lqr_controller(L["m3"], R=np.zeros((2, 2))),
     "the LQR design failed"),
    ("lqr R asymmetric", lambda L: lqr_controller(L["m3"], R=[[1.0, 2.0], [0.0, 1.0]]),
     "R must be symmetric"),
    ("undulation amplitude 1e300", lambda L: torque_undulation_controller(L["m3"], amplitude=1e300),
     "amplitude must be a finite number in 0..100"),
    ("undulation amplitude str", lambda L: torque_undulation_controller(L["m3"], amplitude="x"),
     "amplitude must be a finite number"),
    ("undulation amplitude inf", lambda L: torque_undulation_controller(L["m3"], amplitude=INF),
     "amplitude must be"),
    ("undulation amplitude True", lambda L: torque_undulation_controller(L["m3"], amplitude=True),
     "amplitude must be"),
    ("undulation frequency 1e300",
     lambda L: torque_undulation_controller(L["m3"], frequency_hz=1e300),
     "frequency_hz must be a finite number in 0..100 Hz"),
    ("undulation frequency -1e-300",
     lambda L: torque_undulation_controller(L["m3"], frequency_hz=-1e-300), "frequency_hz"),
    ("undulation frequency None",
     lambda L: torque_undulation_controller(L["m3"], frequency_hz=None), "frequency_hz"),
    ("undulation max_effort 1e300",
     lambda L: torque_undulation_controller(L["m3"], max_effort=1e300), "max_effort"),
    ("undulation max_effort -0.0",
     lambda L: torque_undulation_controller(L["m3"], max_effort=-0.0), "max_effort"),
    ("gait n 100000", lambda L: TravellingWaveGait(100000), "n_links must be in 2..1000"),
    ("gait n 2**63-1", lambda L: TravellingWaveGait(BIG), "n_links must be in 2..1000"),
    ("gait n 1", lambda L: TravellingWaveGait(1), "n_links must be an integer >= 2"),
    ("gait frequency 1e300", lambda L: TravellingWaveGait(3, 1e300),
     "frequency_hz must be a finite number in 0..100 Hz"),
    ("gait frequency nan", lambda L: TravellingWaveGait(3, NAN), "frequency_hz"),
    ("gait frequency str", lambda L: TravellingWaveGait(3, "1.6"), "frequency_hz"),
    ("gait frequency 2**63-1", lambda L: TravellingWaveGait(3, BIG), "frequency_hz"),
    ("gait amplitude 1e300", lambda L: TravellingWaveGait(3, 1.6, 1e300),
     "amplitude_rad must be a finite number in 0..3.14159 rad"),
    ("gait amplitude -1e-300", lambda L: TravellingWaveGait(3, 1.6, -1e-300), "amplitude_rad"),
    ("gait link1_in_wave str", lambda L: TravellingWaveGait(3, link1_in_wave="no"),
     "link1_in_wave must be true or false"),
    ("simulate LQR of n=4", lambda L: simulate(L["m3"], L["x3"], 0.1, controller=L["lqr4"]),
     "the controller was built for n_links=4, the model has n_links=3"),
    ("simulate LQR of n=4 scipy", lambda L: simulate(L["m3"], L["x3"], 0.1,
                                                     controller=L["lqr4"], integrator="scipy"),
     "the controller was built for n_links=4"),
    ("simulate_batch LQR of n=4",
     lambda L: simulate_batch(L["m3"], L["x3"][None], 0.1, controller=L["lqr4"]),
     "the controller was built for n_links=4"),
    ("simulate_zoh LQR of n=4", lambda L: _zoh(L["m3"], L["x3"], 0.1, L["lqr4"]),
     "the controller was built for n_links=4"),
    ("simulate gait of n=4", lambda L: simulate(L["m3"], L["x3"], 0.1,
                                                gait=TravellingWaveGait(4)),
     "the gait was built for n_links=4"),
    ("simulate model None", lambda L: simulate(None, L["x3"], 0.1), "model must be a ChainModel"),
    ("simulate controller not callable",
     lambda L: simulate(L["m3"], L["x3"], 0.1, controller=3.0), "controller must be callable"),
    ("simulate t_final 1e300", lambda L: simulate(L["m3"], L["x3"], 1e300),
     "t_final must be at most 100000 s"),
    ("simulate t_final -0.0", lambda L: simulate(L["m3"], L["x3"], -0.0),
     "t_final must be a positive number"),
    ("simulate t_final True", lambda L: simulate(L["m3"], L["x3"], True),
     "t_final must be a positive number"),
    ("simulate output_dt 1e-300", lambda L: simulate(L["m3"], L["x3"], 1.0, output_dt=1e-300),
     "output_dt: t_final / output_dt"),
    ("simulate rtol nan", lambda L: simulate(L["m3"], L["x3"], 1.0, rtol=NAN), "rtol"),
    ("simulate atol str", lambda L: simulate(L["m3"], L["x3"], 1.0, atol="1e-8"), "atol"),
    ("simulate divergence_deg -inf",
     lambda L: simulate(L["m3"], L["x3"], 1.0, divergence_deg=-INF), "divergence_deg"),
    ("simulate method", lambda L: simulate(L["m3"], L["x3"], 1.0, method="Euler"),
     "method must be one of"),
    ("simulate max_step -1", lambda L: simulate(L["m3"], L["x3"], 1.0, max_step=-1.0),
     "max_step must be a positive number"),
    ("simulate max_step nan", lambda L: simulate(L["m3"], L["x3"], 1.0, max_step=NAN),
     "max_step"),
    ("simulate integrator", lambda L: simulate(L["m3"], L["x3"], 1.0, integrator=["auto"]),
     "integrator must be one of"),
    ("simulate feedback", lambda L: simulate(L["m3"], L["x3"], 1.0, feedback=None),
     "feedback must be one of"),
    ("simulate x0 of n=4", lambda L: simulate(L["m3"], np.zeros(18), 1.0),
     "initial state must have 16 elements"),
    ("simulate x0 1e300 nan", lambda L: simulate(L["m3"], np.full(16, NAN), 1.0),
     "NaN or infinite"),
    ("simulate_batch samples", lambda L: simulate_batch(L["m3"], np.tile(L["x3"], (1000, 1)),
                                                        100.0, output_dt=1e-3),
     "output_dt: t_final / output_dt"),
    ("simulate_batch amplitude 1e300",
     lambda L: simulate_batch(L["m3"], L["x3"][None], 0.1, L["lqr3"],
                              amplitude=1e300), "amplitude must be at most 100"),
    ("simulate_batch frequency 1e300",
     lambda L: simulate_batch(L["m3"], L["x3"][None], 0.1, gait=TravellingWaveGait(3),
                              frequency_hz=1e300), "frequency_hz must be at most 100"),
    ("simulate_zoh t_final 1e300", lambda L: _zoh(L["m3"], L["x3"], 1e300, L["lqr3"]),
     "t_final must be at most 100000 s"),
    ("simulate_zoh control_dt 1e-300",
     lambda L: _zoh(L["m3"], L["x3"], 1.0, L["lqr3"], control_dt=1e-300),
     "control_dt: t_final / output_dt"),
    ("simulate_zoh n_sub 2**63-1",
     lambda L: _zoh(L["m3"], L["x3"], 1.0, L["lqr3"], n_sub=BIG),
     "n_sub must be an integer in 1..100000"),
]


@pytest.mark.parametrize("index", range(len(LIBRARY_ATTACKS)),
                         ids=[a[0] for a in LIBRARY_ATTACKS])
def test_library_attack_raises_model_input_error_naming_the_argument(lib, index):
    name, call, text = LIBRARY_ATTACKS[index]
    with pytest.raises(ModelInputError) as info:
        call(lib)
    assert text in str(info.value), (name, str(info.value))
    assert len(str(info.value)) < 400 and "\n" not in str(info.value)


def test_library_limits_are_inclusive(lib):
    """The documented limits themselves are accepted (n = 1000 builds; a gait at the limit)."""
    assert ChainModel(1000).n == 1000
    g = TravellingWaveGait(3, 100.0, math.pi)
    assert all(np.all(np.isfinite(a)) for a in g(1.0))
    assert torque_undulation_controller(lib["m3"], amplitude=-0.0, frequency_hz=1e-300)(
        0.0, lib["x3"]).shape == (2,)


# ---------------------------------------------------------------------------- analysis CLI
def _cli(*argv, timeout=300):
    """The analysis CLI as a process: (exit code, stderr lines)."""
    p = subprocess.run([sys.executable, "-m", "snake_glider_sim.analysis", *argv,
                        "--no-progress"], cwd=REPO, capture_output=True, text=True,
                       timeout=timeout)
    return p.returncode, [line for line in p.stderr.splitlines() if line.strip()]


@pytest.mark.parametrize("argv, text", [
    (["basin", "--phi-deg", "0", "90", "1e-9"],
     "--phi-deg gives 9e+10 points; with --phi-deg (9e+10) x --psi-deg (19)"),
    (["frequency", "--quick", "--frequencies-hz", "0", "1e300", "1e-300"],
     "more than the limit of 1000000"),
    (["passive", "--links", "3", "100000", "1"], "--links: link numbers must be in 2..1000"),
    (["basin", "--quick", "--n", str(BIG)], "--n: link numbers must be at most 1000"),
    (["basin", "--quick", "--t-final", "1e300"], "--t-final must be in (0, 100000] s"),
    (["basin", "--quick", "--output", "/proc/x"], "--output /proc/x: cannot write there"),
    (["basin", "--quick", "--scheduler", "tcp://127.0.0.1:1"],
     "--scheduler tcp://127.0.0.1:1: no Dask scheduler answered there within 15 s"),
], ids=["huge grid", "huge frequency grid", "huge links", "huge n", "huge t-final",
        "unwritable output", "unreachable scheduler"])
def test_analysis_cli_one_line_errors(tmp_path, argv, text):
    if "--output" not in argv:
        argv = argv + ["--output", str(tmp_path / "out")]
    rc, lines = _cli(*argv)
    assert rc == 2, lines
    assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0], lines


def test_damaged_resume_cache_is_recomputed_not_used(tmp_path, capsys):
    from snake_glider_sim.analysis.cli import main

    out = tmp_path / "basin"
    args = ["basin", "--quick", "--n", "3", "--output", str(out), "--no-progress",
            "--workers", "1"]
    assert main(args) == 0
    good = (out / "basin.csv").read_bytes()
    chunks = sorted((out / ".cache").glob("*.npz"))
    assert len(chunks) == 2, chunks
    capsys.readouterr()
    damages = {
        "empty": lambda p: p.write_bytes(b""),
        "truncated": lambda p: p.write_bytes(p.read_bytes()[:100]),
        "nan-filled .npy": lambda p: _save_npy(p, np.full((16, 5), np.nan)),
        "nan-filled, old digest": lambda p: _nan_with_old_digest(p),
    }
    for what, damage in damages.items():
        damage(chunks[0])
        assert main(args) == 0, what
        captured = capsys.readouterr()
        warn = [line for line in captured.err.splitlines() if "damaged" in line]
        assert len(warn) == 1 and warn[0].startswith("warning: 1 damaged chunk(s)"), \
            (what, captured.err)
        assert "Traceback" not in captured.err
        assert "1 of 2 chunks computed" in captured.out, (what, captured.out)
        assert (out / "basin.csv").read_bytes() == good, what   # the same data as before
    # Recomputed and saved again: the next run resumes it without a warning.
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "damaged" not in captured.err and "0 of 2 chunks computed" in captured.out


def _save_npy(path, array):
    with open(path, "wb") as fh:
        np.save(fh, array)


def _nan_with_old_digest(path):
    with np.load(path) as data:
        result, digest = data["result"], data["digest"]
    with open(path, "wb") as fh:
        np.savez(fh, result=np.full_like(result, np.nan), digest=digest)


# ---------------------------------------------------------------------------- controller nodes
# (controller, ros args, text the one-line error must contain)
STARTUP_ATTACKS = [
    ("torque_undulation", ["-p", "amplitude:=-1"],
     "parameter amplitude must be a number in 0..10, got -1"),
    ("torque_undulation", ["-p", "amplitude:=1e300"], "amplitude must be a number in 0..10"),
    ("torque_undulation", ["-p", "amplitude:=abc"], "amplitude must be a number in 0..10, got 'abc'"),
    ("torque_undulation", ["-p", "frequency_hz:=nan"], "frequency_hz must be a number in 0..20 Hz"),
    ("torque_undulation", ["-p", "frequency_hz:=-1e-300"], "frequency_hz must be a number in"),
    ("torque_undulation", ["-p", f"frequency_hz:={BIG}"], "frequency_hz must be a number in"),
    ("torque_undulation", ["--params-file", "{tmp}/amp.yaml"], "amplitude must be a number in"),
    ("kinematic_gait", ["-p", "frequency_hz:=1e300"],
     "parameter frequency_hz must be a number in 0..20 Hz, got 1e+300"),
    ("kinematic_gait", ["-p", "frequency_hz:=-inf"], "frequency_hz must be a number in"),
    ("kinematic_gait", ["-p", "amplitude_rad:=1e300"], "amplitude_rad must be a number in 0..3.14159 rad"),
    ("kinematic_gait", ["-p", "link1_in_wave:=maybe"], "link1_in_wave must be true or false"),
    ("kinematic_gait", ["-p", "n_links:=1"], "n_links must be 0 (from the state) or an integer in 2..100"),
    ("kinematic_gait", ["-p", "command_interface:=joint_torque"],
     "command_interface must be one of"),
    ("kinematic_gait", ["-p", "trajectory_step_s:=0.0"], "trajectory_step_s must be a number in"),
    ("kinematic_gait", ["-p", "trajectory_horizon_s:=1e300"],
     "trajectory_horizon_s must be a number in 0..10 s"),
    ("kinematic_gait", ["-p", "trajectory_horizon_s:=10.0", "-p", "trajectory_step_s:=0.001"],
     "gives 10001 points per trajectory, more than 1000"),
    ("lqr", ["-p", f"n_links:={BIG}"], "n_links must be 0 (from the state) or an integer in 3..100"),
    ("lqr", ["-p", "n_links:=-0.0"], "n_links must be 0 (from the state) or an integer in 3..100"),
    ("lqr", ["-p", "n_links:=1e300"], "n_links must be 0 (from the state) or an integer"),
    ("heading", ["-p", "settle_s:=1e-300"], "parameter settle_s must be a number in"),
    ("heading", ["-p", "goal_heading_deg:=nan"], "goal_heading_deg must be finite"),
]


@pytest.fixture(scope="module")
def startup_results(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("params"))
    with open(os.path.join(tmp, "amp.yaml"), "w") as fh:
        fh.write("torque_undulation:\n  ros__parameters:\n    amplitude: -1.0e+300\n")
    results, queue, running = {}, list(enumerate(STARTUP_ATTACKS)), []
    while queue or running:
        while queue and len(running) < 3:
            i, (exe, args, _) = queue.pop(0)
            cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                   "snake_glider_control", exe, "--ros-args"] + [a.format(tmp=tmp) for a in args]
            running.append((i, subprocess.Popen(cmd, env=ros_env(new_domain()), cwd=REPO,
                                                stdout=subprocess.PIPE,
                                                stderr=subprocess.PIPE, text=True)))
        i, proc = running.pop(0)
        try:
            _, err = proc.communicate(timeout=90)
        except subprocess.TimeoutExpired:  # (it started: the attack was not refused)
            proc.kill()
            _, err = proc.communicate()
        results[i] = (proc.returncode, err)
    return results


@pytest.mark.ros
@pytest.mark.parametrize("index", range(len(STARTUP_ATTACKS)),
                         ids=[f"{e} {' '.join(a)}" for e, a, _ in STARTUP_ATTACKS])
def test_controller_startup_attack_exits_2_with_one_line_error(startup_results, index):
    rc, err = startup_results[index]
    lines = error_lines(err)
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert STARTUP_ATTACKS[index][2] in lines[0], err


class _Controller:
    """A controller process fed ChainState messages by the test; its JointCommands kept."""

    def __init__(self, exe, params, tmp_path):
        from snake_glider_msgs.msg import ChainState, JointCommand

        self.domain = new_domain()
        self.log = tmp_path / f"{exe}.log"
        self.exe = exe
        self.proc = start("snake_glider_control", exe, params, self.domain, self.log)
        self.mon = Monitor(self.domain)
        self.commands = []
        self.mon.node.create_subscription(JointCommand, "joint_command", self.commands.append,
                                          100)
        self.pub = self.mon.node.create_publisher(ChainState, "state", 10)
        self.srv = _Services(self.mon)

    def command_for(self, state, timeout=60):
        """The command stamped with ``state``'s time (publishing it until one comes)."""
        sec = state.header.stamp.sec
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            self.pub.publish(state)
            _spin_for(self.mon, 0.1)
            mine = [c for c in self.commands if c.header.stamp.sec == sec]
            if mine:
                return mine[-1]
            assert self.proc.poll() is None, f"{self.exe} died"
        return None

    def set(self, name, value):
        from rcl_interfaces.srv import SetParameters

        r = self.srv.call(SetParameters, f"/{self.exe}/set_parameters",
                          SetParameters.Request(parameters=[_param_msg(name, value)]))
        return r.results[0]

    def get(self, names):
        from rcl_interfaces.srv import GetParameters

        r = self.srv.call(GetParameters, f"/{self.exe}/get_parameters",
                          GetParameters.Request(names=names))
        return {n: _value(v) for n, v in zip(names, r.values)}

    def close(self):
        self.mon.close()
        rc = stop(self.proc)
        assert rc == 0, self.log.read_text()[-2000:]
        assert "Traceback" not in self.log.read_text()


def _stamped(sec):
    m = _state(3)
    m.header.stamp.sec = sec
    return m


def _x(model, msg):
    from snake_glider_sim.ros.cdr import state_from_msg

    return state_from_msg(model, msg)


# (parameter, value, text the refusal must contain)
UNDULATION_RUNTIME_ATTACKS = [
    # (a number outside the descriptor's range: rclpy's own reason; the rest: the rules')
    ("amplitude", -1.0, "Parameter amplitude out of range Min: 0.0, Max: 10.0, value: -1.0"),
    ("amplitude", 1e300, "amplitude out of range"),
    ("amplitude", NAN, "amplitude out of range"),
    ("amplitude", -INF, "amplitude out of range"),
    ("amplitude", "abc", "amplitude must be a number in 0..10, got 'abc'"),
    ("amplitude", True, "amplitude must be a number in"),
    ("frequency_hz", 1e300, "frequency_hz out of range"),
    ("frequency_hz", -1e-300, "frequency_hz out of range"),
    ("frequency_hz", BIG, "frequency_hz must be a number in"),
    ("n_links", 4, "read-only parameter: n_links"),
    ("n_links", BIG, "read-only parameter: n_links"),
    ("n_links", 3.0, "read-only parameter: n_links"),
]


@pytest.mark.ros
def test_torque_undulation_parameters_at_run_time(tmp_path):
    c = _Controller("torque_undulation", {}, tmp_path)
    model = ChainModel(3)
    try:
        first = c.command_for(_stamped(1), 120)   # (start-up: imports, the law for n = 3)
        assert first is not None
        x = _x(model, _stamped(1))
        law = torque_undulation_controller(model, amplitude=0.5, frequency_hz=1.4)
        assert np.allclose(first.effort, law(1.0, x), rtol=1e-9, atol=1e-15)
        names = ["amplitude", "frequency_hz", "n_links"]
        before = c.get(names)
        for k, (name, value, text) in enumerate(UNDULATION_RUNTIME_ATTACKS):
            r = c.set(name, value)
            what = f"set {name} := {str(value)[:20]}"
            assert not r.successful and text in r.reason, (what, r.reason)
            assert c.command_for(_stamped(10 + k), 30) is not None, f"silent after {what}"
        assert c.get(names) == before
        # Accepted changes are applied: the next command is the law with the new values.
        for sec, (amp, freq) in ((50, (0.0, 1.4)), (51, (2.0, 1.4)), (52, (2.0, 0.7)),
                                 (53, (-0.0, 1e-300))):
            for name, value in (("amplitude", amp), ("frequency_hz", freq)):
                r = c.set(name, value)
                assert r.successful, (name, value, r.reason)
            cmd = c.command_for(_stamped(sec), 30)
            assert cmd is not None
            x = _x(model, _stamped(sec))
            want = torque_undulation_controller(model, amplitude=amp, frequency_hz=freq)
            assert np.allclose(cmd.effort, want(float(sec), x), rtol=1e-9, atol=1e-15), \
                (amp, freq, list(cmd.effort), want(float(sec), x))
        # An integer where a number is expected is a number.
        assert c.set("amplitude", 1).successful
        cmd = c.command_for(_stamped(60), 30)
        want = torque_undulation_controller(model, amplitude=1.0, frequency_hz=1e-300)
        assert np.allclose(cmd.effort, want(60.0, _x(model, _stamped(60))), rtol=1e-9,
                           atol=1e-15)
    finally:
        c.close()


@pytest.mark.ros
def test_lqr_n_links_at_run_time_is_refused_with_the_reason(tmp_path):
    c = _Controller("lqr", {}, tmp_path)
    try:
        assert c.command_for(_stamped(1), 120) is not None
        # (read at start-up only: read-only, refused by rclpy whatever the value)
        for value in (4, BIG, -0.0, "4", 0):
            r = c.set("n_links", value)
            assert not r.successful and "read-only parameter: n_links" in r.reason, \
                (value, r.reason)
        assert c.get(["n_links"]) == {"n_links": 0}
        # Still taking n from the state: a 4-chain gets three torques.
        m = _state(4)
        m.header.stamp.sec = 7
        cmd = c.command_for(m, 60)
        assert cmd is not None and len(cmd.effort) == 3
    finally:
        c.close()


GAIT_RUNTIME_ATTACKS = [
    ("frequency_hz", 1e300, "Parameter frequency_hz out of range Min: 0.0, Max: 20.0"),
    ("frequency_hz", NAN, "frequency_hz out of range"),
    ("frequency_hz", -0.5, "frequency_hz out of range"),
    ("amplitude_rad", 1e300, "amplitude_rad out of range"),
    ("amplitude_rad", INF, "amplitude_rad out of range"),
    ("link1_in_wave", "maybe", "link1_in_wave must be true or false"),
    ("link1_in_wave", 1, "link1_in_wave must be true or false"),
    ("n_links", 5, "read-only parameter: n_links"),
    ("n_links", BIG_U32, "read-only parameter: n_links"),
]


@pytest.mark.ros
def test_kinematic_gait_parameters_at_run_time(tmp_path):
    c = _Controller("kinematic_gait", {"command_interface": "joint_command"}, tmp_path)
    model = ChainModel(3)
    L = model.joint_matrix

    def expected(gait, t):
        return [L @ a for a in gait(t)]

    try:
        first = c.command_for(_stamped(1), 120)
        assert first is not None
        assert np.allclose(first.position, expected(TravellingWaveGait(3, 1.6), 1.0)[0])
        names = ["frequency_hz", "amplitude_rad", "link1_in_wave", "n_links"]
        before = c.get(names)
        for k, (name, value, text) in enumerate(GAIT_RUNTIME_ATTACKS):
            r = c.set(name, value)
            what = f"set {name} := {str(value)[:20]}"
            assert not r.successful and text in r.reason, (what, r.reason)
            assert c.command_for(_stamped(10 + k), 30) is not None, f"silent after {what}"
        assert c.get(names) == before
        for sec, (name, value, gait) in enumerate((
                ("frequency_hz", 0.5, TravellingWaveGait(3, 0.5)),
                ("amplitude_rad", 0.25, TravellingWaveGait(3, 0.5, 0.25)),
                ("link1_in_wave", True, TravellingWaveGait(3, 0.5, 0.25, True)),
                ("frequency_hz", 1e-300, TravellingWaveGait(3, 1e-300, 0.25, True)),
                ("frequency_hz", 20.0, TravellingWaveGait(3, 20.0, 0.25, True))), start=50):
            r = c.set(name, value)
            assert r.successful, (name, value, r.reason)
            cmd = c.command_for(_stamped(sec), 30)
            assert cmd is not None
            want = expected(gait, float(sec))
            for got, w in zip((cmd.position, cmd.velocity, cmd.acceleration), want):
                assert np.allclose(got, w, rtol=1e-9, atol=1e-12), (name, value, got, w)
    finally:
        c.close()
