"""Recordings work with the field's tools, checked with those tools (issue #9).

A fresh recording (sim + lqr + record with use_sim_time, real processes) and the committed
example are read by independent readers, each decoding every message from the file's own
embedded definitions: rosbags (``rosbag2.Reader`` on the bag folder, ``AnyReader``, which
also checks each schema's RIHS01 hash), Rerun's own MCAP loader (``rerun mcap convert``: no
type left unresolved) and the parsers Foxglove uses (@foxglove/rosmsg, rosmsg2-serialization,
run with Node from test/foxglove). Plus namespaces, two robots on one domain, and what the
recorder refuses to overwrite.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ros_helpers import (REPO, Monitor, bag_mcap, foxglove_decode, new_domain, published_count,
                         ros_env, start, stamp, stop)

pytestmark = pytest.mark.ros

EXAMPLE = os.path.join(REPO, "bags", "example", "lqr_n3_3s")
RERUN = os.path.join(os.path.dirname(sys.executable), "rerun")
PERIOD_NS = 10_000_000  # the sim's default 100 Hz


def _wait_for(path, text, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if os.path.exists(path) and text in Path(path).read_text():
            return True
        time.sleep(0.2)
    return False


def _glide(tmp, domain, name, ns=None, end_time_s=3.0, sim_params=None):
    """sim (lockstep) + lqr + record as real processes; returns (bag folder, sim log)."""
    ros_args = ("-r", f"__ns:={ns}") if ns else ()
    out = tmp / name
    rec = start("snake_glider_sim", "record", {"output": str(out), "use_sim_time": "true"},
                domain, tmp / f"{name}_rec.log", ros_args)
    lqr = start("snake_glider_control", "lqr", {}, domain, tmp / f"{name}_lqr.log", ros_args)
    sim_log = tmp / f"{name}_sim.log"
    sim = start("snake_glider_sim", "sim", {"lockstep": "true", "real_time_factor": 0.0,
                                            "end_time_s": end_time_s, "min_subscribers": 2,
                                            **(sim_params or {})},
                domain, sim_log, ros_args)
    try:
        assert _wait_for(sim_log, "run complete", 180), sim_log.read_text()
        time.sleep(0.5)
    finally:
        codes = [stop(sim), stop(lqr)]
        codes.append(stop(rec))
    assert codes == [0, 0, 0], (codes, (tmp / f"{name}_rec.log").read_text())
    return out, sim_log


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fresh")
    folder, sim_log = _glide(tmp, new_domain(), "fresh")
    return folder, published_count(sim_log)


def _file_counts(mcap_path):
    """Messages per topic counted by the mcap library from the records themselves."""
    from mcap.reader import make_reader

    counts = {}
    with open(mcap_path, "rb") as fh:
        for _, channel, _ in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


@pytest.fixture(params=["fresh", "example"])
def bag(request):
    if request.param == "example":
        return Path(EXAMPLE)
    return request.getfixturevalue("fresh")[0]


def test_rosbag2_reader_reads_the_folder_with_the_files_counts(bag):
    from rosbags.rosbag2 import Reader

    counts = _file_counts(bag_mcap(bag))
    with Reader(bag) as reader:
        meta = {c.topic: c for c in reader.connections}
        assert {t: c.msgcount for t, c in meta.items()} == counts
        assert reader.message_count == sum(counts.values())
        assert not reader.compression_mode and not reader.compression_format  # none
        state = meta["/state"]
        assert state.msgtype == "snake_glider_msgs/msg/ChainState"
        assert state.ext.serialization_format == "cdr"
        # The publishers' offered QoS (the sim's reliable, volatile publisher), not ours.
        qos = state.ext.offered_qos_profiles
        assert len(qos) == 1 and qos[0].reliability.name == "RELIABLE"
        assert qos[0].durability.name == "VOLATILE"
        first, last = reader.start_time, reader.end_time
    # Start and duration span the messages' log times.
    from mcap.reader import make_reader

    with open(bag_mcap(bag), "rb") as fh:
        times = [m.log_time for _, _, m in make_reader(fh).iter_messages()]
    assert first == min(times) and last == max(times) + 1  # rosbags: end is exclusive


def test_rosbags_anyreader_decodes_every_message_from_embedded_definitions(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:  # types from the bag alone (EMPTY typestore)
        n, states = 0, []
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            n += 1
            if conn.topic == "/state":
                states.append(msg)
        total = sum(c.msgcount for c in reader.connections)
    assert n == total and len(states) > 100
    assert all(m.n_links == 3 and len(m.link_points) == 4 for m in states)
    assert states[-1].header.frame_id == "world"


def test_rerun_mcap_loader_resolves_every_type(bag, tmp_path):
    import rerun.chunk as rc

    out = tmp_path / "conv.rrd"
    from snake_glider_sim.ros.rerun_env import analytics_off_env

    conv = subprocess.run([RERUN, "mcap", "convert", bag_mcap(bag), "-o", str(out)],
                          capture_output=True, text=True, env=analytics_off_env(ros_env(0)),
                          timeout=300)
    assert conv.returncode == 0, conv.stderr[-2000:]
    assert "cannot be resolved" not in conv.stderr, conv.stderr[-3000:]
    counts = _file_counts(bag_mcap(bag))
    decoded, raw, transforms = {}, {}, {}
    for chunk in rc.RrdReader(str(out)).store().stream():
        names = chunk.to_record_batch().schema.names
        path = str(chunk.entity_path)
        if "McapMessage:data" in names:  # the raw fallback: a type Rerun could not read
            raw[path] = raw.get(path, 0) + chunk.num_rows
        elif "Transform3D:translation" in names:  # TFMessage: one row per transform
            transforms[path] = transforms.get(path, 0) + chunk.num_rows
        elif any(n.endswith(":message") for n in names) or "TextDocument:text" in names:
            decoded[path] = decoded.get(path, 0) + chunk.num_rows
    assert not raw, raw
    # Every topic of the file comes out decoded (JointState as Rerun's own scalars, TF as
    # its own transforms between named frames, the URDF text as a text document).
    for topic, n in counts.items():
        if topic == "/joint_states":
            continue
        if topic in ("/tf", "/tf_static"):
            assert transforms.get(topic) == _transform_count(bag, topic), topic
            continue
        assert decoded.get(topic) == n, (topic, decoded.get(topic), n)


def _transform_count(bag, topic):
    """Transforms in all TFMessages of ``topic``, counted by rosbags."""
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return sum(len(reader.deserialize(raw, c.msgtype).transforms)
                   for c, _, raw in reader.messages(conns))


def test_foxglove_parsers_decode_every_message(bag):
    out = foxglove_decode(bag_mcap(bag))
    assert out["errors"] == []
    assert out["counts"] == _file_counts(bag_mcap(bag))
    assert out["sample"]["/state"]["n_links"] == 3


def test_log_time_is_sim_time(fresh):
    """use_sim_time: a run faster than real time is stored on the simulation timeline."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    folder, published = fresh
    with open(bag_mcap(folder), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        pairs = [(m.log_time, round(stamp(msg) * 1e9))
                 for _, _, m, msg in reader.iter_decoded_messages(topics=["/state"])]
    assert len(pairs) == published
    lags = sorted(abs(s - lt) for lt, s in pairs)
    # The log time is the recorder's clock (driven by /clock) when the message is taken, as
    # with rosbag2 --use-sim-time: /clock is published before each state, so it is mostly
    # the state's own stamp; on a loaded machine the recorder may take a state a few periods
    # after the clock moved on (rclpy keeps only the newest /clock), never more than 0.1 s.
    assert lags[len(lags) // 2] <= PERIOD_NS and lags[-1] <= 10 * PERIOD_NS, lags[-5:]
    # Simulation time, not the wall clock of the run (which would be ~1.8e18 ns).
    assert pairs[-1][0] == pytest.approx(3e9, abs=10 * PERIOD_NS)


def test_namespaced_robot_records_and_replays(tmp_path):
    from rosbags.rosbag2 import Reader

    folder, sim_log = _glide(tmp_path, new_domain(), "ns", ns="/robot1", end_time_s=1.0)
    with Reader(folder) as reader:
        topics = {c.topic for c in reader.connections}
    assert {"/robot1/state", "/robot1/joint_command", "/robot1/joint_states", "/clock",
            "/diagnostics"} <= topics
    r = subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                        "snake_glider_sim", "replay", str(folder), "--output",
                        str(tmp_path / "ns.rrd")], capture_output=True, text=True,
                       env=ros_env(0), timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert f"{published_count(sim_log)} states" in r.stdout
    # the robot's own URDF (frames prefixed robot1/) drives the robot model: no warning
    assert "robot model" not in r.stderr, r.stderr
    import rerun.chunk as rc

    frames = {str(c.entity_path) for c in rc.RrdReader(str(tmp_path / "ns.rrd")).store().stream()}
    assert {"/robot/tf/robot1/base_link", "/robot/tf/robot1/link_2"} <= frames, sorted(frames)


def spin_until_count(mon, items, count, timeout):
    """Spin the Monitor's node until ``items`` (filled by one of its callbacks) holds
    ``count`` entries; False on timeout."""
    from ros_helpers import executor

    ex = executor(mon)
    t0 = time.monotonic()
    while len(items) < count and time.monotonic() - t0 < timeout:
        ex.spin_once(timeout_sec=0.05)
    ex.remove_node(mon.node)
    return len(items) >= count


def test_two_robots_one_clock_and_the_recorder_counts_no_false_drops(tmp_path):
    """Two sims on one domain: robot2 has publish_clock false, so /clock has one publisher;
    a recorder of robot1's topics sees robot1's sim only; and two sims on ONE state topic
    (a misconfiguration) are told apart by publisher GID, so no gap is invented."""
    domain = new_domain()
    sims = [start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                              "wait_for_command": "false",
                                              "publish_clock": str(i == 0).lower()},
                  domain, tmp_path / f"sim{i}.log", ("-r", f"__ns:=/robot{i + 1}"))
            for i in range(2)]
    clash = [start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                               "wait_for_command": "false",
                                               "publish_clock": "false"},
                   domain, tmp_path / f"clash{i}.log", ("-r", "__ns:=/same"))
             for i in range(2)]
    rec = start("snake_glider_sim", "record", {"output": str(tmp_path / "same")}, domain,
                tmp_path / "rec.log", ("-r", "__ns:=/same"))
    mon = Monitor(domain)
    try:
        def clock_publishers():
            return len(mon.node.get_publishers_info_by_topic("/clock"))

        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and \
                len(mon.node.get_publishers_info_by_topic("/same/state")) < 2:
            time.sleep(0.2)
        # Then until a reader like the recorder has had ~3 s of both (a fixed sleep was too
        # short once discovery got quicker: the sims had only just started), counted from
        # when the recorder is recording (its start-up can be the slowest on a loaded machine).
        assert _wait_for(tmp_path / "rec.log", "recording", 60), (tmp_path / "rec.log").read_text()
        from snake_glider_msgs.msg import ChainState

        seen = []
        mon.node.create_subscription(ChainState, "/same/state", seen.append, 1000)
        assert spin_until_count(mon, seen, 600, 90), len(seen)
        assert clock_publishers() == 1
        assert len(mon.node.get_publishers_info_by_topic("/robot1/state")) == 1
        assert len(mon.node.get_publishers_info_by_topic("/same/state")) == 2
    finally:
        mon.close()
        assert stop(rec) == 0
        for p in sims + clash:
            stop(p)
    from mcap.reader import make_reader

    with open(bag_mcap(tmp_path / "same"), "rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}["snake_glider_run"]
        n_states = sum(1 for _, c, _ in reader.iter_messages(topics=["/same/state"]))
    assert n_states > 200  # both sims, ~100 Hz each, for a few seconds
    assert meta["dropped_states"] == "0"


def test_recorder_never_overwrites_and_default_names_never_collide(tmp_path):
    domain = new_domain()
    existing = tmp_path / "taken"
    existing.mkdir()
    (existing / "precious.txt").write_text("keep me")
    r = start("snake_glider_sim", "record", {"output": str(existing)}, domain,
              tmp_path / "taken.log")
    assert r.wait(timeout=60) == 2
    log = (tmp_path / "taken.log").read_text()
    assert "exists" in log and "overwrite" in log and "Traceback" not in log
    # overwrite:=true replaces a bag folder, never a folder with other files in it: not a
    # directory named like an MCAP, not another tool's .mcap, not an empty folder.
    r = start("snake_glider_sim", "record", {"output": str(existing), "overwrite": "true"},
              domain, tmp_path / "taken2.log")
    assert r.wait(timeout=60) == 2 and (existing / "precious.txt").read_text() == "keep me"
    for name, make in (("dirlike", lambda p: (p / "dirlike_0.mcap").mkdir()),
                       ("othertool", lambda p: (p / "other_tool.mcap").write_bytes(b"data")),
                       ("empty", lambda p: None)):
        folder = tmp_path / name
        folder.mkdir()
        make(folder)
        r = start("snake_glider_sim", "record", {"output": str(folder), "overwrite": "true"},
                  domain, tmp_path / "ow.log")
        assert r.wait(timeout=60) == 2, name
        assert "not a bag folder" in (tmp_path / "ow.log").read_text() and folder.exists()
    # A .mcap name, and places that cannot be written: one line, exit 2.
    for bad in (str(tmp_path / "x.mcap"), "/proc/x", "/dev/full/x"):
        r = start("snake_glider_sim", "record", {"output": bad}, domain, tmp_path / "bad.log")
        assert r.wait(timeout=60) == 2, bad
        log = (tmp_path / "bad.log").read_text()
        assert "error: parameter output" in log and "Traceback" not in log, log
    # Two recorders started together with the default name: two complete bags.
    work = tmp_path / "cwd"
    work.mkdir()
    env = ros_env(domain)
    cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_sim",
           "record"]
    recs = [subprocess.Popen(cmd, cwd=work, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True) for _ in range(2)]
    # (3: both recorders and the watcher below; with 2 the watcher could stand in for a
    # recorder still starting on a loaded machine, whose bag would then miss the run)
    sim = start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                            "wait_for_command": "false",
                                            "min_subscribers": 3}, domain, tmp_path / "sim.log")
    try:
        mon = Monitor(domain)
        assert mon.spin_until(lambda m: stamp(m) > 1.0, 60)
        mon.close()
    finally:
        stop(sim)
        for p in recs:
            p.send_signal(signal.SIGINT)
        errs = [p.communicate(timeout=30)[1] for p in recs]
    assert [p.returncode for p in recs] == [0, 0], errs
    # overwrite:=true of a bag that a running recorder is writing is refused.
    live = tmp_path / "live"
    first = start("snake_glider_sim", "record", {"output": str(live)}, domain,
                  tmp_path / "live1.log")
    try:
        assert _wait_for(tmp_path / "live1.log", "recording", 60)
        second = start("snake_glider_sim", "record", {"output": str(live), "overwrite": "true"},
                       domain, tmp_path / "live2.log")
        assert second.wait(timeout=60) == 2
        assert "being written by a running recorder" in (tmp_path / "live2.log").read_text()
    finally:
        assert stop(first) == 0
    folders = sorted((work / "bags").iterdir())
    assert len(folders) == 2, folders
    from rosbags.rosbag2 import Reader

    for f in folders:
        with Reader(f) as reader:
            assert reader.message_count > 100
