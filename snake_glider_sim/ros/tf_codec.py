"""Message bytes of ROS's robot conventions: TF, odometry and the static transform of a chain
(model.robot_description), from rclpy's own serialisation with the numbers scattered in."""
from __future__ import annotations

import numpy as np

from .cdr import cdr_layout, stamp_parts, time_to_msg


class _SentinelTemplate:
    """The serialised bytes of one message, from rclpy's own serialize_message, with the
    offsets of chosen float64 fields and header stamps found by sentinel values: per period
    only numbers are scattered in (the strings, sequence lengths and constants stay those
    rclpy wrote, so the bytes are rclpy's by construction)."""

    def __init__(self, msg, doubles, stamps):
        """``doubles``: (object, field) pairs of float64 fields, or (object, field, index)
        of float64 sequence elements, ``stamps``: builtin Time objects, all inside ``msg``;
        each gets a sentinel, then the message is serialised."""
        import struct

        from rclpy.serialization import serialize_message

        sentinels = [1.0e300 * (1.0 + (k + 1) * 2.0 ** -30) for k in range(len(doubles))]
        for value, slot in zip(sentinels, doubles):
            if len(slot) == 2:
                setattr(slot[0], slot[1], value)
            else:
                getattr(slot[0], slot[1])[slot[2]] = value
        for k, stamp in enumerate(stamps):
            stamp.sec, stamp.nanosec = 0x3A5C0000 + 2 * k, 0x3A5C0001 + 2 * k
        # rclpy's bytes with its padding zeroed and nothing after the last field: rclpy
        # leaves its buffer's leftovers in the padding (a bag's bytes would differ from run
        # to run) and may append bytes after the end (rosbags refuses more than 3)
        pads, end = cdr_layout(msg)
        raw = bytearray(serialize_message(msg)[:end])
        for lo, hi in pads:
            raw[lo:hi] = bytes(hi - lo)
        self.template = bytes(raw)
        self._f64 = np.array([self._find(struct.pack("<d", v)) for v in sentinels], np.int64)
        self._sec = np.array([self._find(struct.pack("<i", t.sec)) for t in stamps], np.int64)
        self._nsec = np.array([self._find(struct.pack("<I", t.nanosec)) for t in stamps],
                              np.int64)
        # XCDR1 aligns each primitive to its size counted from the end of the 4-byte header.
        assert np.all((self._f64 - 4) % 8 == 0) and np.all((self._sec - 4) % 4 == 0)
        self._f64 = (self._f64 - 4) // 8
        self._sec, self._nsec = (self._sec - 4) // 4, (self._nsec - 4) // 4

    def _find(self, pattern):
        at = self.template.find(pattern)
        if at < 0 or self.template.find(pattern, at + 1) >= 0:
            raise RuntimeError("a sentinel value is not unique in the serialised template")
        return at

    def encode(self, sec, nsec, doubles):
        buf = bytearray(self.template)
        np.frombuffer(buf, "<f8", offset=4, count=(len(buf) - 4) // 8)[self._f64] = doubles
        words = np.frombuffer(buf, "<u4", offset=4, count=(len(buf) - 4) // 4)
        words[self._sec] = np.uint32(sec & 0xFFFFFFFF)
        words[self._nsec] = nsec
        return bytes(buf)


class RobotEncoder:
    """Serialised tf2_msgs/TFMessage and nav_msgs/Odometry of a chain, per period, from the
    numbers of a :class:`StateEncoder` (frames of :mod:`snake_glider_sim.model.
    robot_description`): ``/tf`` holds ``world -> base_link`` (the head's position and the
    body's orientation) and one transform per joint (``link_k -> link_{k+1}``: a rotation
    about z by the joint angle at the joint's fixed origin); the odometry is the body's pose in
    ``world`` and its twist in ``base_link`` (REP 105: the child frame), with zero covariance
    (the simulator's exact state)."""

    def __init__(self, model, layout, frame_prefix=""):
        from geometry_msgs.msg import TransformStamped
        from nav_msgs.msg import Odometry
        from tf2_msgs.msg import TFMessage

        from snake_glider_sim.model import robot_description as rd

        names = rd.link_names(model.n)
        base = frame_prefix + rd.BASE_FRAME
        offset = rd.joint_translation(model)
        tf = TFMessage()
        doubles, stamps = [], []
        for k in range(model.n):  # world -> base_link, then the n-1 joints
            ts = TransformStamped()
            if k == 0:
                ts.header.frame_id, ts.child_frame_id = rd.WORLD_FRAME, base
                tr, rot = ts.transform.translation, ts.transform.rotation
                doubles += [(tr, "x"), (tr, "y"), (tr, "z"),
                            (rot, "x"), (rot, "y"), (rot, "z"), (rot, "w")]
            else:
                ts.header.frame_id = frame_prefix + names[k - 1]
                ts.child_frame_id = frame_prefix + names[k]
                ts.transform.translation.x, ts.transform.translation.y, \
                    ts.transform.translation.z = (float(v) for v in offset)
                doubles += [(ts.transform.rotation, "z"), (ts.transform.rotation, "w")]
            stamps.append(ts.header.stamp)
            tf.transforms.append(ts)
        self.tf = _SentinelTemplate(tf, doubles, stamps)
        odom = Odometry()
        odom.header.frame_id, odom.child_frame_id = rd.WORLD_FRAME, base
        pos, ori = odom.pose.pose.position, odom.pose.pose.orientation
        lin, ang = odom.twist.twist.linear, odom.twist.twist.angular
        self.odom = _SentinelTemplate(
            odom, [(v, a) for v in (pos,) for a in "xyz"] + [(ori, a) for a in "xyzw"]
            + [(v, a) for v in (lin, ang) for a in "xyz"], [odom.header.stamp])
        self._pose = np.r_[np.arange(layout["head_position"].start,
                                     layout["head_position"].stop),
                           np.arange(layout["orientation"].start, layout["orientation"].stop)]
        self._twist = np.r_[np.arange(layout["head_velocity"].start,
                                      layout["head_velocity"].stop),
                            np.arange(layout["angular_velocity"].start,
                                      layout["angular_velocity"].stop)]
        self._odom_values = np.r_[self._pose, self._twist]
        self._q = layout["joint_position"]
        self._tf_doubles = np.empty(7 + 2 * (model.n - 1))

    def encode(self, t_s, values):
        """(tf bytes, odometry bytes) at sim time ``t_s`` (s) for the StateEncoder numbers
        ``values``."""
        sec, nsec = stamp_parts(t_s)
        d = self._tf_doubles
        d[:7] = values[self._pose]
        half = 0.5 * values[self._q]
        d[7::2] = np.sin(half)  # (quaternion z, w of a rotation about z: robot_description)
        d[8::2] = np.cos(half)
        return (self.tf.encode(sec, nsec, d),
                self.odom.encode(sec, nsec, values[self._odom_values]))


def static_transforms_msg(t_s, frame_prefix=""):
    """tf2_msgs/TFMessage of the chain's fixed joint (``base_link -> link_1``, identity)."""
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from snake_glider_sim.model import robot_description as rd

    ts = TransformStamped()
    ts.header.stamp = time_to_msg(t_s)
    ts.header.frame_id = frame_prefix + rd.BASE_FRAME
    ts.child_frame_id = frame_prefix + rd.link_names(1)[0]
    ts.transform.rotation.w = 1.0
    return TFMessage(transforms=[ts])
