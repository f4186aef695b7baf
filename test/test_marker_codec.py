"""The markers node's MarkerArray bytes (ros/marker_codec.py, issue #22) are rclpy's own:
the same markers built as visualization_msgs objects and serialised by rclpy (padding
zeroed) give the same bytes, for every kind of marker the node draws, empty and long point
lists, odd string lengths (every alignment), and rclpy reads ours back field for field."""
import numpy as np
import pytest

from snake_glider_sim.ros import marker_codec as mc


def _reference(frame, sec, nsec, specs):
    """The same MarkerArray through rclpy's message classes and serialisation."""
    from rclpy.serialization import serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    from snake_glider_sim.ros.cdr import cdr_layout

    out = MarkerArray()
    for s in specs:
        m = Marker()
        m.header.frame_id = frame
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        m.ns, m.id, m.type, m.action = s["ns"], s["mid"], s["kind"], s["action"]
        m.pose.position.x, m.pose.position.y, m.pose.position.z = map(float, s["position"])
        (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
         m.pose.orientation.w) = map(float, s["orientation"])
        m.scale.x, m.scale.y, m.scale.z = map(float, s["scale"])
        m.color.r, m.color.g, m.color.b, m.color.a = map(float, s["rgba"])
        from geometry_msgs.msg import Point

        m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in s["points"]]
        out.markers.append(m)
    pads, end = cdr_layout(out)
    raw = bytearray(serialize_message(out)[:end])
    for lo, hi in pads:
        raw[lo:hi] = bytes(hi - lo)
    return bytes(raw), out


def _specs(rng, count):
    kinds = (mc.ARROW, mc.CUBE, mc.SPHERE, mc.LINE_STRIP, mc.TRIANGLE_LIST)
    specs = []
    for k in range(count):
        specs.append({
            "ns": "abcdefg"[:k % 8], "mid": int(rng.integers(-5, 1000)),
            "kind": kinds[k % len(kinds)],
            "action": (mc.ADD, mc.DELETE, mc.DELETEALL)[k % 3],
            "position": rng.normal(size=3), "orientation": rng.normal(size=4),
            "scale": rng.uniform(0, 2, size=3), "rgba": rng.uniform(0, 1, size=4),
            "points": rng.normal(size=(int(rng.choice([0, 1, 2, 7, 300])), 3)) * 100})
    return specs


@pytest.mark.parametrize("frame", ["world", "w", "robot_1/world_frame"])
def test_marker_bytes_are_rclpys_bytes(frame):
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    rng = np.random.default_rng(len(frame))
    for count in (0, 1, 2, 9, 16):
        specs = _specs(rng, count)
        sec, nsec = int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))
        w = mc.MarkerArrayBytes(frame, sec, nsec)
        for s in specs:
            w.add(**s)
        ours = w.bytes()
        ref, _ = _reference(frame, sec, nsec, specs)
        assert ours == ref, (frame, count)
        back = deserialize_message(ours, MarkerArray).markers
        assert len(back) == count
        for m, s in zip(back, specs):
            assert (m.ns, m.id, m.type, m.action) == (s["ns"], s["mid"], s["kind"], s["action"])
            assert np.array_equal(np.array([[p.x, p.y, p.z] for p in m.points]).reshape(-1, 3),
                                  s["points"].reshape(-1, 3))
            assert np.allclose([m.color.r, m.color.g, m.color.b, m.color.a], s["rgba"],
                               rtol=1e-7)   # (float32)


def test_a_group_of_markers_is_the_bytes_of_each_added_in_turn():
    """MarkerArrayBytes.add_many (a chain's links and force arrows from one template) gives
    the bytes of add() of each marker in turn: at every start alignment (markers of odd
    lengths before it), frame and namespace lengths, with and without points and the
    default pose, and the template of one layout reused for new numbers and stamps."""
    rng = np.random.default_rng(11)
    cases = 0
    for frame in ("world", "w", "robot_1/world_frame"):
        for before in range(9):
            for ns, kind, count, n_points in (("links", mc.CUBE, 20, None), ("x", mc.ARROW, 3, 2),
                                              ("", mc.CUBE, 1, 0), ("aero_force", mc.ARROW, 2, 5)):
                for _ in range(2):  # (the second time from the cached template)
                    sec, nsec = int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))
                    rgba = tuple(rng.uniform(0, 1, 4))
                    scales, positions = rng.normal(size=(count, 3)), rng.normal(size=(count, 3))
                    quats = rng.normal(size=(count, 4))
                    points = None if n_points is None else rng.normal(size=(count, n_points, 3))
                    one, many = (mc.MarkerArrayBytes(frame, sec, nsec) for _ in range(2))
                    for w in (one, many):
                        for k in range(before):
                            w.add("p" * k, k, mc.SPHERE, points=np.ones((k % 3, 3)))
                    for k in range(count):
                        one.add(ns, k, kind, rgba, scales[k], positions[k], quats[k],
                                None if points is None else points[k])
                    many.add_many(ns, kind, rgba, scales, positions, quats, points)
                    for w in (one, many):
                        w.add("after", 1, mc.SPHERE)
                    assert many.bytes() == one.bytes(), (frame, before, ns)
                    one, many = (mc.MarkerArrayBytes(frame, sec, nsec) for _ in range(2))
                    for k in range(count):
                        one.add(ns, k, kind, rgba, scales[k])
                    many.add_many(ns, kind, rgba, scales)
                    assert many.bytes() == one.bytes()
                    cases += 1
    assert cases == 3 * 9 * 4 * 2
    empty = mc.MarkerArrayBytes("world", 1, 2)
    empty.add_many("links", mc.CUBE, (1.0, 1.0, 1.0, 1.0), np.empty((0, 3)))
    assert empty.count == 0 and empty.bytes() == mc.MarkerArrayBytes("world", 1, 2).bytes()


def test_the_nodes_arrays_are_rclpys_and_hold_the_chain():
    """build_markers of a real state (a 3-link and a 20-link chain, trail, wind, DELETEALL)
    read back by rclpy: every marker the node draws, in the state's frame and stamp."""
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    from snake_glider_sim.model import ChainModel
    from snake_glider_sim.model.stepper import ChainSimulator
    from snake_glider_sim.nodes.markers import build_markers
    from snake_glider_sim.ros.cdr import StateEncoder
    from snake_glider_msgs.msg import ChainState

    for n in (3, 20):
        model = ChainModel(n)
        x0 = model.make_state(velocity=(8.0, 0.0, -3.0))
        sim = ChainSimulator(model, x0)
        enc = StateEncoder(n, model.joint_names)
        values = np.zeros(enc.size)
        assert sim.outputs(x0, np.zeros(n - 1), values)
        values[enc.layout["wind_velocity"]] = (1.0, -2.0, 0.5)
        state = deserialize_message(enc.encode(12.5, 0, 7, values)[0], ChainState)
        trail = [(float(i), 0.5 * i, -i) for i in range(300)]
        arr = deserialize_message(build_markers(state, trail, delete_first=True), MarkerArray)
        kinds = [(m.ns, m.id, m.type, m.action) for m in arr.markers]
        assert kinds[0][3] == mc.DELETEALL
        assert [k for k in kinds if k[0] == "links"] == [
            ("links", i, mc.CUBE, mc.ADD) for i in range(n)]
        by = {(m.ns, m.id): m for m in arr.markers}
        assert len(by[("dorsal", 0)].points) == 6 * n
        assert len(by[("spine", 0)].points) == n + 1
        assert [(p.x, p.y, p.z) for p in by[("trail", 0)].points] == trail
        assert [k for k in kinds if k[0] == "aero_force"] == [
            ("aero_force", i, mc.ARROW, mc.ADD) for i in range(n)]
        wind = by[("wind", 0)]
        tip = np.array([[p.x, p.y, p.z] for p in wind.points])
        assert np.allclose(tip[1] - tip[0], 0.1 * np.array([1.0, -2.0, 0.5]))
        assert all(m.header.frame_id == "world" and m.header.stamp.sec == 12
                   and m.header.stamp.nanosec == 500_000_000 for m in arr.markers)


def test_quaternions_of_many_matrices_are_those_of_each_bit_for_bit():
    """frames.quaternions_from_matrices (the markers node's links in one call) gives
    quaternion_from_matrix's numbers bit for bit: random rotations (every branch of
    Shepperd's method), the half turns about each axis, the identity, non-rotations and a
    NaN (one at a time there)."""
    from scipy.spatial.transform import Rotation

    from snake_glider_sim.model.frames import quaternion_from_matrix, quaternions_from_matrices

    rng = np.random.default_rng(5)
    R = np.concatenate([Rotation.random(4000, random_state=6).as_matrix(),
                        [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]),
                         np.diag([-1.0, -1, 1]), np.zeros((3, 3)), -np.eye(3)],
                        rng.normal(size=(500, 3, 3))])
    one = np.array([quaternion_from_matrix(r) for r in R])
    assert {int(np.argmax(np.abs(q))) for q in one[:4000]} == {0, 1, 2, 3}
    assert np.array_equal(quaternions_from_matrices(R).view(np.uint64), one.view(np.uint64))
    bad = R[:3].copy()
    bad[1, 0, 0] = np.nan
    both = quaternions_from_matrices(bad), np.array([quaternion_from_matrix(r) for r in bad])
    assert np.array_equal(*both, equal_nan=True)
    assert quaternions_from_matrices(np.empty((0, 3, 3))).shape == (0, 4)
    # Every row on the w branch (a chain's links: the one-branch way), and one row not.
    near = Rotation.from_rotvec(rng.normal(scale=0.6, size=(2000, 3))).as_matrix()
    near = near[np.trace(near, axis1=1, axis2=2)
                > np.max(np.diagonal(near, axis1=1, axis2=2), axis=1)]
    assert len(near) > 1000
    for R in (near, np.concatenate([near[:20], [np.diag([1.0, -1, -1])]])):
        one = np.array([quaternion_from_matrix(r) for r in R])
        assert np.array_equal(quaternions_from_matrices(R).view(np.uint64), one.view(np.uint64))


def test_the_simulators_bytes_give_the_markers_of_the_message_and_bad_numbers_go_the_general_way():
    """The markers node reads a state in the simulator's own layout straight from its bytes
    (markers.simulator_state): the same MarkerArray bytes as from the deserialised message;
    a state of that layout with a NaN, a point beyond bag.MAX_POSITION_M or a negative stamp,
    or of another layout (joint names), is left to the general way (None), which checks it."""
    from rclpy.serialization import deserialize_message

    from snake_glider_msgs.msg import ChainState
    from snake_glider_sim.model import ChainModel
    from snake_glider_sim.model.stepper import ChainSimulator
    from snake_glider_sim.nodes import markers
    from snake_glider_sim.ros.bag import MAX_POSITION_M, valid_chain_state
    from snake_glider_sim.ros.cdr import StateEncoder

    for n in (3, 20):
        model = ChainModel(n)
        x0 = model.make_state(velocity=(8.0, 0.0, -3.0), theta=np.linspace(-0.4, 0.5, n - 1))
        sim = ChainSimulator(model, x0)
        enc = StateEncoder(n, model.joint_names)
        values = np.zeros(enc.size)
        assert sim.outputs(x0, np.zeros(n - 1), values)
        trail = np.arange(30.0).reshape(-1, 3)
        for wind in ((1.0, -2.0, 0.5), (0.0, 0.0, 0.0)):
            values[enc.layout["wind_velocity"]] = wind
            raw = enc.encode(12.5, 0, 7, values)[0]
            fast = markers.simulator_state(enc, raw)
            assert fast is not None
            assert markers.markers_bytes(*fast, trail, True, 0.5) == markers.build_markers(
                deserialize_message(raw, ChainState), trail, True, 0.5)
        for field, k, value in (("link_points", 4, np.nan), ("aero_force", 0, np.inf),
                                ("head_velocity", 1, np.nan),
                                ("link_points", 2, 2 * MAX_POSITION_M)):
            bad = values.copy()
            bad[enc.layout[field].start + k] = value
            raw = enc.encode(1.0, 0, 1, bad)[0]
            assert markers.simulator_state(enc, raw) is None, field
        assert markers.simulator_state(enc, enc.encode(-1.0, 0, 1, values)[0]) is None
        other = StateEncoder(n, [f"j{k}" for k in range(1, n)])
        raw = other.encode(1.0, 0, 1, values)[0]
        assert markers.simulator_state(enc, raw) is None
        assert valid_chain_state(deserialize_message(raw, ChainState))  # (drawn the general way)
