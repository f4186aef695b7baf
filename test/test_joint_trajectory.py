"""Timed position commands (issue #19, item 6): trajectory_msgs/JointTrajectory on
``joint_trajectory``, ros2_control's convention for position-controlled joints, which the
simulator samples at every period's start (model/joint_trajectory.py).

The library's interpolation is checked against polynomials it must reproduce exactly and
against the gait with the interpolation error bound of the quintic; over real processes: a
lockstep glide gives the same states with trajectories as with one JointCommand per state;
a real-time simulator given one trajectory and then nothing follows it to its end (the gait's
shape within a derived bound, no watchdog) and then holds; bad trajectories are refused,
counted and never end the simulator.
"""
import math
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import (Monitor, bag_mcap, executor, new_domain, spin_for, stamp, start, stop,
                         without_repeats)


# ------------------------------------------------------------------ library (no ROS)
def _polynomial(rng, degree, n_j):
    c = rng.normal(size=(degree + 1, n_j))

    def f(t):
        z = np.zeros(n_j)
        return (sum((c[i] * t ** i for i in range(degree + 1)), z),
                sum((i * c[i] * t ** (i - 1) for i in range(1, degree + 1)), z),
                sum((i * (i - 1) * c[i] * t ** (i - 2) for i in range(2, degree + 1)), z))
    return f


@pytest.mark.parametrize("degree", [0, 1, 3, 5])
def test_quintic_reproduces_polynomials_up_to_degree_five(degree):
    """The quintic through two points' position, velocity and acceleration is unique, so a
    polynomial of degree <= 5 sampled at the points comes back exactly (to rounding: terms
    of size ~10 on t <= 2, 1e-11 is ~1e4 ulp)."""
    from snake_glider_sim.model.joint_trajectory import JointTrajectory

    rng = np.random.default_rng(degree)
    f = _polynomial(rng, degree, 4)
    times = np.array([0.1, 0.37, 0.4, 1.2, 2.0])
    tr = JointTrajectory(times, *[np.array([f(t)[i] for t in times]) for i in range(3)])
    for t in np.linspace(0.1, 2.0, 101):
        got = tr.sample(t)
        for g, want, tol in zip(got, f(t), (1e-11, 1e-10, 1e-9)):
            np.testing.assert_allclose(g, want, rtol=0, atol=tol)


def test_points_are_exact_before_is_none_after_holds():
    from snake_glider_sim.model.joint_trajectory import TIME_TOLERANCE_S, JointTrajectory

    q = np.array([[0.1, -0.2], [0.3, 0.4]])
    tr = JointTrajectory([1.0, 1.5], q, q * 2, q * 3)
    assert tr.sample(1.0 - 2 * TIME_TOLERANCE_S) is None
    for t in (1.0, 1.0 - 0.5 * TIME_TOLERANCE_S, 1.0 + 0.5 * TIME_TOLERANCE_S):
        p, v, a = tr.sample(t)
        assert p.tolist() == q[0].tolist() and v.tolist() == (2 * q[0]).tolist() and \
            a.tolist() == (3 * q[0]).tolist()  # bit for bit: a lockstep command
    p, v, a = tr.sample(7.0)
    assert p.tolist() == q[1].tolist() and not v.any() and not a.any()


@pytest.mark.parametrize("bad, words", [
    (dict(times_s=[0.0, 0.0]), "increase strictly"),
    (dict(times_s=[0.2, 0.1]), "increase strictly"),
    (dict(times_s=[0.0, math.nan]), "NaN or infinite"),
    (dict(positions=[[0.0, math.inf], [0.0, 0.0]]), "NaN or infinite"),
    (dict(velocities=[[0.0, 0.0]]), "one row of joint values per point"),
    (dict(times_s=[], positions=np.zeros((0, 2)), velocities=np.zeros((0, 2)),
          accelerations=np.zeros((0, 2))), "1..1000 points"),
])
def test_bad_trajectories_are_refused_with_the_reason(bad, words):
    from snake_glider_sim.model import ModelInputError
    from snake_glider_sim.model.joint_trajectory import JointTrajectory

    args = dict(times_s=[0.0, 0.1], positions=np.zeros((2, 2)), velocities=np.zeros((2, 2)),
                accelerations=np.zeros((2, 2)))
    args.update(bad)
    with pytest.raises(ModelInputError, match=words):
        JointTrajectory(**args)


def _quintic_bound(amplitude, omega, h):
    """Largest |gait - quintic| between points h apart: the error of the quintic Hermite
    interpolant is f^(6)(xi)/6! (t - t0)^3 (t - t1)^3, and |(t - t0)(t - t1)| <= h^2/4,
    |f^(6)| <= A omega^6 for A cos(phase - omega t)."""
    return amplitude * omega ** 6 * (h / 2) ** 6 / 720


def test_the_gait_at_many_times_is_the_gait_at_each_time_bit_for_bit():
    """TravellingWaveGait.at_times (the kinematic gait node's trajectory points in one pass)
    gives row by row the numbers of the gait called at each time: the node's trajectories,
    and so a lockstep bag, are the same as point by point."""
    from snake_glider_sim.model import ModelInputError, TravellingWaveGait

    times = 0.37 + 0.05 * np.arange(7)
    for gait in (TravellingWaveGait(20, 1.6), TravellingWaveGait(5, 2.3, 1.1, True),
                 TravellingWaveGait(4, 0.0, 0.0)):
        rows = gait.at_times(times)
        for k, t in enumerate(times):
            for batch, one in zip(rows, gait(t)):
                assert batch[k].tobytes() == one.tobytes()
    for bad in (1.0, [[0.0, 1.0]], ["x"]):
        with pytest.raises(ModelInputError, match="times_s"):
            TravellingWaveGait(3).at_times(bad)


def test_the_gait_sampled_from_its_points_is_within_the_quintic_bound():
    from snake_glider_sim.model import ChainModel, TravellingWaveGait
    from snake_glider_sim.model.joint_trajectory import JointTrajectory

    model, h = ChainModel(20), 0.05
    gait = TravellingWaveGait(20, 1.6)
    L = model.joint_matrix
    knots = np.arange(0.0, 1.0 + 1e-12, h)
    values = [np.array([L @ gait(t)[i] for t in knots]) for i in range(3)]
    tr = JointTrajectory(knots, *values)
    worst = max(np.abs(tr.sample(t)[0] - L @ gait(t)[0]).max()
                for t in np.linspace(0.0, 1.0, 997))
    # joint angle = difference of two link angles: twice the amplitude at most
    bound = _quintic_bound(2 * gait.amplitude_rad, 2 * math.pi * 1.6, h)
    assert 0 < worst <= bound, (worst, bound)


def test_trajectory_bytes_are_rclpys_without_its_leftovers():
    """The gait's serialised trajectory (cdr.TrajectoryEncoder) decodes with rclpy and
    rosbags to the numbers put in; its bytes are rclpy's serialisation of the same message
    but for alignment padding (rclpy's buffer leftovers; ours zero) and the bytes rclpy
    appends after the last field (which rosbags refuses)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore
    from trajectory_msgs.msg import JointTrajectory

    from snake_glider_sim.ros.cdr import TrajectoryEncoder

    rng = np.random.default_rng(7)
    for names in (["joint_1", "joint_2"], [f"joint_{k}" for k in range(1, 20)]):
        ahead = 0.05 * np.arange(7)
        enc = TrajectoryEncoder(names, ahead)
        p, v, a = (rng.normal(size=(7, len(names))) for _ in range(3))
        raw = enc.encode(12, 340000000, p, v, a)
        msg = deserialize_message(raw, JointTrajectory)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 340000000)
        assert list(msg.joint_names) == names and len(msg.points) == 7
        for k, pt in enumerate(msg.points):
            assert np.array_equal(pt.positions, p[k]) and np.array_equal(pt.velocities, v[k])
            assert np.array_equal(pt.accelerations, a[k]) and len(pt.effort) == 0
            assert pt.time_from_start.sec * 10**9 + pt.time_from_start.nanosec == \
                round(ahead[k] * 1e9)
        again = serialize_message(msg)
        mask = enc._writer.mask()
        assert len(again) >= len(raw)
        assert np.array_equal(np.frombuffer(raw, np.uint8)[mask],
                              np.frombuffer(again[:len(raw)], np.uint8)[mask])
        assert not any(raw[i] for lo, hi in enc._writer.padding for i in range(lo, hi))
        back = get_typestore(Stores.ROS2_KILTED).deserialize_cdr(
            raw, "trajectory_msgs/msg/JointTrajectory")
        assert np.array_equal(back.points[6].accelerations, a[6])


# ------------------------------------------------------------------ real processes


def _states_of(folder):
    from mcap.reader import make_reader

    with open(bag_mcap(folder), "rb") as fh:
        return [m.data for _, c, m in make_reader(fh).iter_messages(topics=["/state"])]


@pytest.mark.ros
def test_lockstep_glide_is_the_same_with_trajectories_and_with_commands(tmp_path):
    """The trajectory's first point is the state's command and a point's time is sampled
    exactly, so the states are the same bytes (on this machine, in one run) as with one
    JointCommand per state."""
    from snake_glider_sim.ros.glide_run import run_glide

    bags = {}
    for interface in ("joint_trajectory", "joint_command"):
        folder = tmp_path / interface
        s = run_glide("kinematic_gait", 5, 1.0, 0.0, 0.0, output=str(folder), rrd=False,
                      domain_id=new_domain(), markers=False, command_interface=interface)
        assert s["status"] == "running", s
        bags[interface] = folder
        # lockstep: a command answers a state the sim published, so the sim's count of how
        # late they came is in whole periods (0 for the answer it waits for; a second answer
        # to a state it repeated while waiting comes a period or more late)
        sim_log = (Path(s["logs"]) / "sim.log").read_text()
        late = re.search(r"commands late by mean [\d.]+ ms, max ([\d.]+) ms of sim time",
                         sim_log)
        assert late and float(late.group(1)) % 10.0 == 0.0, sim_log[-2000:]
    from mcap.reader import make_reader

    with open(bag_mcap(bags["joint_trajectory"]), "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = {c.topic: summary.statistics.channel_message_counts.get(i, 0)
              for i, c in summary.channels.items()}
    assert counts["/joint_trajectory"] >= 100 and counts.get("/joint_command", 0) == 0, counts
    a, b = (without_repeats(_states_of(bags[k])) for k in ("joint_trajectory", "joint_command"))
    assert len(a) == len(b) == 101  # the initial state, then 100 steps
    assert a == b
    _each_trajectory_is_the_gait_at_its_stamp(bags["joint_trajectory"])
    _field_tools_read_the_trajectories(bags["joint_trajectory"], counts, tmp_path)


def _each_trajectory_is_the_gait_at_its_stamp(folder):
    """Every recorded trajectory holds, bit for bit, the gait at its stamp's time plus each
    point's offset (the node prepares the next state's trajectory ahead of it: a stale or
    mistimed one would show here)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from snake_glider_sim.model import ChainModel, TravellingWaveGait

    model = ChainModel(5)
    gait, L = TravellingWaveGait(5, 1.6), model.joint_matrix
    checked = 0
    with open(bag_mcap(folder), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/joint_trajectory"]):
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            for k, point in enumerate(msg.points):
                th, thd, thdd = gait(t + 0.05 * k)
                for got, want in ((point.positions, L @ th), (point.velocities, L @ thd),
                                  (point.accelerations, L @ thdd)):
                    assert np.array_equal(np.asarray(got), want), (t, k)
            checked += 1
    assert checked >= 100


def _field_tools_read_the_trajectories(folder, counts, tmp_path):
    """The recorded JointTrajectory is the distribution's type (rosbags' Kilted store: same
    RIHS01 hash) and every message decodes with rosbags (from the bag's own definitions),
    Foxglove's parsers and Rerun's MCAP loader (no raw fallback)."""
    import subprocess
    import sys

    import rerun.chunk as rc
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from ros_helpers import foxglove_decode, ros_env
    from snake_glider_sim.ros.bag_schema import type_hash
    from snake_glider_sim.ros.rerun_env import analytics_off_env

    name = "trajectory_msgs/msg/JointTrajectory"
    assert type_hash(name) == get_typestore(Stores.ROS2_KILTED).hash_rihs01(name)
    with AnyReader([Path(folder)]) as reader:
        conns = [c for c in reader.connections if c.topic == "/joint_trajectory"]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    assert len(msgs) == counts["/joint_trajectory"]
    assert all(len(m.points) == 7 and len(m.points[0].positions) == 4 for m in msgs)
    fox = foxglove_decode(bag_mcap(folder))
    assert fox["errors"] == [] and fox["counts"]["/joint_trajectory"] == len(msgs)
    out = tmp_path / "conv.rrd"
    conv = subprocess.run([os.path.join(os.path.dirname(sys.executable), "rerun"), "mcap",
                           "convert", bag_mcap(folder), "-o", str(out)], capture_output=True,
                          text=True, env=analytics_off_env(ros_env(0)), timeout=300)
    assert conv.returncode == 0 and "cannot be resolved" not in conv.stderr, conv.stderr[-2000:]
    raw = [str(c.entity_path) for c in rc.RrdReader(str(out)).store().stream()
           if "McapMessage:data" in c.to_record_batch().schema.names]
    assert raw == [], raw


def _gait_trajectory(model, gait, start_s, count, step_s):
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    L = model.joint_matrix
    msg = JointTrajectory(joint_names=list(model.joint_names))
    msg.header.stamp.sec = int(start_s)
    msg.header.stamp.nanosec = int(round((start_s % 1) * 1e9))
    for k in range(count):
        th, thd, thdd = gait(start_s + k * step_s)
        ns = int(round(k * step_s * 1e9))
        msg.points.append(JointTrajectoryPoint(
            positions=(L @ th).tolist(), velocities=(L @ thd).tolist(),
            accelerations=(L @ thdd).tolist(),
            time_from_start=Duration(sec=ns // 10**9, nanosec=ns % 10**9)))
    return msg


def _diag_values(diags):
    out = {}
    for arr in diags:
        for st in arr.status:
            if st.name.endswith(": commands"):
                out = {kv.key: kv.value for kv in st.values}
    return out


@pytest.mark.ros
def test_real_time_sim_follows_one_trajectory_to_its_end_then_holds(tmp_path):
    """One trajectory of 1.5 s of the gait, then silence: a controller as late as it can
    be. The real-time simulator keeps to the gait's shape until the trajectory's end (no
    watchdog while it lasts), then holds the last point's shape (watchdog after
    command_timeout_s)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from trajectory_msgs.msg import JointTrajectory

    from snake_glider_sim.model import ChainModel, TravellingWaveGait

    n, f_hz = 5, 1.6
    domain = new_domain()
    log = tmp_path / "sim.log"
    sim = start("snake_glider_sim", "sim", {
        "n_links": n, "command_mode": "position", "initial_condition": "passive",
        "passive_frequency_hz": f_hz, "real_time_factor": 1.0, "lockstep": "false",
        "command_timeout_s": 0.5}, domain, log)
    mon = Monitor(domain)
    diags = []
    mon.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub = mon.node.create_publisher(JointTrajectory, "joint_trajectory", 10)
    try:
        assert mon.spin_until(lambda m: True, 120), log.read_text()
        while pub.get_subscription_count() < 1:
            spin_for(mon, 0.1)
        model, gait = ChainModel(n), TravellingWaveGait(n, f_hz)
        t0 = stamp(mon.states[-1])
        step, count = 0.05, 31  # 1.5 s
        pub.publish(_gait_trajectory(model, gait, t0, count, step))
        end = t0 + (count - 1) * step
        assert mon.spin_until(lambda m: stamp(m) > end + 1.5, 60), log.read_text()[-2000:]
        spin_for(mon, 1.5)  # (a diagnostics message after the watchdog)
    finally:
        code = stop(sim)
        mon.close()
    assert code == 0, log.read_text()[-2000:]
    L = model.joint_matrix
    # Between period starts the shape follows the sampled acceleration held for one period
    # (dt = 0.01 s): |shape - gait| <= |gait'''| dt^3 / 6 (Taylor), plus the quintic's bound
    # at the period start; the joint angle is a difference of two links (x2 on A).
    A, w, dt = 2 * gait.amplitude_rad, 2 * math.pi * f_hz, 0.01
    bound = A * w ** 3 * dt ** 3 / 6 + _quintic_bound(A, w, step)
    followed = [m for m in mon.states if t0 + 0.02 <= stamp(m) <= end]
    assert len(followed) > 100
    worst = max(np.abs(np.array(m.joint_position) - L @ gait(stamp(m))[0]).max()
                for m in followed)
    assert worst <= bound, (worst, bound)
    held = [m for m in mon.states if stamp(m) >= end + 1.0]
    assert held and all(np.allclose(m.joint_position, held[0].joint_position, atol=1e-12)
                        for m in held)
    text = log.read_text()
    assert text.count("no command for 0.5 s") == 1, text[-3000:]
    # the watchdog only after the end: the sim's own report of when it fired is after `end`
    assert _diag_values(diags).get("watchdog_trips") == "1", _diag_values(diags)


@pytest.mark.ros
def test_bad_trajectories_are_refused_counted_and_never_end_the_sim(tmp_path):
    from builtin_interfaces.msg import Duration
    from diagnostic_msgs.msg import DiagnosticArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    domain = new_domain()
    logs = {m: tmp_path / f"sim_{m}.log" for m in ("position", "effort")}
    sims = {m: start("snake_glider_sim", "sim", {
        "command_mode": m, "initial_condition": "fixed_point" if m == "effort" else "passive",
        "wait_for_command": "false", "real_time_factor": 1.0, "lockstep": "false"},
        domain, logs[m], ("-r", f"__ns:=/{m}")) for m in logs}
    mon = Monitor(domain)
    diags = {m: [] for m in logs}
    for m in logs:
        mon.node.create_subscription(DiagnosticArray, "/diagnostics",
                                     lambda a, m=m: diags[m].append(a) if any(
                                         s.name.startswith(f"/{m}/") for s in a.status)
                                     else None, 10)
    pubs = {m: mon.node.create_publisher(JointTrajectory, f"/{m}/joint_trajectory", 10)
            for m in logs}

    def point(q=(0.1, 0.2), t=0.0):
        ns = int(round(t * 1e9))
        return JointTrajectoryPoint(positions=list(q), velocities=[0.0] * len(q),
                                    accelerations=[0.0] * len(q),
                                    time_from_start=Duration(sec=ns // 10**9,
                                                             nanosec=ns % 10**9))

    def traj(points, names=("joint_1", "joint_2")):
        return JointTrajectory(joint_names=list(names), points=list(points))

    from snake_glider_msgs.msg import ChainState

    seen = {m: [] for m in logs}
    for m in logs:
        mon.node.create_subscription(ChainState, f"/{m}/state", seen[m].append, 10)
    try:
        ex = executor(mon)
        t_end = time.monotonic() + 120
        # (a state first: the sim spins; what is sent before may be beyond its history)
        while time.monotonic() < t_end and not all(
                p.get_subscription_count() and seen[m] for m, p in pubs.items()):
            ex.spin_once(timeout_sec=0.1)
        ex.remove_node(mon.node)
        assert all(seen.values()), [logs[m].read_text()[-2000:] for m in logs]
        bad = {
            "bad_trajectory": [traj([]), traj([point(t=0.2), point(t=0.1)]),
                               traj([point(t=k * 1e-3) for k in range(1001)])],
            "non_finite": [traj([point(q=(math.nan, 0.0))]),
                           traj([point(q=(1e308 * 10, 0.0))])],
            "wrong_joint_count": [traj([point(q=(0.1,))]), traj([point()], names=("joint_1",))],
            "unknown_joint_names": [traj([point()], names=("joint_1", "tail"))],
            "oversized": [traj([point(t=k * 1e-3) for k in range(3000)])],
        }
        kinds = [k for k in bad] + ["accepted"]

        def total(m):
            got = _diag_values(diags[m])
            return sum(int(got.get(k, 0)) for k in kinds + ["wrong_mode"])

        def counted(m, before):
            """Spin until the sim's diagnostics count one more (its command history holds
            two messages: sent faster than a busy sim takes them, some would be dropped)."""
            ex = executor(mon)
            t_end = time.monotonic() + 60
            while time.monotonic() < t_end and total(m) <= before:
                ex.spin_once(timeout_sec=0.1)
            ex.remove_node(mon.node)
            return total(m) > before

        for msgs in bad.values():
            for msg in msgs:
                before = total("position")
                pubs["position"].publish(msg)
                assert counted("position", before), _diag_values(diags["position"])
        pubs["effort"].publish(traj([point()]))
        assert counted("effort", total("effort")), _diag_values(diags["effort"])
        for m, sim in sims.items():
            assert sim.poll() is None, logs[m].read_text()[-2000:]
    finally:
        codes = [stop(s) for s in sims.values()]
        mon.close()
    assert codes == [0, 0], [logs[m].read_text()[-2000:] for m in logs]
    got = _diag_values(diags["position"])
    for kind, msgs in bad.items():
        assert got.get(kind) == str(len(msgs)), (kind, got)
    assert got.get("accepted") == "0", got
    assert _diag_values(diags["effort"]).get("wrong_mode") == "1"
    text = logs["position"].read_text()
    assert "Traceback" not in text and "(bad_trajectory)" in text
