"""replay: the committed example recording into Rerun; bad files give a one-line error."""
import os
import subprocess
import sys

import pytest

from kinematics_ref import quaternion_rotation
from ros_helpers import REPO, ros_env

EXAMPLE = os.path.join(REPO, "bags", "example", "lqr_n3_3s")  # a rosbag2 bag folder
EXAMPLE_MCAP = os.path.join(EXAMPLE, "lqr_n3_3s_0.mcap")


def run_replay(*args):
    return subprocess.run([sys.executable, "-m", "snake_glider_sim.ros2_run", "run",
                           "snake_glider_sim", "replay", *args], capture_output=True, text=True,
                          env=ros_env(0), timeout=300, cwd=REPO)


def entities(rrd):
    import rerun.chunk as rc

    rows = {}
    for chunk in rc.RrdReader(rrd).store().stream():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def test_example_recording_replays(tmp_path):
    out = tmp_path / "example.rrd"
    r = run_replay(EXAMPLE, "--output", str(out))
    assert r.returncode == 0, r.stderr
    n = int(r.stdout.split("replay: ")[1].split()[0])
    assert n >= 301  # 3 s at 100 Hz
    rows = entities(str(out))
    assert rows["/world/chain"] == n and rows["/plots/angles/roll"] == n
    assert rows["/plots/joints/joint_2/angle"] == n


@pytest.mark.parametrize("kind", ["missing", "empty", "not_mcap", "truncated"])
def test_bad_files_give_clear_errors(tmp_path, kind):
    path = tmp_path / "bad.mcap"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "not_mcap":
        path.write_text("hello, this is not a recording\n")
    elif kind == "truncated":
        data = open(EXAMPLE_MCAP, "rb").read()
        path.write_bytes(data[: len(data) // 2])
    r = run_replay(str(path), "--output", str(tmp_path / "out.rrd"))
    assert "Traceback" not in r.stderr, r.stderr
    if kind == "truncated":
        # Partial replay with a warning: the chunks before the cut are readable.
        assert r.returncode == 0, r.stderr
        assert "warning" in r.stderr and "damaged" in r.stderr
    else:
        assert r.returncode == 2
        expected = {"missing": "no such file", "empty": "file is empty",
                    "not_mcap": "not an MCAP file"}[kind]
        assert expected in r.stderr


def test_file_without_chain_states(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2")
        sid = w.register_schema("foo/msg/Bar", "ros2msg", b"int32 x\n")
        cid = w.register_channel("/bar", "cdr", sid)
        w.add_message(cid, 0, b"\x00\x01\x00\x00\x05\x00\x00\x00", 0)
        w.finish()
    r = run_replay(str(path))
    assert r.returncode == 2 and "no snake_glider_msgs/msg/ChainState" in r.stderr


def test_example_bag_folder_and_its_mcap_replay_alike(tmp_path):
    a = run_replay(EXAMPLE, "--output", str(tmp_path / "a.rrd"))
    b = run_replay(EXAMPLE_MCAP, "--output", str(tmp_path / "b.rrd"))
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    assert a.stdout.split("->")[0] == b.stdout.split("->")[0]  # "replay: N states"


def _copy_with(path, state_schema=None, encoding="cdr", mutate=None, topics=("/state",)):
    """A copy of the example with the ChainState channel altered (a hostile recording)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(EXAMPLE_MCAP, "rb") as fin, open(path, "wb") as fout:
        reader = make_reader(fin)
        summary = reader.get_summary()
        w = Writer(fout)
        w.start(profile="ros2")
        schema = next(s for s in summary.schemas.values()
                      if s.name == "snake_glider_msgs/msg/ChainState")
        sid = w.register_schema(schema.name, "ros2msg", state_schema or schema.data)
        cids = [w.register_channel(t, encoding, sid) for t in topics]
        for _, channel, message in reader.iter_messages(topics=["/state"]):
            data = mutate(message.data) if mutate else message.data
            for cid in cids:
                w.add_message(cid, message.log_time, data, message.publish_time)
        w.finish()


def _nan_points(data):
    from rclpy.serialization import deserialize_message, serialize_message
    from snake_glider_msgs.msg import ChainState

    msg = deserialize_message(data, ChainState)
    msg.link_points[1].x = float("nan")
    return serialize_message(msg)


@pytest.mark.parametrize("attack", ["other_type", "json_encoding", "short_arrays",
                                    "garbage_bytes", "nan_points", "two_state_topics"])
def test_hostile_recordings_give_one_line(tmp_path, attack):
    path = str(tmp_path / "bad.mcap")

    def short_arrays(data):
        # n_links (uint32 after header, status, step) claims 7 links; arrays hold 3.
        import struct

        (length,) = struct.unpack_from("<I", data, 12)
        pos = 4 + (((16 + length + 1 - 4) + 7) // 8) * 8 + 8
        return data[:pos] + struct.pack("<I", 7) + data[pos + 4:]

    kwargs = {"other_type": dict(state_schema=b"int32 x\n"),
              "json_encoding": dict(encoding="json"),
              "short_arrays": dict(mutate=short_arrays),
              "garbage_bytes": dict(mutate=lambda d: d[:4] + bytes(len(d) - 4)[:9]),
              "nan_points": dict(mutate=_nan_points),
              "two_state_topics": dict(topics=("/robot1/state", "/robot2/state"))}[attack]
    _copy_with(path, **kwargs)
    r = run_replay(path, "--output", str(tmp_path / "out.rrd"))
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == 2, (r.stdout, r.stderr)
    if attack == "two_state_topics":  # --topic picks one
        ok = run_replay(path, "--topic", "/robot2/state", "--output", str(tmp_path / "2.rrd"))
        assert ok.returncode == 0 and "states" in ok.stdout, ok.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("replay: error:"), r.stderr
    expected = {"other_type": "readable, consistent", "json_encoding": "encoding 'json'",
                "short_arrays": "readable, consistent", "garbage_bytes": "readable, consistent",
                "nan_points": "readable, consistent",
                "two_state_topics": "several state topics"}[attack]
    assert expected in lines[0], lines[0]


def test_metadata_yaml_that_lies_is_not_followed(tmp_path):
    """metadata.yaml naming files outside the folder, twice, or not a list: the folder's own
    .mcap is read, with a warning; nothing outside the folder is touched."""
    import shutil

    for i, paths in enumerate(["['../../etc/passwd']", "['lqr_n3_3s_0.mcap', 'lqr_n3_3s_0.mcap']",
                               "'lqr_n3_3s_0.mcap'", "[*a]"]):
        bag = tmp_path / f"b{i}" / "lqr_n3_3s"
        shutil.copytree(EXAMPLE, bag)
        meta = bag / "metadata.yaml"
        text = meta.read_text()
        start = text.index("relative_file_paths:")
        end = text.index("files:", start)
        meta.write_text(text[:start] + f"relative_file_paths: {paths}\n  " + text[end:])
        r = run_replay(str(bag), "--output", str(tmp_path / f"b{i}.rrd"))
        assert r.returncode == 0 and "Traceback" not in r.stderr, (paths, r.stderr)
        assert r.stdout.split("->")[0] == run_replay(EXAMPLE_MCAP, "--output", str(
            tmp_path / f"ref{i}.rrd")).stdout.split("->")[0], paths  # every state once


# ------------------------------------------------------------------ the robot model (URDF)
def _rrd_columns(rrd, prefix):
    """{entity: [(sim time ns or None, {component: first instance})]} of the entities under
    ``prefix``, read with Rerun's own reader."""
    import rerun.chunk as rc

    out = {}
    for chunk in rc.RrdReader(rrd).store().stream():
        path = str(chunk.entity_path)
        if not path.startswith(prefix):
            continue
        rb = chunk.to_record_batch()
        names = [n for n in rb.schema.names if ":" in n]
        times = (rb.column("sim_time").cast("int64").to_pylist()
                 if "sim_time" in rb.schema.names else [None] * rb.num_rows)
        cols = {n: rb.column(n).to_pylist() for n in names}
        for i, t in enumerate(times):
            row = {n: cols[n][i][0] for n in names if cols[n][i]}
            out.setdefault(path, []).append((t, row))
    return out


def test_replay_draws_the_recorded_urdf_driven_by_the_states(tmp_path):
    """The replay logs the recording's robot_description with Rerun's URDF loader and moves
    it with each state: the boxes are the URDF's (parsed here by yourdfpy), and the link
    frames composed from the logged transforms (quaternions multiplied out here) sit at the
    recorded ChainState's link points (read with mcap_ros2, not the code's reader)."""
    import io

    import numpy as np
    import yourdfpy
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = tmp_path / "example.rrd"
    r = run_replay(EXAMPLE, "--output", str(out))
    assert r.returncode == 0, r.stderr
    assert "robot model" not in r.stderr  # the recording has a usable robot_description
    states, urdf_text = {}, None
    with open(EXAMPLE_MCAP, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(
                topics=["/state", "/robot_description"]):
            if channel.topic == "/state":
                states[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg
            else:
                urdf_text = msg.data
    robot = yourdfpy.URDF.load(io.StringIO(urdf_text), load_meshes=False,
                               build_collision_scene_graph=False)
    cols = _rrd_columns(str(out), "/robot")
    n = next(iter(states.values())).n_links
    for k in range(1, n + 1):
        geometry = [c for e, rows in cols.items() if e.endswith(f"link_{k}/visual_0")
                    for _, c in rows]
        merged = {key: v for c in geometry for key, v in c.items()}
        assert merged["CoordinateFrame:frame"] == f"link_{k}"
        box = robot.link_map[f"link_{k}"].visuals[0].geometry.box.size
        np.testing.assert_allclose(2 * np.array(merged["Boxes3D:half_sizes"]), box, rtol=1e-6)
        origin = robot.link_map[f"link_{k}"].visuals[0].origin[:3, 3]
        np.testing.assert_allclose(merged["InstancePoses3D:translations"], origin, atol=1e-7)
    # the URDF's joints at rest (static, logged by the loader), base_link -> link_1 among them
    static = {(c["Transform3D:parent_frame"], c["Transform3D:child_frame"]): c
              for _, c in cols["/robot/tf_static"]}
    assert static[("base_link", "link_1")]["Transform3D:translation"] == [0.0, 0.0, 0.0]
    base = dict(cols["/robot/tf/base_link"])
    joints = [dict(cols[f"/robot/tf/link_{k}"]) for k in range(2, n + 1)]
    assert set(base) == set(states) and all(set(j) == set(states) for j in joints)
    # Rerun stores float32: |coordinates| <= 40 m in this glide round to <= 40 * 6e-8 =
    # 2.4e-6 m, rotations to ~1e-7 rad over <= 0.7 m of chain: 1e-5 m is 4x that.
    worst = 0.0
    for t, msg in states.items():
        assert base[t]["Transform3D:parent_frame"] == "tf#/world"
        R = quaternion_rotation(base[t]["Transform3D:quaternion"])
        p = np.array(base[t]["Transform3D:translation"], dtype=float)
        points = [p]
        for k, j in enumerate(joints, start=2):
            row = j[t]
            assert (row["Transform3D:parent_frame"], row["Transform3D:child_frame"]) == \
                (f"link_{k - 1}", f"link_{k}")
            p = p + R @ np.array(row["Transform3D:translation"], dtype=float)
            R = R @ quaternion_rotation(row["Transform3D:quaternion"])
            points.append(p)
        expected = np.array([[q.x, q.y, q.z] for q in msg.link_points[:n]])
        worst = max(worst, float(np.abs(np.array(points) - expected).max()))
    assert worst < 1e-5, worst


def test_robot_model_without_a_usable_description_draws_the_models_urdf():
    """A recording without robot_description (made before it existed, or of the states
    only) gets the model library's URDF; one with a robot_description that is not a URDF of
    the state's joints gets it too, with a warning naming why; a state the library has no
    model for gets no robot model, with a warning."""
    from snake_glider_sim.ros import rerun_log
    from snake_glider_sim.ros.bag import read_states

    states, _, _ = read_states(EXAMPLE)
    warnings = []
    assert rerun_log.robot_model([], states[0], warnings).joint_names == ("joint_1", "joint_2")
    assert warnings == []  # a recording of the states only: nothing to warn about
    for descriptions, why in ((["<robot name='x'><link name='a'/></robot>"],
                               "no revolute joint joint_1"),
                              (["<not a urdf"], "not a URDF"),
                              (["\x00" * 100], "not a URDF")):
        warnings = []
        model = rerun_log.robot_model(descriptions, states[0], warnings)
        assert model is not None and model.joint_names == ("joint_1", "joint_2")
        assert len(warnings) == 1 and why in warnings[0] and "n = 3" in warnings[0], warnings
    bad = states[0]
    bad.n_links = 1
    warnings = []
    assert rerun_log.robot_model([], bad, warnings) is None
    assert len(warnings) == 1 and warnings[0].startswith("robot model not drawn: ")
