"""Integration tests over real rclpy processes and Fast DDS (each test its own ROS_DOMAIN_ID)."""
import math
import os
import subprocess

import numpy as np
import pytest

from ros_helpers import (Monitor, bag_mcap, new_domain, published_count, ros_env, start, stamp,
                         stop)

pytestmark = pytest.mark.ros


def test_glide_lqr_converges_and_mcap_has_every_message(tmp_path):
    from snake_glider_sim.ros.glide_run import run_glide

    folder = str(tmp_path / "glide")
    out = bag_mcap(folder)
    # (whole numbers, as a Python caller writes them: the sim's double parameters get floats)
    s = run_glide("lqr", 3, 15, 30, 40, output=folder, rrd=True, domain_id=new_domain())
    assert s["status"] == "running" and s["final_time_s"] == pytest.approx(15.0)
    assert abs(s["phi_deg"]) < 0.5 and abs(s["psi_deg"]) < 0.5  # converged (fig. 3)
    assert all(code == 0 for code in s["exit_codes"].values()), s["exit_codes"]

    # Every published state is in the file: counts, steps without gaps, stamps in order.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    def read_ros2_messages(path, topics=None):
        with open(path, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages(topics=topics):
                yield msg

    published = published_count(os.path.join(s["logs"], "sim.log"))
    states = list(read_ros2_messages(out, topics=["/state"]))
    assert published and len(states) == published
    steps = [m.step for m in states]
    assert steps[-1] == 1500 and sorted(set(steps)) == list(range(1501))
    stamps = [stamp(m) for m in states]
    assert all(b >= a for a, b in zip(stamps, stamps[1:])) and stamps[-1] == pytest.approx(15.0)
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        topics = {c.topic: c for c in summary.channels.values()}
        assert {"/state", "/joint_command", "/joint_states", "/clock"} <= set(topics)
        for ch in topics.values():
            assert ch.message_encoding == "cdr" and "offered_qos_profiles" in ch.metadata
            assert summary.schemas[ch.schema_id].encoding == "ros2msg"
        counts = summary.statistics.channel_message_counts
        assert counts[topics["/state"].id] == published
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["snake_glider_run"]["controller"] == "lqr"
        assert meta["snake_glider_run"]["dropped_states"] == "0"
    # Every schema decodes: read every message of every topic.
    n_all = sum(1 for _ in read_ros2_messages(out))
    assert n_all == sum(counts.values())

    # rerun's own MCAP importer accepts the file.
    from snake_glider_sim.ros.rerun_env import analytics_off_env

    rerun = os.path.join(os.path.dirname(os.sys.executable), "rerun")
    conv = subprocess.run([rerun, "mcap", "convert", out, "-o", str(tmp_path / "conv.rrd")],
                          capture_output=True, text=True,
                          env=analytics_off_env(ros_env(0)), timeout=300)
    assert conv.returncode == 0, conv.stderr[-2000:]
    assert os.path.getsize(tmp_path / "conv.rrd") > 1000

    # The replay's .rrd has the chain, the plots and the sim-time timeline.
    import rerun.chunk as rc

    rows = {}
    timelines = set()
    for chunk in rc.RrdReader(s["rrd"]).store().stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
        timelines |= set(chunk.timeline_names)
    for entity in ("/world/chain", "/world/head_trail", "/plots/angles/roll",
                   "/plots/angles/pitch", "/plots/com_velocity/z", "/plots/joints/joint_1/torque",
                   "/plots/angle_of_attack/link_3"):
        assert rows.get(entity) == published, (entity, rows.get(entity))
    assert "sim_time" in timelines


def test_swap_lqr_for_torque_undulation_mid_run(tmp_path):
    domain = new_domain()
    live = tmp_path / "live.rrd"
    sim = start("snake_glider_sim", "sim", {"real_time_factor": 0.0, "lockstep": "true",
                                            "min_subscribers": 1, "rerun_rrd": str(live)},
                domain, tmp_path / "sim.log")
    lqr = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr.log")
    mon = Monitor(domain)
    try:
        assert mon.spin_until(lambda m: stamp(m) >= 3.0, 120), "sim did not reach 3 s with lqr"
        assert stop(lqr) == 0
        t_swap = stamp(mon.states[-1])
        tu = start("snake_glider_control", "torque_undulation", {"amplitude": 0.5},
                   domain, tmp_path / "tu.log")
        assert mon.spin_until(lambda m: stamp(m) >= t_swap + 6.0, 180), \
            "sim did not go on under torque_undulation"
        last = mon.states[-1]
        assert last.status == 0
        late = [m for m in mon.states if stamp(m) > t_swap + 3.0]
        phi_psi = np.degrees([[m.euler[0], m.euler[1]] for m in late])
        assert np.abs(phi_psi).max() < 15.0  # upright, oscillating about the fixed point
        assert np.abs(phi_psi).max() > 0.05  # ... and the periodic term is acting
        assert stop(tu) == 0
    finally:
        mon.close()
        assert stop(sim) == 0
        stop(lqr)
    # The simulator's live Rerun log holds the whole run.
    import rerun.chunk as rc

    rows = {}
    for chunk in rc.RrdReader(str(live)).store().stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    assert rows["/world/chain"] == published_count(tmp_path / "sim.log")


def test_kinematic_gait_drives_20_links_in_position_mode(tmp_path):
    from snake_glider_sim.model import TravellingWaveGait

    domain = new_domain()
    sim = start("snake_glider_sim", "sim", {"n_links": 20, "command_mode": "position",
                                            "initial_condition": "passive",
                                            "real_time_factor": 0.0, "lockstep": "true",
                                            "min_subscribers": 1}, domain, tmp_path / "sim.log")
    gait = start("snake_glider_control", "kinematic_gait", {"frequency_hz": 1.6}, domain,
                 tmp_path / "gait.log")
    mon = Monitor(domain)
    try:
        assert mon.spin_until(lambda m: stamp(m) >= 1.0, 240), "20-link run did not reach 1 s"
        ref = TravellingWaveGait(20, 1.6)
        m = mon.states[-1]
        th, _, _ = ref(stamp(m))
        assert m.n_links == 20 and m.status == 0
        # The shape follows equation (7) (to the command's one-period hold).
        assert np.abs(np.asarray(m.shape_angle) - th).max() < 0.1
        assert max(abs(math.degrees(m.euler[0])), abs(math.degrees(m.euler[1]))) < 80
        assert np.all(np.isfinite(m.joint_effort))
    finally:
        mon.close()
        assert stop(gait) == 0
        assert stop(sim) == 0


def test_services_reset_pause_step_resume(tmp_path):
    from snake_glider_msgs.srv import Reset, Step
    from std_srvs.srv import Trigger

    domain = new_domain()
    sim = start("snake_glider_sim", "sim", {"real_time_factor": 0.0, "lockstep": "true",
                                            "min_subscribers": 1}, domain, tmp_path / "sim.log")
    lqr = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr.log")
    mon = Monitor(domain)

    def call(srv_type, name, request):
        client = mon.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=30), name
        future = client.call_async(request)
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=mon.context)
        ex.add_node(mon.node)
        ex.spin_until_future_complete(future, timeout_sec=30)
        ex.remove_node(mon.node)
        mon.node.destroy_client(client)
        assert future.done(), name
        return future.result()

    try:
        assert mon.spin_until(lambda m: stamp(m) >= 0.5, 60)
        r = call(Trigger, "pause", Trigger.Request())
        assert r.success
        assert mon.spin_until(lambda m: m.status == 2, 10)  # STATUS_PAUSED
        t_paused = stamp(mon.states[-1])
        r = call(Step, "step", Step.Request(steps=7))
        assert r.success
        assert mon.spin_until(lambda m: stamp(m) >= t_paused + 0.07 - 1e-9, 10)
        assert stamp(mon.states[-1]) == pytest.approx(t_paused + 0.07, abs=1e-9)
        r = call(Reset, "reset", Reset.Request(to_fixed_point=True))
        assert r.success, r.message
        assert mon.spin_until(lambda m: stamp(m) == 0.0, 10)
        m = mon.states[-1]
        assert abs(m.euler[0]) < 1e-12 and abs(m.euler[1]) < 1e-12
        r = call(Reset, "reset", Reset.Request(n_links=1))
        assert not r.success and "n_links" in r.message
        r = call(Trigger, "resume", Trigger.Request())
        assert r.success
        assert mon.spin_until(lambda m: stamp(m) >= 0.5 and m.status == 0, 60)
    finally:
        mon.close()
        assert stop(lqr) == 0
        assert stop(sim) == 0
