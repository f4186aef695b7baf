"""Message bytes: the serialised ChainState, JointState, Clock, JointCommand and
JointTrajectory the nodes publish (built from templates, no Python message objects per period),
the header of a serialised ChainState read without deserialising, stamps.
"""
from __future__ import annotations

import struct

import numpy as np


def time_to_msg(t_s):
    from builtin_interfaces.msg import Time

    sec = int(np.floor(t_s))
    nanosec = int(round((t_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=sec, nanosec=nanosec)


def msg_to_time(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def state_header(cdr):
    """``(sec, nanosec, status, step)`` of a serialised snake_glider_msgs/ChainState, read
    straight from its CDR bytes (no deserialisation: what a node that only watches the time
    or forwards bytes needs), or None when the bytes cannot be a ChainState.

    Layout after the 4-byte encapsulation header (alignment counted from its end): Header
    (stamp: int32 sec, uint32 nanosec; frame_id: uint32 length + bytes), uint8 status, then
    uint64 step aligned to 8 bytes.
    """
    import struct

    if len(cdr) < 16 or cdr[0] != 0 or cdr[1] not in (0, 1):
        return None
    endian = "<" if cdr[1] == 1 else ">"
    sec, nanosec, length = struct.unpack_from(endian + "iII", cdr, 4)
    pos = 16 + length  # status
    step_at = 4 + ((pos + 1 - 4 + 7) // 8) * 8
    if step_at + 8 > len(cdr):
        return None
    return sec, nanosec, cdr[pos], struct.unpack_from(endian + "Q", cdr, step_at)[0]


def clock_ns(cdr):
    """Nanoseconds of a serialised rosgraph_msgs/Clock (int32 sec, uint32 nanosec after the
    encapsulation header), or None when the bytes cannot be one."""
    if len(cdr) < 12 or cdr[0] != 0 or cdr[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack_from("<iI" if cdr[1] == 1 else ">iI", cdr, 4)
    return sec * 1_000_000_000 + nanosec


def state_from_msg(model, msg):
    """The model's state vector from a snake_glider_msgs/ChainState (raises on mismatch)."""
    from snake_glider_sim.model import ModelInputError

    if msg.n_links != model.n:
        raise ModelInputError(f"state message has n_links={msg.n_links}, controller was "
                              f"built for {model.n}")
    return model.make_state(
        position=(msg.head_position.x, msg.head_position.y, msg.head_position.z),
        euler=msg.euler,
        velocity=(msg.head_velocity.x, msg.head_velocity.y, msg.head_velocity.z),
        omega=(msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z),
        theta=msg.shape_angle, theta_dot=msg.shape_rate)


# ---------------------------------------------------------------------------- serialised states
# The simulator publishes its messages as bytes built here (rclpy's publish of bytes sends
# them as they are): a template per chain (everything that does not change from one period to
# the next: frame id, joint names, array lengths) and, per period, one scatter of the numbers
# into it. The bytes are those rclpy.serialization.serialize_message gives for the same
# message (tested): XCDR1 little-endian (encapsulation 00 01 00 00), each primitive aligned to
# its size counted from the end of the 4-byte encapsulation header.
class _CdrWriter:
    def __init__(self):
        self.b = bytearray(b"\x00\x01\x00\x00")
        self.padding = []  # byte ranges of alignment padding (other writers leave garbage)

    def align(self, k):
        pad = (-(len(self.b) - 4)) % k
        if pad:
            self.padding.append((len(self.b), len(self.b) + pad))
        self.b += bytes(pad)

    def mask(self, *variable):
        """Boolean array over the bytes: True where a message of this template must have the
        template's byte (not padding, not the ``variable`` (start, stop) ranges)."""
        m = np.ones(len(self.b), bool)
        for a, b in self.padding + list(variable):
            m[a:b] = False
        return m

    def put(self, fmt, value):
        import struct

        size = struct.calcsize(fmt)
        self.align(size)
        at = len(self.b)
        self.b += struct.pack("<" + fmt, value)
        return at

    def string(self, s):
        data = s.encode("utf-8")
        self.put("I", len(data) + 1)
        self.b += data + b"\0"

    def f64(self, count, sequence):
        """``count`` float64 slots (a sequence gets its uint32 length first; an empty one has
        no alignment after it); the offset of the first slot."""
        if sequence:
            self.put("I", count)
        if count:
            self.align(8)
        at = len(self.b)
        self.b += bytes(8 * count)
        return at


def stamp_parts(t_s):
    """(sec, nanosec) of a sim time, as time_to_msg."""
    sec = int(np.floor(t_s))
    nanosec = int(round((t_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return sec, nanosec


class StateEncoder:
    """Serialised snake_glider_msgs/ChainState, sensor_msgs/JointState and rosgraph_msgs/Clock
    of a chain of ``n_links`` links from a vector of ``size`` numbers: those of
    :meth:`model.stepper.ChainSimulator.outputs` (layout :func:`model.state.output_layout`)
    followed by the wind velocity (3, ``layout["wind_velocity"]``): no Python message object,
    no per-field loop."""

    FRAME_ID = "world"

    def __init__(self, n_links, joint_names):
        from snake_glider_sim.model.state import output_layout

        # fast.outputs' numbers, then the wind at the stamp (inertial, m/s: the simulator
        # fills it from model.wind, fast.outputs does not).
        self.layout = dict(output_layout(n_links))
        end = self.layout["aero_force"].stop
        self.layout["wind_velocity"] = slice(end, end + 3)
        self.size = end + 3
        nj = n_links - 1
        w = _CdrWriter()
        self._sec = w.put("i", 0)
        self._nsec = w.put("I", 0)
        w.string(self.FRAME_ID)
        self._status = w.put("B", 0)
        self._step = w.put("Q", 0)
        w.put("I", n_links)
        w.put("I", len(joint_names))
        for name in joint_names:
            w.string(name)
        # Every number after the names sits in an 8-byte slot (a sequence's uint32 length and
        # its padding take one slot): the numbers go in as one float64 view of the tail.
        fields = (("head_position", 3, False), ("orientation", 4, False), ("euler", 3, False),
                  ("roll_pitch_yaw", 3, False), ("head_velocity", 3, False),
                  ("angular_velocity", 3, False), ("com_velocity", 3, False),
                  ("shape_angle", nj, True), ("shape_rate", nj, True),
                  ("joint_position", nj, True), ("joint_velocity", nj, True),
                  ("joint_effort", nj, True), ("link_points", 3 * (n_links + 1), True),
                  ("angle_of_attack", n_links, True), ("sweep", n_links, True),
                  ("aero_force", 3 * n_links, True), ("wind_velocity", 3, False))
        slots = []
        tail = None
        for name, count, seq in fields:
            count_here = count // 3 if name in ("link_points", "aero_force") else count
            if seq:
                w.put("I", count_here)
            w.align(8)
            at = len(w.b)
            w.b += bytes(8 * count)
            tail = at if tail is None else tail
            slots.append(np.arange(count) + (at - tail) // 8)
        self._tail = tail
        self._slots = np.concatenate(slots)
        self._template = bytes(w.b)
        # What decode() compares: everything but padding, stamp, status, step and numbers.
        self._mask = w.mask((self._sec, self._nsec + 4), (self._status, self._status + 1),
                            (self._step, self._step + 8))
        self._mask[tail:] = False
        tail_slots = np.zeros((len(w.b) - tail) // 8, bool)
        tail_slots[self._slots] = True
        for k in np.flatnonzero(~tail_slots):  # sequence lengths: the 4 bytes of the count
            self._mask[tail + 8 * k:tail + 8 * k + 4] = True
        self._template_arr = np.frombuffer(self._template, np.uint8)
        # JointState: header, name[], position[], velocity[], effort[].
        j = _CdrWriter()
        self._js_sec = j.put("i", 0)
        self._js_nsec = j.put("I", 0)
        j.string(self.FRAME_ID)
        j.put("I", len(joint_names))
        for name in joint_names:
            j.string(name)
        js_slots = [j.f64(nj, True) for _ in range(3)]
        self._js_template = bytes(j.b)
        self._js_tail = js_slots[0]
        self._js_slots = np.concatenate([np.arange(nj) + (at - js_slots[0]) // 8
                                         for at in js_slots])
        lay = self.layout
        self._js_values = np.r_[np.arange(lay["joint_position"].start, lay["joint_position"].stop),
                                np.arange(lay["joint_velocity"].start, lay["joint_velocity"].stop),
                                np.arange(lay["joint_effort"].start, lay["joint_effort"].stop)]

    def decode(self, raw):
        """(sec, nanosec, status, values) of a serialised ChainState that has exactly this
        template's layout (this n_links, these joint names and frame id, these array lengths),
        else None (decode it the general way). ``values``: a fresh array, layout as encode's."""
        import struct

        if len(raw) != len(self._template):
            return None
        arr = np.frombuffer(raw, np.uint8)
        if not np.array_equal(arr[self._mask], self._template_arr[self._mask]):
            return None
        sec, nsec = struct.unpack_from("<iI", raw, self._sec)
        status = raw[self._status]
        values = np.frombuffer(raw, "<f8", offset=self._tail)[self._slots]
        return sec, nsec, status, values

    def encode(self, t_s, status, step, values):
        """(state bytes, joint_states bytes, clock bytes) for sim time ``t_s`` (s)."""
        import struct

        sec, nsec = stamp_parts(t_s)
        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, self._sec, sec, nsec)
        struct.pack_into("<B", buf, self._status, status)
        struct.pack_into("<Q", buf, self._step, step)
        np.frombuffer(buf, "<f8", offset=self._tail)[self._slots] = values
        js = bytearray(self._js_template)
        struct.pack_into("<iI", js, self._js_sec, sec, nsec)
        np.frombuffer(js, "<f8", offset=self._js_tail)[self._js_slots] = values[self._js_values]
        clock = struct.pack("<4siI", b"\x00\x01\x00\x00", sec, nsec)
        return bytes(buf), bytes(js), clock


#: Sizes of the CDR primitive types (rosidl names), bytes.
_CDR_SIZES = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2,
              "uint16": 2, "wchar": 2, "int32": 4, "uint32": 4, "float": 4, "int64": 8,
              "uint64": 8, "double": 8}


def cdr_layout(msg):
    """(padding ranges, end) of ``msg``'s XCDR1 serialisation, as byte offsets in the
    serialised buffer (its 4-byte encapsulation header included): where alignment leaves
    bytes unwritten and where the last field ends. Walks the message's own rosidl type
    description (SLOT_TYPES), so any message type works; wide strings are not supported."""
    from rosidl_parser import definition as d

    pads = []

    def align(off, k):
        pad = (-(off - 4)) % k
        if pad:
            pads.append((off, off + pad))
        return off + pad

    def walk_type(t, value, off):
        if isinstance(t, d.BasicType):
            size = _CDR_SIZES[t.typename]
            return align(off, size) + size
        if isinstance(t, d.AbstractWString):
            raise ValueError("wide strings are not supported")
        if isinstance(t, d.AbstractString):
            return align(off, 4) + 4 + len(value.encode("utf-8")) + 1
        if isinstance(t, d.NamespacedType):
            return walk(value, off)
        items = list(value)
        if isinstance(t, d.AbstractSequence):
            off = align(off, 4) + 4
        if isinstance(t.value_type, d.BasicType):
            if items:
                size = _CDR_SIZES[t.value_type.typename]
                off = align(off, size) + size * len(items)
            return off
        for item in items:
            off = walk_type(t.value_type, item, off)
        return off

    def walk(m, off):
        for slot, t in zip(m.__slots__, m.SLOT_TYPES):
            off = walk_type(t, getattr(m, slot), off)
        return off

    end = walk(msg, 4)
    return pads, end


def _template_stamp(encoder, raw):
    """(sec, nanosec) of ``raw`` if it is laid out as ``encoder``'s template (its length, and
    its bytes but the stamp, the padding and the values: ``encoder._mask``), else None."""
    if len(raw) != len(encoder._template):
        return None
    if not np.array_equal(np.frombuffer(raw, np.uint8)[encoder._mask],
                          encoder._template_arr[encoder._mask]):
        return None
    return struct.unpack_from("<iI", raw, encoder._sec)


class CommandEncoder:
    """Serialised snake_glider_msgs/JointCommand for fixed joint names and mode: effort mode
    carries ``effort`` (n_j values, the others empty), position mode ``position``,
    ``velocity`` and ``acceleration`` (effort empty). Empty frame id, as a fresh message."""

    def __init__(self, joint_names, position_mode):
        self.position_mode = bool(position_mode)
        nj = len(joint_names)
        w = _CdrWriter()
        self._sec = w.put("i", 0)
        w.put("I", 0)
        w.string("")
        w.put("B", 1 if position_mode else 0)
        w.put("I", nj)
        for name in joint_names:
            w.string(name)
        counts = (0, nj, nj, nj) if position_mode else (nj, 0, 0, 0)
        offsets = [w.f64(c, True) for c in counts]
        self._offsets = [o for o, c in zip(offsets, counts) if c]
        self._nj = nj
        self._template = bytes(w.b)
        self.joint_names = tuple(joint_names)
        # What decode() compares: everything but the stamp, the padding and the values.
        self._mask = w.mask((self._sec, self._sec + 8),
                            *[(at, at + 8 * nj) for at in self._offsets])
        self._template_arr = np.frombuffer(self._template, np.uint8)

    def decode(self, raw):
        """(sec, nanosec, arrays) of a serialised JointCommand laid out exactly as this
        encoder writes it (these joint names in this order, this mode, one value per joint,
        an empty frame id), else None (deserialise it the general way)."""
        stamp = _template_stamp(self, raw)
        if stamp is None:
            return None
        return stamp + ([np.frombuffer(raw, "<f8", count=self._nj, offset=at)
                         for at in self._offsets],)

    def encode(self, sec, nanosec, *arrays):
        """Bytes for a stamp (sec, nanosec) and the value arrays (effort; or position,
        velocity, acceleration), each of n_j float64."""
        import struct

        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, self._sec, sec, nanosec)
        for at, values in zip(self._offsets, arrays):
            np.frombuffer(buf, "<f8", count=self._nj, offset=at)[:] = values
        return bytes(buf)


class TrajectoryEncoder:
    """Serialised trajectory_msgs/JointTrajectory for fixed joint names and point times:
    ``len(times_from_start_s)`` points, each with positions, velocities and accelerations of
    every joint (effort empty), at header.stamp + time_from_start. Empty frame id.

    Written field by field as CommandEncoder is (XCDR1 little-endian), padding zeroed and
    nothing after the last field: rclpy's own serialisation leaves its buffer's leftovers in
    the padding and appends 4 bytes to an 8-byte boundary, which rosbags refuses ("CDR message
    size mismatch") and which would make a lockstep bag's bytes differ from run to run."""

    def __init__(self, joint_names, times_from_start_s):
        nj = len(joint_names)
        w = _CdrWriter()
        self._sec = w.put("i", 0)
        w.put("I", 0)
        w.string("")  # frame_id
        w.put("I", nj)
        for name in joint_names:
            w.string(name)
        w.put("I", len(times_from_start_s))
        self._offsets = []  # (positions, velocities, accelerations) of each point
        for dt in times_from_start_s:
            self._offsets.append([w.f64(nj, True) for _ in range(3)])
            w.f64(0, True)  # effort
            sec, nsec = stamp_parts(float(dt))
            w.put("i", sec)
            w.put("I", nsec)
        self._nj = nj
        self._template = bytes(w.b)
        self._writer = w
        self.joint_names = tuple(joint_names)
        self.times_from_start_s = tuple(float(t) for t in times_from_start_s)
        # What decode() compares: everything but the stamp, the padding and the values (the
        # point times are compared: they are this encoder's).
        self._mask = w.mask((self._sec, self._sec + 8),
                            *[(at, at + 8 * nj) for point in self._offsets for at in point])
        self._template_arr = np.frombuffer(self._template, np.uint8)
        # Where decode finds the values: (3, points, joints) indices of float64s counted from
        # byte 4 (every float64 is 8-aligned from the header's end).
        self._gather = np.array([[(at - 4) // 8 + np.arange(nj) for at in point]
                                 for point in self._offsets], dtype=np.intp).transpose(1, 0, 2)

    def decode(self, raw):
        """(sec, nanosec, values) of a serialised JointTrajectory laid out exactly as this
        encoder writes it (these joint names in this order, these point times, three arrays
        of one value per joint and no effort per point, an empty frame id), else None
        (deserialise it the general way). ``values``: (3, points, joints) float64, the
        positions, velocities and accelerations of each point at ``times_from_start_s``, as
        CommandHold.take_trajectory_values takes them."""
        stamp = _template_stamp(self, raw)
        if stamp is None:
            return None
        floats = np.frombuffer(raw, "<f8", count=(len(raw) - 4) // 8, offset=4)
        return stamp + (floats[self._gather],)

    def encode(self, sec, nanosec, positions, velocities, accelerations):
        """Bytes for a stamp (sec, nanosec) and the points' values, each (points, n_j)."""
        import struct

        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, self._sec, sec, nanosec)
        view = np.frombuffer(buf, "<f8", count=(len(buf) - 4) // 8, offset=4)
        for k, offsets in enumerate(self._offsets):
            for at, values in zip(offsets, (positions[k], velocities[k], accelerations[k])):
                i = (at - 4) // 8  # (every float64 is 8-aligned from the header's end)
                view[i:i + self._nj] = values
        return bytes(buf)
