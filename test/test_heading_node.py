"""Issue 13 on the ROS side, over real processes: the heading controller node (a short turn,
its goal topic and parameters under attack), wind in the simulator (steady-wind parameters,
the gusts parameter, the start_gust service under attack, a gust changing the state's wind
field and the motion) and a glide with a turn and a gust, recorded and replayed to Rerun.
"""
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from ros_helpers import (REPO, Monitor, bag_mcap, error_lines, new_domain, ros_env, start,
                         stamp, stop)
from ros_helpers import executor as _executor, spin_for as _spin_for

pytestmark = pytest.mark.ros


def _wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def _call(mon, clients, srv_type, name, request, timeout=30):
    client = clients.get(name)
    if client is None:
        client = clients[name] = mon.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), name
    future = client.call_async(request)
    ex = _executor(mon)
    ex.spin_until_future_complete(future, timeout_sec=timeout)
    ex.remove_node(mon.node)
    assert future.done(), f"{name} did not answer"
    return future.result()


def _param(name, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    if isinstance(value, bool):
        v = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, float):
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    else:
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    return Parameter(name=name, value=v)


def _finite_state(m):
    w = m.wind_velocity
    numbers = [w.x, w.y, w.z, m.head_position.x, m.head_position.y, m.head_position.z]
    numbers += list(m.euler) + list(m.angle_of_attack)
    numbers += [c for f in m.aero_force for c in (f.x, f.y, f.z)]
    return all(math.isfinite(v) for v in numbers)


# ---------------------------------------------------------------------------- bytes
def test_state_encoder_bytes_equal_serialize_message_with_the_wind():
    """The sim's pre-built CDR bytes (StateEncoder) are serialize_message's, wind field
    included, and decode to the numbers put in."""
    from rclpy.serialization import deserialize_message, serialize_message
    from snake_glider_msgs.msg import ChainState

    from snake_glider_sim.model import ChainModel
    from snake_glider_sim.ros.cdr import StateEncoder

    for n in (3, 4):
        m = ChainModel(n)
        enc = StateEncoder(n, m.joint_names)
        values = np.random.default_rng(n).normal(size=enc.size)
        values[enc.layout["wind_velocity"]] = (1.5, -2.25, 3.0)
        raw, _, _ = enc.encode(12.345, ChainState.STATUS_RUNNING, 77, values)
        msg = deserialize_message(raw, ChainState)
        # rclpy's bytes for the same message: the same but for alignment padding (rclpy
        # leaves whatever was in its buffer there), which decode() does not compare
        again = serialize_message(msg)
        assert len(again) == len(raw) and enc.decode(again) is not None
        assert np.array_equal(enc.decode(again)[3], values)
        assert (msg.wind_velocity.x, msg.wind_velocity.y, msg.wind_velocity.z) == \
            (1.5, -2.25, 3.0)
        assert list(msg.sweep) == list(values[enc.layout["sweep"]])
        sec, nsec, status, back = enc.decode(raw)
        assert np.array_equal(back, values) and (sec, status) == (12, 0)


# ---------------------------------------------------------------------------- heading node
def test_heading_node_turns_toward_the_goal_and_refuses_bad_goals(tmp_path):
    """sim (lockstep, as fast as possible, from the fixed point) + heading controller (goal
    30 deg left of the initial heading): the status says turning, then the error falls to
    within 5 deg; bad goals on the topic and the parameter are refused, the node goes on; a
    goal given afterwards and a sim reset start a new run from the new initial heading."""
    from rcl_interfaces.srv import SetParameters
    from std_msgs.msg import Float64
    from snake_glider_msgs.msg import HeadingStatus
    from snake_glider_msgs.srv import Reset

    domain = new_domain()
    hlog = tmp_path / "heading.log"
    heading = start("snake_glider_control", "heading",
                    {"n_links": 3, "goal_heading_deg": 30.0, "goal_frame": "initial"},
                    domain, hlog)
    mon = Monitor(domain)
    statuses, clients = [], {}
    mon.node.create_subscription(HeadingStatus, "heading_status", statuses.append, 1000)
    goal_pub = mon.node.create_publisher(Float64, "heading_goal", 10)
    sim = None
    try:
        # (the sim waits for the state subscribers only: the status topic must be matched
        # before it starts, or the first statuses of a fast lockstep run pass unseen)
        t0 = time.monotonic()
        while mon.node.count_publishers("heading_status") < 1 and time.monotonic() - t0 < 60:
            _spin_for(mon, 0.1)
        _spin_for(mon, 0.5)
        sim = start("snake_glider_sim", "sim",
                    {"lockstep": "true", "real_time_factor": 0.0,
                     "initial_condition": "fixed_point", "end_time_s": 8.0,
                     "wait_for_nodes": "heading,test_monitor"}, domain, tmp_path / "sim.log")
        assert mon.spin_until(lambda m: stamp(m) >= 8.0 - 1e-6, 120), "the run did not end"
        _spin_for(mon, 0.3)
        mon.spin_until(lambda m: len(statuses) >= 790, 30)  # (loaded: still queued)
        assert len(statuses) >= 790, len(statuses)
        # one status per state, stamped with it (lockstep: every state is commanded)
        state_stamps = {round(stamp(m), 6) for m in mon.states}
        assert {round(stamp(s), 6) for s in statuses} <= state_stamps
        first = statuses[0]
        h0 = math.degrees(first.heading)
        assert _wrap_deg(math.degrees(first.goal_heading) - h0) == pytest.approx(30.0, abs=1e-6)
        assert first.turning and first.direction == 1
        err = np.array([math.degrees(s.heading_error) for s in statuses])
        t = np.array([stamp(s) for s in statuses])
        turned = _wrap_deg(math.degrees(statuses[-1].heading) - h0)
        within = t[np.flatnonzero(np.abs(err) > 5.0)[-1] + 1] if np.any(np.abs(err) > 5.0) \
            else 0.0
        print(f"turn of 30 deg: {turned:.2f} deg turned in 8 s, within 5 deg from "
              f"t = {within:.2f} s, final error {err[-1]:.2f} deg, turning for "
              f"{sum(s.turning for s in statuses) * 0.01:.2f} s")
        assert abs(err[-1]) < 5.0 and err[-1] < err[0] - 20.0
        assert np.all(np.abs(err[t > 1.0]) < 30.0)  # not away from the goal first
        assert all(_finite_state(m) for m in mon.states)

        # Bad goals: refused with one line each, the goal unchanged, the node alive.
        for bad in (float("nan"), float("inf"), -float("inf"), 1e300, -1e7):
            goal_pub.publish(Float64(data=bad))
            _spin_for(mon, 0.05)
        r = _call(mon, clients, SetParameters, "/heading/set_parameters",
                  SetParameters.Request(parameters=[_param("goal_heading_deg", 1e300)]))
        assert not r.results[0].successful and "goal_heading_deg must be finite" in \
            r.results[0].reason, r.results[0].reason
        for name, value in (("law", "yaw_feedback"), ("goal_frame", "absolute"),
                            ("settle_s", 1.0)):
            r = _call(mon, clients, SetParameters, "/heading/set_parameters",
                      SetParameters.Request(parameters=[_param(name, value)]))
            assert not r.results[0].successful and f"read-only parameter: {name}" in \
                r.results[0].reason, (name, r.results[0].reason)
        _spin_for(mon, 0.3)
        assert heading.poll() is None, "the heading node exited on a bad goal"
        assert "goal refused: heading_goal (std_msgs/Float64) must be finite" in \
            hlog.read_text()

        # A good goal (rad, relative: goal_frame initial), then a reset: the new run's
        # goal is the new initial heading + 10 deg.
        goal_pub.publish(Float64(data=math.radians(10.0)))
        _spin_for(mon, 0.3)
        t0 = time.monotonic()  # (taken before the reset: on a loaded machine that can be later)
        while "goal heading 10 deg (initial) from topic heading_goal" not in hlog.read_text() \
                and time.monotonic() - t0 < 30:
            _spin_for(mon, 0.1)
        statuses.clear()
        r = _call(mon, clients, Reset, "reset", Reset.Request(to_fixed_point=True))
        assert r.success, r.message
        assert mon.spin_until(lambda m: stamp(m) >= 1.0, 60)
        _spin_for(mon, 0.2)
        after = [s for s in statuses if stamp(s) < 1.0]
        assert after and stamp(after[0]) == pytest.approx(0.0)
        assert _wrap_deg(math.degrees(after[0].goal_heading - after[0].heading)) == \
            pytest.approx(10.0, abs=1e-6)
    finally:
        mon.close()
        assert sim is None or stop(sim) == 0
        assert stop(heading) == 0
    assert "goal heading 10 deg (initial) from topic heading_goal" in hlog.read_text()


# (ros args, text the one-line error must contain)
HEADING_STARTUP_ATTACKS = [
    (["-p", "law:=bogus"], "parameter law must be one of"),
    (["-p", "goal_heading_deg:=1e300"], "goal_heading_deg must be finite"),
    (["-p", "goal_frame:=relative"], "parameter goal_frame must be one of"),
    (["-p", "settle_s:=-0.0"], "parameter settle_s must be a number in"),
    (["-p", "on_band_deg:=1e300"], "parameter on_band_deg must be a number in"),
    (["-p", "n_links:=2"], "n_links must be 0 (from the state) or an integer in 3..100"),
]


def test_heading_node_startup_attacks_exit_2_with_one_line():
    procs = []
    for args, _ in HEADING_STARTUP_ATTACKS:
        cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_control",
               "heading", "--ros-args"] + args
        procs.append(subprocess.Popen(cmd, env=ros_env(new_domain()), cwd=REPO,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True))
    for (args, text), proc in zip(HEADING_STARTUP_ATTACKS, procs):
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        lines = error_lines(err)
        assert proc.returncode == 2, (args, err)
        assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0], \
            (args, err)


# ---------------------------------------------------------------------------- wind in the sim
# (StartGust request fields, text the refusal must contain)
GUST_ATTACKS = [
    (dict(peak_m_s=float("nan")), "gust peak_m_s must be finite"),
    (dict(peak_m_s=-1.0), "gust peak_m_s must be between 0 and 100"),
    (dict(peak_m_s=1e300), "gust peak_m_s must be between 0 and 100"),
    (dict(length_m=0.0), "gust length_m must be > 0"),
    (dict(length_m=1e300), "gust length_m must be > 0 and <= 10000"),
    (dict(length_m=1e-300), "shorter than"),
    (dict(direction=[0.0, 0.0, 0.0]), "gust direction must be a non-zero vector"),
    (dict(direction=[float("nan"), 0.0, 1.0]), "gust direction contains NaN"),
    (dict(direction=[1e300, 1e300, -1e300]), None),  # accepted: normalised without overflow
    (dict(delay_s=-1.0), "delay_s must be in 0..1e+06"),
    (dict(delay_s=float("inf")), "delay_s must be in"),
    (dict(delay_s=1e300), "delay_s must be in"),
    (dict(encounter_speed_m_s=-9.0), "gust encounter_speed_m_s must be > 0"),
    (dict(encounter_speed_m_s=1e300), "gust encounter_speed_m_s must be > 0 and <= 100"),
]
# (parameters set together, text the refusal must contain)
WIND_PARAMETER_ATTACKS = [
    ([("wind_x_m_s", 1e300)], "wind_x_m_s out of range Min: -100.0, Max: 100.0"),  # (rclpy)
    ([("wind_z_m_s", float("nan"))], "wind_z_m_s out of range"),
    ([("wind_y_m_s", "strong")], None),  # a type change: rclpy's to refuse
    ([("gusts", "bogus")], "parameter gusts: gust 1 'bogus' must be PEAK,LENGTH,DIRECTION"),
    ([("gusts", "3,10,sideways,1")], "DIRECTION 'sideways' must be lateral, vertical"),
    ([("gusts", "1e300,10,lateral,1")], "gust peak_m_s must be between 0 and 100"),
    ([("gusts", "3,10,0:0:0,1")], "gust direction must be a non-zero vector"),
    ([("gusts", "3,nan,lateral,1")], "gust length_m must be finite"),
    ([("gusts", ";".join(["1,10,vertical,1"] * 101))], "at most 100 gusts"),
]


def test_wind_parameters_and_gust_service(tmp_path):
    """The steady wind of the parameters is in every state; start_gust refuses bad gusts
    with the model's message and starts a good one, which shows in the state's wind field
    as the 1-cosine profile and changes the motion; a reset clears it; the gusts parameter
    is validated and its gusts come back after a reset."""
    from rcl_interfaces.srv import SetParameters
    from snake_glider_msgs.srv import Reset, StartGust, Step
    from std_srvs.srv import Trigger

    domain = new_domain()
    sim = start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                            "wind_x_m_s": 1.0}, domain, tmp_path / "sim.log")
    mon = Monitor(domain)
    clients = {}

    def call(srv_type, name, req):
        return _call(mon, clients, srv_type, name, req)

    def gust_request(**fields):
        req = StartGust.Request(peak_m_s=2.0, length_m=4.5, direction=[0.0, 0.0, 1.0],
                                delay_s=0.2)
        for k, v in fields.items():
            setattr(req, k, v)
        return req

    def run_1s(gust=None):
        """Reset to the fixed point, start ``gust`` (fields), step 1 s; the states."""
        assert call(Reset, "reset", Reset.Request(to_fixed_point=True)).success
        if gust is not None:
            r = call(StartGust, "start_gust", gust_request(**gust))
            assert r.success, r.message
            assert r.start_time_s == pytest.approx(0.2) and r.end_time_s == pytest.approx(0.7)
        mon.states.clear()
        assert call(Step, "step", Step.Request(steps=100)).success
        assert mon.spin_until(lambda m: stamp(m) >= 1.0 - 1e-6, 30)
        by_step = {m.step: m for m in mon.states if m.step > 0}  # (paused: repeats)
        return [by_step[k] for k in sorted(by_step)]

    try:
        assert mon.spin_until(lambda m: True, 60)
        w = mon.states[-1].wind_velocity
        assert (w.x, w.y, w.z) == (1.0, 0.0, 0.0)
        assert call(Trigger, "pause", Trigger.Request()).success
        for fields, text in GUST_ATTACKS:
            r = call(StartGust, "start_gust", gust_request(**fields))
            if text is None:
                assert r.success, (fields, r.message)
                continue
            assert not r.success and r.message.startswith("start_gust refused: ") and \
                text in r.message, (fields, r.message)
            assert "\n" not in r.message
        for params, text in WIND_PARAMETER_ATTACKS:
            r = call(SetParameters, "/sim/set_parameters", SetParameters.Request(
                parameters=[_param(k, v) for k, v in params]))
            assert not all(x.successful for x in r.results), params
            if text is not None:
                reasons = " ".join(x.reason for x in r.results)
                assert text in reasons, (params, reasons)
        # each component in range, the magnitude not (set_parameters applies one at a time)
        for params, ok in (([("wind_x_m_s", 80.0)], True), ([("wind_y_m_s", 80.0)], False),
                           ([("wind_x_m_s", 1.0)], True)):
            r = call(SetParameters, "/sim/set_parameters", SetParameters.Request(
                parameters=[_param(k, v) for k, v in params]))
            assert r.results[0].successful == ok, (params, r.results[0].reason)
            if not ok:
                assert "the wind's magnitude must not exceed 100 m/s" in r.results[0].reason
        assert sim.poll() is None

        still = run_1s()          # (the reset cleared the gust accepted above)
        gusty = run_1s(dict())
        t = np.array([stamp(m) for m in gusty])
        wz = np.array([m.wind_velocity.z for m in gusty])
        wx = np.array([m.wind_velocity.x for m in gusty])
        expected = np.where((t >= 0.2) & (t <= 0.7), 1.0 - np.cos(2 * np.pi * (t - 0.2) / 0.5),
                            0.0)
        assert np.allclose(wz, expected, atol=1e-9) and wz.max() == pytest.approx(2.0)
        assert np.all(wx == 1.0)
        assert all(m.wind_velocity.z == 0.0 for m in still)
        # the same start, the same steps: the gust alone moved the glider
        dz = gusty[-1].head_position.z - still[-1].head_position.z
        dv = abs(gusty[-1].com_velocity.z - still[-1].com_velocity.z)
        assert dv > 0.05 and abs(dz) > 1e-3, (dz, dv)
        assert [round(stamp(m), 6) for m in gusty] == [round(stamp(m), 6) for m in still]
        assert len(gusty) == 100

        # The gusts parameter: validated above; a good value applies at once and again
        # after a reset (its times are since the reset); the steady wind changes at once.
        r = call(SetParameters, "/sim/set_parameters", SetParameters.Request(parameters=[
            _param("gusts", "1,9,-vertical,0.5"), _param("wind_x_m_s", 0.0)]))
        assert all(x.successful for x in r.results), r
        again = run_1s()
        wz = np.array([m.wind_velocity.z for m in again])
        assert wz.min() == pytest.approx(-1.0) and all(m.wind_velocity.x == 0.0 for m in again)
        assert all(_finite_state(m) for m in mon.states)
        assert sim.poll() is None
    finally:
        mon.close()
        assert stop(sim) == 0


# ---------------------------------------------------------------------------- glide
def test_glide_with_a_turn_and_a_gust_is_recorded_and_replayed(tmp_path):
    """glide --controller heading --goal-deg 30 --gust 1,10,lateral,3 --phi-deg 0 --psi-deg 0:
    the bag has the
    heading status (turning, then holding) and the wind in the states; the .rrd has the
    wind and goal arrows and the heading plots."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from snake_glider_sim.ros.glide_run import run_glide

    folder = str(tmp_path / "turn")
    # (from the fixed point's attitude: from the default perturbed start the LQR's recovery
    # alone turns the 3-chain by about 24 deg, most of this goal)
    s = run_glide("heading", 3, 6.0, 0.0, 0.0, output=folder, rrd=True, domain_id=new_domain(),
                  gusts="1,10,lateral,3", goal_deg=30.0)
    assert s["status"] == "running" and s["final_time_s"] == pytest.approx(6.0)
    assert all(code == 0 for code in s["exit_codes"].values()), s["exit_codes"]
    statuses, states, arrays = [], [], []
    with open(bag_mcap(folder), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(
                topics=["/state", "/heading_status", "/markers"]):
            {"/state": states, "/heading_status": statuses,
             "/markers": arrays}[channel.topic].append(msg)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert meta["snake_glider_run"]["gusts"] == "1,10,lateral,3"
    assert meta["snake_glider_run"]["goal_heading_deg"] == "30.0"
    assert len(statuses) >= 590 and any(st.turning for st in statuses)
    assert statuses[-1].goal_heading == statuses[0].goal_heading
    # the gust: 10 m at 9 m/s from t = 3 s, horizontal, 90 deg left of the initial heading
    t = np.array([stamp(m) for m in states])
    w = np.array([[m.wind_velocity.x, m.wind_velocity.y, m.wind_velocity.z] for m in states])
    inside = (t > 3.0) & (t < 3.0 + 10.0 / 9.0)
    assert np.all(w[~inside] == 0.0) and np.all(w[:, 2] == 0.0)
    assert np.linalg.norm(w, axis=1).max() == pytest.approx(1.0, abs=1e-3)
    v0 = states[0].com_velocity
    left = np.array([-v0.y, v0.x]) / math.hypot(v0.x, v0.y)
    peak = w[np.argmax(np.linalg.norm(w, axis=1)), :2]
    assert peak @ left == pytest.approx(1.0, abs=1e-3)

    # the markers (RViz, Foxglove): a wind arrow from the head during the gust, a DELETE of
    # it outside
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in states}
    seen = 0
    for a in arrays:
        wind = [m for m in a.markers if m.ns == "wind"]
        st = by_stamp[(a.markers[0].header.stamp.sec, a.markers[0].header.stamp.nanosec)]
        wv = np.array([st.wind_velocity.x, st.wind_velocity.y, st.wind_velocity.z])
        assert len(wind) == 1
        if np.any(wv):
            seen += 1
            p0, p1 = ([q.x, q.y, q.z] for q in wind[0].points)
            assert wind[0].action == 0 and np.allclose(np.subtract(p1, p0), 0.1 * wv)
            assert np.allclose(p0, [st.link_points[0].x, st.link_points[0].y,
                                    st.link_points[0].z])
        else:
            assert wind[0].action == 2  # DELETE
    assert seen >= 25  # 30 Hz over the 1.1 s gust

    import rerun.chunk as rc

    rows = {}
    for chunk in rc.RrdReader(s["rrd"]).store().stream():
        if "sim_time" in chunk.timeline_names:  # (not the static series styles)
            rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    for entity in ("/world/glider/wind", "/world/wind", "/plots/wind/y", "/plots/heading/heading"):
        assert rows.get(entity, 0) == len(states), entity
    for entity in ("/world/glider/heading_goal", "/plots/heading/goal", "/plots/heading/error"):
        assert rows.get(entity, 0) == len(statuses), entity
    # what is drawn: the wind arrow is the state's wind to scale, the goal arrow points along
    # the goal heading, the error plotted is the status's
    from snake_glider_sim.ros import rerun_layout
    cols = {}
    for chunk in rc.RrdReader(s["rrd"]).store().stream():
        path = str(chunk.entity_path)
        if path in ("/world/glider/wind", "/world/glider/heading_goal",
                    "/plots/heading/error") and "sim_time" in chunk.timeline_names:
            batch = chunk.to_record_batch()
            name = next(n for n in batch.schema.names if n.endswith(("vectors", "scalars")))
            cols.setdefault(path, []).extend(batch.column(name).to_pylist())
    wind_arrows = np.array([v[0] for v in cols["/world/glider/wind"]])
    assert np.abs(wind_arrows).max() > 0
    assert np.linalg.norm(wind_arrows, axis=1).max() == pytest.approx(
        rerun_layout.WIND_SCALE_S * np.linalg.norm(w, axis=1).max(), rel=1e-6)
    goal = np.array(cols["/world/glider/heading_goal"][0][0])
    assert math.atan2(goal[1], goal[0]) == pytest.approx(statuses[0].goal_heading, abs=1e-6)
    errors = sorted(v[0] for v in cols["/plots/heading/error"])
    assert errors == pytest.approx(sorted(math.degrees(st.heading_error) for st in statuses))


def test_glide_refuses_bad_turn_and_gust_arguments(tmp_path):
    cases = [
        (["--gust", "3,10,sideways,4"], "DIRECTION 'sideways' must be lateral"),
        (["--gust", "3,10,lateral"], "must be PEAK,LENGTH,DIRECTION,START"),
        (["--gust", "200,10,lateral,4"], "gust peak_m_s must be between 0 and 100"),
        (["--goal-deg", "30"], "--goal-deg and --heading-law need --controller heading"),
        (["--controller", "heading", "--goal-deg", "nan"], "--goal-deg must be a finite"),
    ]
    for args, text in cases:
        r = subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                            "snake_glider_sim", "glide", "--no-rrd", "--output",
                            str(tmp_path / "never"), *args], capture_output=True, text=True,
                           env=ros_env(new_domain()), cwd=REPO, timeout=60)
        lines = error_lines(r.stderr)
        assert r.returncode == 2 and len(lines) == 1 and text in lines[0], (args, r.stderr)
        assert not (tmp_path / "never").exists()


def test_lockstep_run_with_a_gust_and_the_heading_controller_is_the_same_bag_twice(tmp_path):
    """The same lockstep run (sim with a gust from the gusts parameter + heading controller
    + recorder) twice: every state the same, bit for bit, the wind field included."""
    from test_lockstep_determinism import _run, _states

    params = {"gusts": "1,10,lateral,0.5", "initial_condition": "fixed_point"}
    (a, na), (b, nb) = (_run(tmp_path, f"run{k}", "heading", params, 2.0) for k in (1, 2))
    sa, sb = _states(a), _states(b)
    assert na == len(sa) and nb == len(sb)
    first_a, first_b = [s[2] for s in sa].index(1), [s[2] for s in sb].index(1)
    assert sa[first_a:] == sb[first_b:] and len(sa) - first_a == 200
    winds = [s[-1] for s in sa[first_a:]]
    assert max(abs(w[0]) + abs(w[1]) for w in winds) > 0.5  # the gust blew in the bag


def test_controller_nodes_feed_back_the_velocity_relative_to_the_air(tmp_path):
    """In wind the lqr node's law sees the state relative to the air (the message's
    wind_velocity subtracted, as the library's simulate does by default): its command for a
    state in a 3 m/s wind equals the library's law on ChainModel(wind=...).air_relative_state
    (an independent computation of C w), for both the sim's byte layout and a general message
    (another frame id: the deserialising path), and differs from the law on the ground
    velocity."""
    from rclpy.serialization import deserialize_message, serialize_message
    from snake_glider_msgs.msg import ChainState, JointCommand

    from snake_glider_sim.model import ChainModel, Wind, lqr_controller
    from snake_glider_sim.model import kernels as fast
    from snake_glider_sim.ros import cdr

    still = ChainModel(3)
    wind = np.array([1.0, 3.0, -0.5])
    windy = ChainModel(3, wind=Wind(steady_m_s=wind))
    law = lqr_controller(still)
    x = still.fixed_point().state.copy()
    x[3:6] += (0.1, -0.05, 0.3)  # tilted and yawed, so that C w mixes the axes
    want = law(1.0, windy.air_relative_state(1.0, x))
    ground = law(1.0, x)
    assert np.max(np.abs(want - ground)) > 1e-4  # the wind matters for this law

    # the sim's own layout: the numbers of the message (fast.outputs) for x, with the wind
    enc = cdr.StateEncoder(3, still.joint_names)
    values = np.zeros(enc.size)
    ok = fast.outputs(still._plant, x, np.zeros(2), values[:enc.layout["wind_velocity"].start])
    assert ok
    values[enc.layout["wind_velocity"]] = wind
    raw_fast, _, _ = enc.encode(1.0, 0, 7, values)
    general = deserialize_message(raw_fast, ChainState)
    general.header.frame_id = "map"  # not the sim's layout: the general decoding path

    domain = new_domain()
    proc = start("snake_glider_control", "lqr", {"n_links": 3}, domain, tmp_path / "lqr.log")
    mon = Monitor(domain)
    commands = []
    mon.node.create_subscription(JointCommand, "joint_command", commands.append, 100)
    pub = mon.node.create_publisher(ChainState, "state", 10)
    try:
        for raw in (raw_fast, serialize_message(general)):
            n = len(commands)
            t0 = time.monotonic()
            while len(commands) == n and time.monotonic() - t0 < 90:
                pub.publish(raw)
                _spin_for(mon, 0.1)
            assert len(commands) > n, (tmp_path / "lqr.log").read_text()
            got = np.array(commands[-1].effort)
            assert np.allclose(got, want, rtol=1e-9, atol=1e-12), (got, want, ground)
    finally:
        mon.close()
        assert stop(proc) == 0
