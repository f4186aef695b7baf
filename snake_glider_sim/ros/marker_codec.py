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
        self._header_head = _STAMP.pack(int(sec), int(nanosec)) + _string(frame_id)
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

    def bytes(self):
        """The serialised MarkerArray."""
        struct.pack_into("<I", self._b, 4, self.count)
        return bytes(self._b)
