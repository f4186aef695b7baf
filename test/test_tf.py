"""The chain as a robot that ROS tools recognise (issue #19, item 1): TF frames, a URDF
robot description and odometry, by REP 103/105 (frames: model/robot_description.py).

Checked with independent tools: yourdfpy parses the URDF and composes its kinematics;
rosbags' own Kilted type store gives the distribution's type hashes and decodes the bag;
Foxglove's parsers decode TFMessage and Odometry; the frames composed here from the recorded
TF (quaternions multiplied out in this file) and from URDF + joint_states are the
ChainState's link points. Over real processes: a lockstep glide (sim, lqr, recorder), and two
robots in namespaces on one domain.
"""
import io
import time
from pathlib import Path

import numpy as np
import pytest

from kinematics_ref import quaternion_rotation
from ros_helpers import Monitor, bag_mcap, executor, foxglove_decode, new_domain, start, stop


def _urdf(text):
    import yourdfpy

    return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=False,
                              build_collision_scene_graph=False)


# ------------------------------------------------------------------ library (no ROS)
@pytest.mark.parametrize("n", [2, 3, 7, 20])
def test_urdf_parses_and_its_kinematics_are_the_chains(n):
    from snake_glider_sim.model import ChainModel
    from snake_glider_sim.model import robot_description as rd

    model = ChainModel(n)
    robot = _urdf(rd.urdf(model, "r7/"))
    assert robot.base_link == "r7/base_link"
    assert list(robot.actuated_joint_names) == list(model.joint_names)
    assert set(robot.link_map) == {"r7/base_link"} | {f"r7/link_{k}" for k in range(1, n + 1)}
    masses = [robot.link_map[f"r7/link_{k}"].inertial.mass for k in range(1, n + 1)]
    assert sum(masses) == pytest.approx(model.params.total_mass, rel=1e-12)
    inertia = robot.link_map["r7/link_1"].inertial.inertia
    assert np.diag(inertia) == pytest.approx(model.link_inertia, rel=1e-12)
    rng = np.random.default_rng(n)
    fp = model.fixed_point().state
    for _ in range(5):
        x = fp.copy()
        s = model.slices
        x[s["euler"]] = rng.uniform(-1.0, 1.0, 3)
        x[s["position"]] = rng.normal(size=3)
        x[s["theta"]] = rng.uniform(-2.0, 2.0, n - 1)
        q = model.joint_positions(x[s["theta"]])
        robot.update_cfg(dict(zip(model.joint_names, q)))
        tel = model.telemetry(x, still_air=True)
        R, head = quaternion_rotation(tel.quaternion), x[s["position"]]
        points = []
        for k in range(1, n + 1):
            T = robot.get_transform(f"r7/link_{k}", "r7/base_link")
            points.append(head + R @ T[:3, 3])
        T = robot.get_transform(f"r7/link_{n}", "r7/base_link")
        points.append(head + R @ (T[:3, :3] @ [-model.link_length, 0, 0] + T[:3, 3]))
        np.testing.assert_allclose(points, model.link_points(x), rtol=0, atol=1e-12)


def test_tf2_msgs_built_here_has_the_distributions_type_hashes():
    """tf2_msgs is not among the PyPI wheels; the copy built into the venv must be the
    distribution's type (a bag of ours then matches a ROS install's tf2_msgs)."""
    from rosbags.typesys import Stores, get_typestore

    from snake_glider_sim.ros.bag_schema import type_hash

    store = get_typestore(Stores.ROS2_KILTED)
    for name in ("tf2_msgs/msg/TFMessage", "tf2_msgs/msg/TF2Error", "nav_msgs/msg/Odometry",
                 "std_msgs/msg/String"):
        assert type_hash(name) == store.hash_rihs01(name), name


def test_cdr_layout_finds_the_padding_and_the_end_of_rclpys_bytes():
    """cdr.cdr_layout (which zeroes the padding of the /tf and /odom templates, so that a
    lockstep bag's bytes repeat): for messages of several shapes, bytes it calls padding
    change nothing when overwritten (rclpy and rosbags decode the same message), and the
    bytes up to its end decode (rosbags allows at most 3 after it)."""
    from geometry_msgs.msg import TransformStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.typesys import Stores, get_typestore
    from tf2_msgs.msg import TFMessage
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from snake_glider_sim.ros.cdr import cdr_layout

    store = get_typestore(Stores.ROS2_KILTED)
    tf = TFMessage(transforms=[TransformStamped(child_frame_id="r1/link_2"),
                               TransformStamped(child_frame_id="ab")])
    tf.transforms[0].header.frame_id = "world"
    tf.transforms[1].transform.rotation.w = 0.5
    odom = Odometry(child_frame_id="base")
    odom.pose.covariance[7] = 3.0
    traj = JointTrajectory(joint_names=["a", "bc"], points=[
        JointTrajectoryPoint(positions=[1.0, 2.0], velocities=[], accelerations=[3.0, 4.0])])
    diag = DiagnosticArray(status=[DiagnosticStatus(level=b"\x01", name="x", values=[
        KeyValue(key="k", value="vvv")])])
    for msg, name in ((tf, "tf2_msgs/msg/TFMessage"), (odom, "nav_msgs/msg/Odometry"),
                      (traj, "trajectory_msgs/msg/JointTrajectory"),
                      (diag, "diagnostic_msgs/msg/DiagnosticArray")):
        raw = serialize_message(msg)
        pads, end = cdr_layout(msg)
        assert end <= len(raw) and pads
        for fill in (0x00, 0xFF):
            b = bytearray(raw[:end])
            for lo, hi in pads:
                b[lo:hi] = bytes([fill]) * (hi - lo)
            assert deserialize_message(bytes(b), type(msg)) == msg, name
            store.deserialize_cdr(bytes(b), name)  # (raises on a size mismatch)
        # four bytes short of the end is not a message any more (the end is the end)
        with pytest.raises(Exception):
            store.deserialize_cdr(raw[:end - 4], name)


# ------------------------------------------------------------------ over real processes
@pytest.fixture(scope="module")
def glide(tmp_path_factory):
    from snake_glider_sim.ros.glide_run import run_glide

    folder = str(tmp_path_factory.mktemp("tf") / "glide")
    s = run_glide("lqr", 4, 2.0, 20.0, 25.0, output=folder, rrd=False, domain_id=new_domain(),
                  quiet=True)
    assert all(code == 0 for code in s["exit_codes"].values()), s["exit_codes"]
    return Path(folder)


def _read(folder):
    """Every message of the bag by topic, decoded by rosbags (its own Kilted type store)."""
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([folder]) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@pytest.mark.ros
def test_recorded_tf_and_odometry_are_the_chain(glide):
    from snake_glider_sim.model import ChainModel

    msgs = _read(glide)
    states = msgs["/state"]
    n = states[0].n_links
    L = ChainModel(n).link_length
    tf = {_ns(m.transforms[0].header.stamp): m for m in msgs["/tf"]}
    odom = {_ns(m.header.stamp): m for m in msgs["/odom"]}
    joints = {_ns(m.header.stamp): m for m in msgs["/joint_states"]}
    assert len(msgs["/tf"]) == len(states) == len(msgs["/odom"])
    assert set(tf) == {_ns(m.header.stamp) for m in states} == set(odom)
    [static] = msgs["/tf_static"]
    [fixed] = static.transforms
    assert (fixed.header.frame_id, fixed.child_frame_id) == ("base_link", "link_1")
    assert (fixed.transform.translation.x, fixed.transform.rotation.w) == (0.0, 1.0)
    [description] = msgs["/robot_description"]
    robot = _urdf(description.data)
    for state in states[::7]:
        t = _ns(state.header.stamp)
        points = np.array([[p.x, p.y, p.z] for p in state.link_points])
        # TF composed here: world -> base_link (-> link_1, identity) -> joint transforms.
        msg = tf[t]
        names = [(ts.header.frame_id, ts.child_frame_id) for ts in msg.transforms]
        assert names == [("world", "base_link")] + [(f"link_{k}", f"link_{k + 1}")
                                                   for k in range(1, n)]
        R, p = np.eye(3), np.zeros(3)
        composed = []
        for ts in msg.transforms:
            tr, rot = ts.transform.translation, ts.transform.rotation
            p = p + R @ [tr.x, tr.y, tr.z]
            R = R @ quaternion_rotation([rot.x, rot.y, rot.z, rot.w])
            composed.append(p)
        composed.append(p + R @ [-L, 0.0, 0.0])
        np.testing.assert_allclose(composed, points, rtol=0, atol=1e-12)
        # URDF + joint_states, placed by the odometry's pose.
        js = joints[t]
        robot.update_cfg(dict(zip(js.name, js.position)))
        pose = odom[t].pose.pose
        R0 = quaternion_rotation([pose.orientation.x, pose.orientation.y, pose.orientation.z,
                        pose.orientation.w])
        p0 = np.array([pose.position.x, pose.position.y, pose.position.z])
        from_urdf = [p0 + R0 @ robot.get_transform(f"link_{k}", "base_link")[:3, 3]
                     for k in range(1, n + 1)]
        np.testing.assert_allclose(from_urdf, points[:-1], rtol=0, atol=1e-12)
        # Odometry: the state's pose in world, its twist in base_link (the body frame).
        o = odom[t]
        assert (o.header.frame_id, o.child_frame_id) == ("world", "base_link")
        assert (p0 == [state.head_position.x, state.head_position.y,
                       state.head_position.z]).all()
        tw = o.twist.twist
        assert [tw.linear.x, tw.linear.y, tw.linear.z] == [
            state.head_velocity.x, state.head_velocity.y, state.head_velocity.z]
        assert [tw.angular.x, tw.angular.y, tw.angular.z] == [
            state.angular_velocity.x, state.angular_velocity.y, state.angular_velocity.z]


@pytest.mark.ros
def test_foxglove_parsers_decode_tf_and_odometry(glide):
    out = foxglove_decode(bag_mcap(glide))
    assert out["errors"] == []
    first = _read(glide)
    sample = out["sample"]
    assert out["counts"]["/tf"] == len(first["/tf"]) and out["counts"]["/tf_static"] == 1
    tf0 = sample["/tf"]["transforms"][0]
    assert (tf0["header"]["frame_id"], tf0["child_frame_id"]) == ("world", "base_link")
    assert tf0["transform"]["translation"]["z"] == first["/tf"][0].transforms[0].transform \
        .translation.z
    assert sample["/odom"]["pose"]["pose"]["orientation"]["w"] == \
        first["/odom"][0].pose.pose.orientation.w
    assert sample["/robot_description"]["data"].startswith("<?xml")


@pytest.mark.ros
def test_two_robots_keep_their_frames_apart_and_a_reset_redescribes(tmp_path):
    """Two sims in /r1 and /r2 on one domain: their frames are r1/... and r2/... (world
    shared), each robot_description names its own; a reset of r1 to 5 links republishes its
    URDF (topic and parameter) and /tf then carries 5 links; the parameter refuses outsiders."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    domain = new_domain()
    sims = [start("snake_glider_sim", "sim", {"initial_condition": "fixed_point",
                                              "wait_for_command": "false", "rate_hz": 20.0,
                                              "publish_clock": str(i == 0).lower()},
                  domain, tmp_path / f"sim{i}.log", ("-r", f"__ns:=/r{i + 1}"))
            for i in range(2)]
    mon = Monitor(domain)
    # (depth 10, as tf2's static listener keeps many: two sims latch /tf_static, and with
    # depth 1 the reader keeps only the newer of the two if both come before it is taken;
    # fresh-clone CI saw that)
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    frames, static, descriptions = {}, [], {"r1": [], "r2": []}

    def on_tf(msg):
        for ts in msg.transforms:
            frames[ts.child_frame_id] = ts.header.frame_id

    node = mon.node
    node.create_subscription(TFMessage, "/tf", on_tf, 100)
    node.create_subscription(TFMessage, "/tf_static", static.append, latched)
    for r in descriptions:
        node.create_subscription(String, f"/{r}/robot_description", descriptions[r].append,
                                 latched)
    ex = executor(mon)

    def spin_until(done, timeout):
        t0 = time.monotonic()
        while not done() and time.monotonic() - t0 < timeout:
            ex.spin_once(timeout_sec=0.05)
        return done()

    try:
        expect = {f"r{i}/link_{k + 1}": f"r{i}/link_{k}" for i in (1, 2) for k in (1, 2)}
        expect.update({"r1/base_link": "world", "r2/base_link": "world"})
        assert spin_until(lambda: expect.items() <= frames.items() and len(static) >= 2
                          and all(descriptions.values()), 120), (frames, static)
        assert {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id)
                for m in static} == {("r1/base_link", "r1/link_1"),
                                     ("r2/base_link", "r2/link_1")}
        for r in ("r1", "r2"):
            robot = _urdf(descriptions[r][-1].data)
            assert robot.base_link == f"{r}/base_link" and len(robot.link_map) == 4
        # A reset of r1 to 5 links: a new description, new frames; r2 untouched.
        from rcl_interfaces.srv import GetParameters, SetParameters
        from rclpy.parameter import Parameter
        from snake_glider_msgs.srv import Reset

        client = node.create_client(Reset, "/r1/reset")
        assert client.wait_for_service(timeout_sec=60)
        future = client.call_async(Reset.Request(n_links=5))
        assert spin_until(future.done, 60) and future.result().success
        assert spin_until(lambda: len(descriptions["r1"]) >= 2 and "r1/link_5" in frames, 60)
        assert len(_urdf(descriptions["r1"][-1].data).link_map) == 6
        assert len(descriptions["r2"]) == 1
        get = node.create_client(GetParameters, "/r1/sim/get_parameters")
        assert get.wait_for_service(timeout_sec=60)
        future = get.call_async(GetParameters.Request(names=["robot_description"]))
        assert spin_until(future.done, 60)
        assert future.result().values[0].string_value == descriptions["r1"][-1].data
        put = node.create_client(SetParameters, "/r1/sim/set_parameters")
        assert put.wait_for_service(timeout_sec=60)
        future = put.call_async(SetParameters.Request(parameters=[
            Parameter("robot_description", value="<robot/>").to_parameter_msg()]))
        assert spin_until(future.done, 60)
        [result] = future.result().results
        assert not result.successful and "reset service" in result.reason
    finally:
        ex.remove_node(node)
        mon.close()
        codes = [stop(p) for p in sims]
    assert codes == [0, 0]
