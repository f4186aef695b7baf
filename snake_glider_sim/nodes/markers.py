"""The chain as 3D markers for RViz and Foxglove: ``ros2 run snake_glider_sim markers``.

Like robot_state_publisher it sits next to the simulator, which it does not touch: it
subscribes to ``state`` (snake_glider_msgs/ChainState) and publishes ``markers``
(visualization_msgs/MarkerArray, relative names: a namespace moves both) at a display rate of
sim time, every state whose stamp enters a new 1/rate_hz interval. Every marker is in the
state's frame (``world``, Z up) and carries the state's stamp. To cost the simulator's
machine little, the queued states are taken in batches POLL_HZ (100) times a wall second and
only the displayed ones are deserialised.

Markers (namespace, id): ``links`` k (CUBE per link: the real chord and depth, ventral cream),
``dorsal`` 0 (TRIANGLE_LIST: the dorsal face of every link, orange, 0.5 mm above the box),
``head`` 0 (SPHERE, red), ``spine`` 0 (LINE_STRIP of the n + 1 link points), ``trail`` 0
(LINE_STRIP of the head's last ``trail_length`` displayed positions), ``aero_force`` k (ARROW
per link from its centre, ``force_scale_m_per_n``), ``wind`` 0 (ARROW from the head: the
state's wind_velocity, WIND_SCALE_S m per m/s, magenta; in still air a DELETE of it, so that a
gust's arrow goes when the gust ends). When time goes back (a reset) or n_links changes, one
DELETEALL marker comes first and the trail restarts.

Parameters: ``rate_hz`` (30, sim-time display rate, 0.1..1000), ``trail_length`` (300 head
positions, 0: no trail), ``forces`` (true), ``force_scale_m_per_n`` (1.0).
"""
from __future__ import annotations

import math
import sys

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from snake_glider_sim.model.frames import quaternions_from_matrices
from snake_glider_sim.model.state import StateLayout
from snake_glider_sim.ros import cdr, marker_codec, names, parameters, runtime, viz
from snake_glider_sim.ros.bag import MAX_POSITION_M, valid_chain_state
from snake_glider_sim.ros.hot_loop import HotLoop

STATE_TOPIC = names.STATE_TOPIC
MARKERS_TOPIC = "markers"
#: Metres of wind arrow per m/s (as the Rerun follow view: replay.WIND_SCALE_S).
WIND_SCALE_S = 0.1
#: Offset of the dorsal face above the box, m (so that it is drawn over the box's top).
DORSAL_LIFT_M = 0.0005
#: The state subscription: reliable, so that a lockstep burst loses no displayed state, and
#: KEEP_LAST (a writer never waits for this reader: when it falls 500 states behind, the
#: oldest are dropped).
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500,
                       reliability=ReliabilityPolicy.RELIABLE)
#: The states are not taken one callback each (a wake-up of this process per state, next to a
#: lockstep simulator on few cores) but in batches, POLL_HZ times per wall second: the node's
#: own loop (ros/hot_loop.py) takes every queued state, looks at its stamp (raw bytes) and
#: deserialises only those that are displayed. Latency of the live markers <= 1 / POLL_HZ.
POLL_HZ = 100.0
PARAMETERS = {  # name: (default, lo, hi, description)
    "rate_hz": (30.0, 0.1, 1000.0, "display rate in sim time, Hz"),
    "trail_length": (300, 0, 100000, "head positions in the trail (0: no trail)"),
    "force_scale_m_per_n": (1.0, 0.0, 1000.0, "length of the force arrows, m per N"),
}


def _rgba(rgb, a=1.0):
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0, a)


#: The markers' colours (r, g, b, a in 0..1).
LINK_RGBA, DORSAL_RGBA, HEAD_RGBA = (_rgba(viz.VENTRAL_RGB), _rgba(viz.DORSAL_RGB),
                                     _rgba(viz.HEAD_RGB))
SPINE_RGBA, TRAIL_RGBA, FORCE_RGBA, WIND_RGBA = (_rgba(viz.SPINE_RGB), _rgba(viz.TRAIL_RGB),
                                                 _rgba(viz.FORCE_RGB), _rgba(viz.WIND_RGB))


#: The force arrows' shaft diameter, head diameter and head length, m.
ARROW_SCALE_M = (0.004, 0.008, 0.012)


def build_markers(msg, trail=(), forces=True, force_scale_m_per_n=viz.FORCE_SCALE_M_PER_N,
                  delete_first=False):
    """The serialised MarkerArray of one ChainState (see the module docstring); ``trail`` is
    a sequence of past head positions (x, y, z), m."""
    stamp = msg.header.stamp
    return markers_bytes(msg.header.frame_id or "world", stamp.sec, stamp.nanosec,
                         viz.state_geometry(msg), viz.wind_vector(msg), trail, forces,
                         force_scale_m_per_n, delete_first)


def markers_bytes(frame_id, sec, nanosec, g, wind, trail=(), forces=True,
                  force_scale_m_per_n=viz.FORCE_SCALE_M_PER_N, delete_first=False):
    """:func:`build_markers` of a state's geometry ``g`` (viz.geometry) and wind (3,) m/s
    (None: not drawn), stamped ``sec``, ``nanosec`` in ``frame_id``."""
    out = marker_codec.MarkerArrayBytes(frame_id, sec, nanosec)
    if delete_first:
        out.add("", 0, marker_codec.ARROW, action=marker_codec.DELETEALL,
                orientation=(0.0, 0.0, 0.0, 1.0), scale=(0.0, 0.0, 0.0))
    lengths = g["lengths"]
    scales = np.empty((lengths.shape[0], 3))
    scales[:, 0], scales[:, 1], scales[:, 2] = lengths, viz.CHORD_M, viz.DEPTH_M
    out.add_many("links", marker_codec.CUBE, LINK_RGBA, scales, g["centres"],
                 quaternions_from_matrices(g["frames"]))
    corners = viz.strip_corners(g["points"], g["normal"], viz.CHORD_M,
                                0.5 * viz.DEPTH_M + DORSAL_LIFT_M, g["frames"])
    out.add("dorsal", 0, marker_codec.TRIANGLE_LIST, DORSAL_RGBA,
            points=corners[:, (0, 1, 2, 0, 2, 3)].reshape(-1, 3))
    out.add("head", 0, marker_codec.SPHERE, HEAD_RGBA, [2 * viz.HEAD_RADIUS_M] * 3,
            g["head"])
    out.add("spine", 0, marker_codec.LINE_STRIP, SPINE_RGBA, (0.004, 0.0, 0.0),
            points=g["points"])
    if len(trail) >= 2:
        out.add("trail", 0, marker_codec.LINE_STRIP, TRAIL_RGBA, (0.01, 0.0, 0.0),
                points=trail)
    if forces:
        origins, vectors = viz.force_arrows(g["points"], g["forces"], force_scale_m_per_n)
        arrows = np.stack([origins, origins + vectors], axis=1)  # (tail, tip) per link
        out.add_many("aero_force", marker_codec.ARROW, FORCE_RGBA,
                     np.broadcast_to(ARROW_SCALE_M, (arrows.shape[0], 3)), points=arrows)
    if wind is not None:
        if any(wind):
            out.add("wind", 0, marker_codec.ARROW, WIND_RGBA, (0.006, 0.012, 0.02),
                    points=(g["head"], g["head"] + WIND_SCALE_S * wind))
        else:  # (still air: no arrow, and a gust's arrow removed)
            out.add("wind", 0, marker_codec.ARROW, WIND_RGBA, (0.006, 0.012, 0.02),
                    action=marker_codec.DELETE)
    return out.bytes()


def simulator_state(decoder, data):
    """(frame_id, sec, nanosec, geometry, wind) of ``data`` read from its bytes, when it is a
    ChainState in the layout of ``decoder`` (cdr.StateEncoder: the simulator's own, for one
    n_links) with every number finite and every point within bag.MAX_POSITION_M; else None
    (deserialised and checked the general way: bag.valid_chain_state). The same markers
    either way (test_marker_codec.py); this way costs ~10 us instead of ~190 at n = 20."""
    got = decoder.decode(data)
    if got is None:
        return None
    sec, nanosec, _, values = got
    lay = decoder.layout
    points = values[lay["link_points"]].reshape(-1, 3)
    if sec < 0 or not np.all(np.isfinite(values)) or not np.all(np.abs(points) <= MAX_POSITION_M):
        return None
    g = viz.geometry(points, values[lay["orientation"]], values[lay["aero_force"]],
                     values[lay["com_velocity"]])
    return decoder.FRAME_ID, sec, nanosec, g, values[lay["wind_velocity"]]


class MarkersNode(Node):
    OWN_PARAMETERS = tuple(PARAMETERS) + ("forces",)

    def _refuse_parameter_changes(self, params):
        from rcl_interfaces.msg import SetParametersResult

        mine = [p.name for p in params if p.name in self.OWN_PARAMETERS]
        if not mine:
            return SetParametersResult(successful=True)  # (rclpy's own, e.g. use_sim_time)
        return SetParametersResult(
            successful=False, reason=f"markers reads its parameters at start-up only "
                                     f"({', '.join(mine)}): restart it with the new values")

    def __init__(self):
        super().__init__("markers")
        from snake_glider_msgs.msg import ChainState
        from visualization_msgs.msg import MarkerArray

        from rcl_interfaces.msg import ParameterDescriptor

        # (dynamic typing: rate_hz:=30 is a number too, and every refusal at start-up is
        # ours, one line; a descriptor each: rclpy keeps, and changes, the object it is given)
        values = {}
        for name, (default, lo, hi, text) in PARAMETERS.items():
            self.declare_parameter(name, default,
                                   ParameterDescriptor(description=text, dynamic_typing=True))
            v = self.get_parameter(name).value
            integer = isinstance(default, int)
            if isinstance(v, bool) or not isinstance(v, int if integer else (int, float)) \
                    or not (math.isfinite(v) and lo <= v <= hi):
                kind = "an integer" if integer else "a number"
                raise ValueError(f"parameter {name} ({text}) must be {kind} in {lo:g}..{hi:g}, "
                                 f"got {v!r}")
            values[name] = v
        forces_text = "draw the aerodynamic force on each link"
        self.declare_parameter("forces", True, ParameterDescriptor(description=forces_text,
                                                                   dynamic_typing=True))
        forces = self.get_parameter("forces").value
        if not isinstance(forces, bool):
            raise ValueError(f"parameter forces must be true or false, got {forces!r}")
        descriptors = {name: parameters.parameter_descriptor(default, text, lo, hi, read_only=True)
                       for name, (default, lo, hi, text) in PARAMETERS.items()}
        descriptors["forces"] = parameters.parameter_descriptor(True, forces_text, read_only=True)
        parameters.describe_parameters(self, descriptors)
        # Read at start-up only: a change at run time is refused with the reason, not
        # reported successful with no effect.
        self.add_on_set_parameters_callback(self._refuse_parameter_changes)
        self.rate_hz = float(values["rate_hz"])
        self.trail_length = int(values["trail_length"])
        self.force_scale = float(values["force_scale_m_per_n"])
        self.forces = forces
        # The trail's points as the marker carries them (float64 x, y, z each, oldest
        # first): appending one costs no conversion of the others (300 by default).
        self.trail = bytearray()
        self.last_t = None  # stamp (s) of the last state seen
        self.last_n = None  # n_links of the last state displayed
        self.pending_delete = False  # a DELETEALL goes first in the next array
        self.last_slot = None  # floor(t * rate_hz) of the last published state
        self._decoders = {}  # n_links -> cdr.StateEncoder (the simulator's own layout)
        self.published = 0
        self.pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, 10)
        # Raw: a state that is not displayed costs only a look at its stamp (most of them at
        # 100 Hz of states and 30 Hz of display); the displayed ones are deserialised. The
        # subscription belongs to a second node that no executor spins: its states wait in
        # the reader's queue until the poll takes them (see POLL_HZ).
        self._type = ChainState
        self._reader = Node("markers_state_reader", context=self.context,
                            start_parameter_services=False)
        self._sub = self._reader.create_subscription(ChainState, STATE_TOPIC, lambda m: None,
                                                     STATE_QOS, raw=True)
        # (by the node's own loop, not a timer of the executor: see nodes/record.py)
        self.hot_loop = HotLoop(self, runtime.guarded(self, self._poll),
                                housekeeping_s=1.0 / POLL_HZ)
        self.hot_loop.active = True
        self.get_logger().info(f"markers of {self.resolve_topic_name(STATE_TOPIC)} on "
                               f"{self.resolve_topic_name(MARKERS_TOPIC)} at "
                               f"{self.rate_hz:g} Hz of sim time")

    def _poll(self):
        """Take every queued state (at most the queue's depth) and handle it."""
        for _ in range(STATE_QOS.depth):
            with self._sub.handle:
                got = self._sub.handle.take_message(self._sub.msg_type, True)
            if got is None:
                return
            self._on_raw_state(got[0])

    def _on_raw_state(self, data):
        stamp = cdr.state_header(data)
        if stamp is None:
            self.get_logger().warning("unreadable state message ignored",
                                      throttle_duration_sec=5.0)
            return
        t = stamp[0] + stamp[1] * 1e-9
        back = self.last_t is not None and t < self.last_t - 1e-9
        self.last_t = t
        if back:  # a reset or a restarted simulator: start over
            self.trail.clear()
            self.last_slot = None
            self.pending_delete = True
        slot = math.floor(t * self.rate_hz + 1e-6)
        if slot == self.last_slot:
            return
        fast = self._simulator_state(data)
        if fast is not None:
            return self._show(slot, *fast)
        from rclpy.serialization import deserialize_message

        self._on_state(deserialize_message(data, self._type), slot)

    def _simulator_state(self, data):
        """simulator_state of ``data`` for the n_links of the last state displayed (None
        before the first)."""
        n = self.last_n
        if n is None:
            return None
        decoder = self._decoders.get(n)
        if decoder is None:
            decoder = self._decoders[n] = cdr.StateEncoder(n, StateLayout(n).joint_names)
        got = simulator_state(decoder, data)
        return None if got is None else (n, *got)

    def _on_state(self, msg, slot):
        if not valid_chain_state(msg):
            self.get_logger().warning("state with arrays inconsistent with n_links ignored",
                                      throttle_duration_sec=5.0)
            return
        stamp = msg.header.stamp
        self._show(slot, msg.n_links, msg.header.frame_id or "world", stamp.sec, stamp.nanosec,
                   viz.state_geometry(msg), viz.wind_vector(msg))

    def _show(self, slot, n_links, frame_id, sec, nanosec, g, wind):
        """Publish the markers of a displayed state (its geometry ``g``, viz.geometry)."""
        if self.last_n is not None and n_links != self.last_n:
            self.trail.clear()
            self.pending_delete = True
        self.last_n = n_links
        self.last_slot = slot
        restart, self.pending_delete = self.pending_delete, False
        if self.trail_length:
            self.trail += g["head"].astype("<f8").tobytes()
            del self.trail[:-24 * self.trail_length]
        trail = np.frombuffer(bytes(self.trail), "<f8").reshape(-1, 3)
        self.pub.publish(markers_bytes(frame_id, sec, nanosec, g, wind, trail,
                                       self.forces, self.force_scale, delete_first=restart))
        self.published += 1

    def close(self):
        print(f"markers: published {self.published} marker arrays", flush=True)
        self._reader.destroy_node()


def main(argv=None):
    try:
        return runtime.run_node(MarkersNode, argv)
    except KeyboardInterrupt:  # a stop signal while the node was being built
        print("markers: interrupted during start-up", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
