"""Serialised visualization_msgs/MarkerArray built from NumPy arrays, no message objects.

The markers node publishes about 30 arrays per sim second; through rclpy's message classes
an array of the 3-link chain (trail of 300 points) cost ~0.8 ms to build and serialise, which
next to a lockstep simulator on two cores was a quarter of a period. Here each marker is a
few ``struct.pack`` calls and its points one ``ndarray.tobytes``.

Layout (XCDR1 little-endian, as :mod:`.cdr`: encapsulation 00 01 00 00, each primitive
aligned to its size counted from the end of that header, padding zero) of Marker in ROS 2
Kilted: header, ns, id, type, action, pose, scale, color, lifetime, frame_locked, points,
colors, texture_resource, texture (sensor_msgs/CompressedImage), uv_coordinates, text,
mesh_resource, mesh_file (MeshFile), mesh_use_embedded_materials. The bytes equal rclpy's
``serialize_message`` of the same MarkerArray with its padding zeroed
(test_marker_codec.py).
"""
from __future__ import annotations

import struct

import numpy as np

#: Marker types and actions used here (visualization_msgs/Marker constants).
ARROW, CUBE, SPHERE, LINE_STRIP, TRIANGLE_LIST = 0, 1, 2, 4, 11
ADD, DELETE, DELETEALL = 0, 2, 3

_IDS = struct.Struct("<iii")
_POSE_SCALE_COLOR = struct.Struct("<10d4f")
_STAMP = struct.Struct("<iI")


def _string(text):
    data = text.encode("utf-8")
    return struct.pack("<I", len(data) + 1) + data + b"\0"


def _pad(offset, k):
    """Zero bytes that align ``offset`` (from the start of the buffer) to ``k``."""
    return bytes((-(offset - 4)) % k)


def _tail():
    """The bytes from ``colors`` to the end of a Marker when ``colors`` starts 4-aligned:
    every field there is empty or zero, so they are constant."""
    b = bytearray(4)   # (stands for a 4-aligned start)
    b += struct.pack("<I", 0)              # colors: empty
    b += _string("")                       # texture_resource
    for piece in (_STAMP.pack(0, 0), _string(""), _string(""), struct.pack("<I", 0),
                  struct.pack("<I", 0)):   # texture: stamp, frame_id, format, data; uv
        b += _pad(len(b), 4) + piece
    for piece in (_string(""), _string(""), _string(""), struct.pack("<I", 0)):
        b += _pad(len(b), 4) + piece       # text, mesh_resource, mesh_file (filename, data)
    b += b"\0"                             # mesh_use_embedded_materials
    return bytes(b[4:])


_TAIL = _tail()


class MarkerArrayBytes:
    """One MarkerArray: :meth:`add` markers in order, then :meth:`bytes`.

    Parameters
    ----------
    frame_id : str
        Every marker's header frame.
    sec, nanosec : int
        Every marker's header stamp.
    """

    def __init__(self, frame_id, sec, nanosec):
        self.frame_id, self.sec, self.nanosec = frame_id, int(sec), int(nanosec)
        self._header_head = _STAMP.pack(self.sec, self.nanosec) + _string(frame_id)
        self._b = bytearray(b"\x00\x01\x00\x00\x00\x00\x00\x00")  # (count at 4, patched)
        self.count = 0
        self._heads = {}  # ns -> header, ns and their padding (for a 4-aligned start)

    def _head(self, ns):
        head = self._heads.get(ns)
        if head is None:
            # (a marker starts 4-aligned: the padding inside depends only on the lengths)
            head = bytearray(self._header_head)
            head += _pad(len(head) + 4, 4) + _string(ns)
            head += _pad(len(head) + 4, 4)
            head = self._heads[ns] = bytes(head)
        return head

    def add(self, ns, mid, kind, rgba=(0.0, 0.0, 0.0, 0.0), scale=(1.0, 1.0, 1.0),
            position=(0.0, 0.0, 0.0), orientation=(0.0, 0.0, 0.0, 1.0), points=None,
            action=ADD):
        """Append one marker.

        Parameters
        ----------
        ns : str
        mid : int
            Marker id.
        kind : int
            Marker type (ARROW, CUBE, ...).
        rgba : 4 floats, 0..1
        scale : 3 floats, m
        position : 3 floats, m
        orientation : 4 floats
            Quaternion x, y, z, w.
        points : (k, 3) array_like, optional
            The marker's points, m.
        action : int
            ADD, DELETE or DELETEALL.
        """
        b = self._b
        b += bytes((4 - len(b)) % 4)  # (offsets count from the end of the 4-byte header)
        b += self._head(ns)
        b += _IDS.pack(int(mid), int(kind), int(action))
        b += bytes((4 - len(b)) % 8)
        b += _POSE_SCALE_COLOR.pack(*position, *orientation, *scale, *rgba)
        b += bytes(9)   # lifetime (int32 sec, uint32 nanosec), frame_locked (false)
        b += bytes((4 - len(b)) % 4)
        if points is None:
            b += b"\0\0\0\0"
        else:
            pts = np.ascontiguousarray(points, dtype="<f8")
            b += struct.pack("<I", pts.shape[0])
            if pts.shape[0]:
                b += bytes((4 - len(b)) % 8) + pts.tobytes()
        b += _TAIL
        self.count += 1

    def add_many(self, ns, kind, rgba, scales, positions=None, orientations=None,
                 points=None):
        """Append ``len(scales)`` markers of one namespace, type and colour, ids 0, 1, ...,
        action ADD: the bytes of :meth:`add` of each in turn (test_marker_codec.py), from a
        template of the group with the numbers put in (a chain's links and force arrows:
        one NumPy scatter instead of a dozen packs per marker).

        Parameters
        ----------
        ns : str
        kind : int
        rgba : 4 floats, 0..1
        scales : (k, 3) array_like, m
        positions : (k, 3) array_like, optional
            Zeros if not given, m.
        orientations : (k, 4) array_like, optional
            Quaternions x, y, z, w; the identity if not given.
        points : (k, m, 3) array_like, optional
            Each marker's points (the same number for all), m.
        """
        scales = np.asarray(scales, dtype=np.float64).reshape(-1, 3)
        count = scales.shape[0]
        if count == 0:
            return
        per = None if points is None else np.asarray(points, dtype=np.float64).reshape(
            count, -1)
        key = (len(self._b) % 8, self.frame_id, ns, int(kind),
               tuple(float(c) for c in rgba), count, None if per is None else per.shape[1])
        group = _GROUPS.get(key)
        if group is None:
            if len(_GROUPS) >= _MAX_GROUPS:
                _GROUPS.clear()
            group = _GROUPS[key] = _Group(key)
        buf = bytearray(group.template)
        f64 = np.frombuffer(buf, "<f8", offset=group.f64_at,
                            count=(len(buf) - group.f64_at) // 8)
        f64[group.scale] = scales
        f64[group.position] = 0.0 if positions is None else positions
        f64[group.orientation] = _IDENTITY if orientations is None else orientations
        if per is not None:
            f64[group.points] = per
        u32 = np.frombuffer(buf, "<u4", offset=group.u32_at,
                            count=(len(buf) - group.u32_at) // 4)
        u32[group.sec] = self.sec & 0xFFFFFFFF
        u32[group.nanosec] = self.nanosec
        self._b += buf
        self.count += count

    def bytes(self):
        """The serialised MarkerArray."""
        struct.pack_into("<I", self._b, 4, self.count)
        return bytes(self._b)


#: Templates of marker groups (MarkerArrayBytes.add_many), by layout: the start's offset
#: modulo 8, frame, namespace, type, colour, count, numbers of points.
_GROUPS = {}
_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
#: Group templates kept at most (a node draws a few layouts; a reader of many frames or
#: chains must not grow this without bound).
_MAX_GROUPS = 256


class _Group:
    """The bytes of a group of markers made by MarkerArrayBytes.add with unique sentinel
    numbers, and where each number went (indices into the buffer's float64 and uint32 words,
    the alignment of the group's start kept)."""

    _SEC, _NSEC = 0x3A5C0001, 0x3A5C0003

    def __init__(self, key):
        start, frame_id, ns, kind, rgba, count, n_points = key
        per = 10 + (n_points or 0)  # scale, position, orientation, points
        sentinels = 1.0e300 * (1.0 + (np.arange(count * per) + 1.0) * 2.0 ** -30)
        values = sentinels.reshape(count, per)
        scratch = MarkerArrayBytes(frame_id, self._SEC, self._NSEC)
        scratch._b = bytearray(start)  # (the same offsets modulo 8 as the real array)
        for k in range(count):
            v = values[k].tolist()
            scratch.add(ns, k, kind, rgba, v[0:3], v[3:6], v[6:10],
                        None if n_points is None else np.reshape(v[10:], (-1, 3)))
        self.template = bytes(scratch._b[start:])
        # XCDR1 aligns from the end of the 4-byte header: in the group's own bytes, the
        # float64 words start at (4 - start) modulo 8 and the uint32 words at that modulo 4.
        self.f64_at = (4 - start) % 8
        self.u32_at = (4 - start) % 4
        f64 = np.frombuffer(self.template, "<f8", offset=self.f64_at,
                            count=(len(self.template) - self.f64_at) // 8)
        # (the sentinels rise: each word's candidate by bisection, memory linear in the size)
        at = np.minimum(np.searchsorted(sentinels, f64), sentinels.size - 1)
        word = np.nonzero(sentinels[at] == f64)[0]
        if word.size != sentinels.size or np.any(np.bincount(at[word]) != 1):
            raise RuntimeError("marker group template: a sentinel number was not found once")
        index = np.empty(sentinels.size, np.int64)
        index[at[word]] = word
        index = index.reshape(count, per)
        self.scale, self.position = index[:, 0:3], index[:, 3:6]
        self.orientation, self.points = index[:, 6:10], index[:, 10:]
        u32 = np.frombuffer(self.template, "<u4", offset=self.u32_at,
                            count=(len(self.template) - self.u32_at) // 4)
        self.sec = np.nonzero(u32[:-1] == self._SEC)[0]
        self.sec = self.sec[u32[self.sec + 1] == self._NSEC]
        if self.sec.size != count:
            raise RuntimeError("marker group template: a sentinel stamp was not found once")
        self.nanosec = self.sec + 1
