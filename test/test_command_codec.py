"""The simulator's fast path for commands (cdr.CommandEncoder.decode, issue #22): the bytes a
controller writes are read back to the numbers put in; rclpy's own serialisation of the same
message is read the same; anything laid out otherwise (other names, order, mode, a frame id,
a wrong count) is left to the general path (None), which refuses or takes it as before."""
import numpy as np

from snake_glider_sim.model import ChainModel
from snake_glider_sim.ros.cdr import CommandEncoder


def _msg(names, mode, values, frame_id=""):
    from snake_glider_msgs.msg import JointCommand

    m = JointCommand()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345
    m.header.frame_id = frame_id
    m.joint_names = list(names)
    m.mode = mode
    if mode == JointCommand.MODE_EFFORT:
        m.effort = list(values[0])
    else:
        m.position, m.velocity, m.acceleration = (list(v) for v in values)
    return m


def test_command_bytes_decode_to_the_numbers_and_rclpy_bytes_do_too():
    from rclpy.serialization import deserialize_message, serialize_message
    from snake_glider_msgs.msg import JointCommand

    rng = np.random.default_rng(4)
    for n in (3, 20):
        names = ChainModel(n).joint_names
        for position in (False, True):
            enc = CommandEncoder(names, position)
            arrays = [rng.normal(size=n - 1) for _ in range(3 if position else 1)]
            sec, nsec, got = enc.decode(enc.encode(12, 345, *arrays))
            assert (sec, nsec) == (12, 345)
            assert all(np.array_equal(a, b) for a, b in zip(got, arrays))
            # the same numbers as rclpy's deserialisation of the same bytes
            msg = deserialize_message(enc.encode(12, 345, *arrays), JointCommand)
            fields = (msg.position, msg.velocity, msg.acceleration) if position else \
                (msg.effort,)
            assert all(np.array_equal(a, b) for a, b in zip(got, fields))
            # rclpy's serialisation of the same message: its layout, but for padding and
            # (serialize_message) spare bytes after the end: an exact length decodes the
            # same; longer goes the general way (None), never to other numbers
            mode = JointCommand.MODE_POSITION if position else JointCommand.MODE_EFFORT
            theirs = serialize_message(_msg(names, mode, arrays))
            mine = enc.encode(12, 345, *arrays)
            assert len(theirs) >= len(mine)
            assert enc.decode(theirs) is None or len(theirs) == len(mine)
            exact = enc.decode(theirs[:len(mine)])
            assert exact is not None and all(np.array_equal(a, b)
                                             for a, b in zip(exact[2], arrays))


def test_other_layouts_go_the_general_way():
    from rclpy.serialization import serialize_message
    from snake_glider_msgs.msg import JointCommand

    names = ChainModel(4).joint_names
    enc = CommandEncoder(names, False)
    v = [np.ones(3)]
    E, P = JointCommand.MODE_EFFORT, JointCommand.MODE_POSITION
    for other in (_msg(list(reversed(names)), E, v),            # another order
                  _msg([n.upper() for n in names], E, v),       # other names (same length)
                  _msg(names, E, v, frame_id="x"),              # a frame id
                  _msg(names, E, [np.ones(2)]),                 # too few values
                  _msg(names, P, [np.ones(3)] * 3)):            # the other mode
        assert enc.decode(serialize_message(other)) is None
    assert enc.decode(b"") is None
    assert enc.decode(bytes(len(enc.encode(0, 0, v[0])))) is None   # zeros: no header


def _trajectory(names, times, values, frame_id="", effort=False):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    m = JointTrajectory()
    m.header.stamp.sec, m.header.stamp.nanosec = 7, 25
    m.header.frame_id = frame_id
    m.joint_names = list(names)
    for k, dt in enumerate(times):
        p = JointTrajectoryPoint()
        p.positions, p.velocities, p.accelerations = (list(v[k]) for v in values)
        if effort:
            p.effort = list(values[0][k])
        p.time_from_start.sec = int(dt)
        p.time_from_start.nanosec = int(round((dt - int(dt)) * 1e9))
        m.points.append(p)
    return m


def test_trajectory_bytes_decode_to_the_points_the_general_path_gives():
    """cdr.TrajectoryEncoder.decode (the simulator's fast path for the kinematic gait's
    trajectories): the controller's bytes and rclpy's serialisation of the same trajectory
    give the points the deserialised message gives; other layouts go the general way."""
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory

    from snake_glider_sim.ros.cdr import TrajectoryEncoder

    rng = np.random.default_rng(5)
    for n, times in ((3, (0.0,)), (20, tuple(0.05 * np.arange(7)))):
        names = ChainModel(n).joint_names
        enc = TrajectoryEncoder(names, times)
        values = [rng.normal(size=(len(times), n - 1)) for _ in range(3)]
        for raw in (enc.encode(7, 25, *values),
                    serialize_message(_trajectory(names, times, values))):
            msg = deserialize_message(raw, JointTrajectory)
            general = [(p.positions, p.velocities, p.accelerations,
                        p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec)
                       for p in msg.points]
            got = enc.decode(raw[:len(enc.encode(7, 25, *values))])
            assert got is not None and got[:2] == (7, 25)
            assert got[2].shape == (3, len(times), n - 1)
            for k, slow in enumerate(general):
                assert all(np.array_equal(got[2][i, k], slow[i]) for i in range(3))
                assert enc.times_from_start_s[k] == slow[3]
        for other in (_trajectory(list(reversed(names)), times, values),
                      _trajectory(names, times, values, frame_id="x"),
                      _trajectory(names, times, values, effort=True),
                      _trajectory(names, tuple(t + 0.01 for t in times), values)):
            assert enc.decode(serialize_message(other)) is None
