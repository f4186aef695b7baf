"""What the simulator node publishes for each state: ``state`` (ChainState), ``joint_states``,
``/clock``, and the robot of ROS's conventions (``/tf``, ``/tf_static``, ``odom``,
``robot_description``, publish_tf), all as bytes built from the core's numbers without Python
message objects (:mod:`.cdr`, :mod:`.tf_codec`); and, with rerun_rrd, the live Rerun log.
"""
from __future__ import annotations

import math
import os

from snake_glider_sim.model import ModelInputError
from snake_glider_sim.model import robot_description as rd

from . import cdr, names, tf_codec

#: Longest wait for the subscribers to acknowledge the first state, s (see
#: SimOutputs.first_state_acked).
FIRST_ACK_WAIT_S = 2.0


class SimOutputs:
    """The simulator's publishers on ``node`` (writer history ``depth``) and the encoders of
    the current chain (:meth:`describe` at each reset).

    ``cfg``: the sim's parameters (publish_clock, publish_tf, frame_prefix, rerun_rrd)."""

    def __init__(self, node, cfg, depth):
        from rcl_interfaces.msg import ParameterDescriptor
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from snake_glider_msgs.msg import ChainState

        self.node = node
        self.state_pub = node.create_publisher(ChainState, names.STATE_TOPIC, depth)
        self.joint_pub = node.create_publisher(JointState, names.JOINT_STATES_TOPIC, depth)
        # One /clock per domain: a second simulator must not publish it (two clocks jump).
        self.clock_pub = (node.create_publisher(Clock, names.CLOCK_TOPIC, depth)
                          if cfg["publish_clock"] else None)
        # The display's states: the rule of the markers node (nodes/markers.py), so that it
        # shows the same states from here as from the state topic.
        self.display_rate_hz = cfg["display_rate_hz"]
        self.display_pub = (node.create_publisher(ChainState, names.DISPLAY_STATE_TOPIC, depth)
                            if self.display_rate_hz > 0 else None)
        self._display_slot = self._display_last_t = self._display_status = None
        self._last_state = None   # the newest state's bytes, until it is displayed
        # The robot (TF, URDF): model.robot_description has the frames.
        self.robot_encoder = self.encoder = None
        self._description = None
        self.frame_prefix = cfg["frame_prefix"] or rd.frame_prefix_for_namespace(
            node.get_namespace())
        self.setting_description = True  # (declaring it is a change the callback sees)
        node.declare_parameter("robot_description", "", ParameterDescriptor(
            description="URDF of the current chain (set by the simulator at start-up and at "
                        "each reset; publish_tf)", read_only=False))
        self.setting_description = False
        self.tf_pub = self.tf_static_pub = self.description_pub = self.odom_pub = None
        if cfg["publish_tf"]:
            from nav_msgs.msg import Odometry
            from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
            from std_msgs.msg import String
            from tf2_msgs.msg import TFMessage

            # Latched (transient local, depth 1), as robot_state_publisher and tf2's static
            # broadcaster do: a reader that starts later still gets them.
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.tf_pub = node.create_publisher(TFMessage, names.TF_TOPIC, depth)
            self.tf_static_pub = node.create_publisher(TFMessage, names.TF_STATIC_TOPIC,
                                                       latched)
            self.description_pub = node.create_publisher(
                String, names.ROBOT_DESCRIPTION_TOPIC, latched)
            self.odom_pub = node.create_publisher(Odometry, names.ODOM_TOPIC, depth)
            self.tf_static_pub.publish(tf_codec.static_transforms_msg(0.0, self.frame_prefix))
        self.rerun = None
        if cfg["rerun_rrd"]:
            self._open_rerun(cfg["rerun_rrd"])

    def _open_rerun(self, path):
        # Checked first: rerun's own failure on a bad path is a traceback from another thread.
        where = os.path.dirname(os.path.abspath(path))
        if os.path.isdir(path) or not os.path.isdir(where) or not os.access(where, os.W_OK) \
                or (os.path.exists(path) and not os.access(path, os.W_OK)):
            raise ModelInputError(f"parameter rerun_rrd: cannot write {path} (not a writable "
                                  f"file in an existing, writable directory)")
        import rerun as rr

        from .rerun_layout import send_blueprint
        from .rerun_log import Trail

        self.rerun = rr.RecordingStream("snake_glider_sim")
        try:
            self.rerun.save(path)
        except Exception as exc:  # rerun's error types are not part of its API
            raise ModelInputError(f"parameter rerun_rrd: cannot write {path} "
                                  f"({type(exc).__name__})") from None
        send_blueprint(self.rerun)
        self._rerun_trail = Trail()  # (the trail and the ground under it so far)

    def describe(self, model):
        """A new chain: its state encoder, its encoder of frames and odometry, and (if the
        URDF changed) the robot_description topic and parameter."""
        self.encoder = cdr.StateEncoder(model.n, model.joint_names)
        if self.tf_pub is None:
            return
        from rclpy.parameter import Parameter
        from std_msgs.msg import String

        self.robot_encoder = tf_codec.RobotEncoder(model, self.encoder.layout,
                                                   self.frame_prefix)
        text = rd.urdf(model, self.frame_prefix)
        if text != self._description:
            self._description = text
            self.setting_description = True
            try:
                self.node.set_parameters([Parameter("robot_description", value=text)])
            finally:
                self.setting_description = False
            self.description_pub.publish(String(data=text))

    def state_bytes(self, t_s, status, step, values):
        """(ChainState, JointState, Clock) bytes of the core's numbers ``values``."""
        return self.encoder.encode(t_s, status, step, values)

    def publish_state(self, state, clock):
        """Publish one state's bytes (state_bytes): /clock first (a use_sim_time recorder then
        stamps this state with its own time), then the state."""
        if self.clock_pub is not None:
            self.clock_pub.publish(clock)
        self.state_pub.publish(state)

    def publish_views(self, t_s, values, state, status):
        """After publish_state, what else shows that state (``status`` its ChainState status)
        but its JointState, which the caller publishes last: state_display (the first state
        of each display interval and any whose status differs from the last displayed one),
        TF and odometry (of ``values``), the Rerun log."""
        if self.display_pub is not None:
            if self._display_last_t is not None and t_s < self._display_last_t - 1e-9:
                self._display_slot = None  # (time went back: a reset; start over)
            self._display_last_t = t_s
            slot = math.floor(t_s * self.display_rate_hz + 1e-6)
            if slot != self._display_slot or status != self._display_status:
                self._display_slot, self._display_status = slot, status
                self._last_state = None
                self.display_pub.publish(state)
            else:
                self._last_state = state
        if self.robot_encoder is not None:
            tf, odom = self.robot_encoder.encode(t_s, values)
            self.tf_pub.publish(tf)
            self.odom_pub.publish(odom)
        if self.rerun is not None:
            from rclpy.serialization import deserialize_message
            from snake_glider_msgs.msg import ChainState

            from .rerun_log import log_state

            log_state(self.rerun, deserialize_message(state, ChainState), self._rerun_trail)

    def display_last(self):
        """Publish the newest state on state_display if it was not (the run's end: a reader
        of state_display, e.g. glide's monitor, sees where the run stopped; the markers
        node's own slot rule leaves such a state undrawn, as it would from ``state``)."""
        if self.display_pub is not None and self._last_state is not None:
            self.display_pub.publish(self._last_state)
            self._last_state = None

    def first_state_acked(self):
        """Wait (at most FIRST_ACK_WAIT_S) until every matched reader has taken the first
        state, clock and joint state. Discovery is asymmetric: this writer can count a reader
        (min_subscribers, wait_for_nodes) before that reader knows the writer, and the first
        periods' samples it discards are gone once the writer's history (10 deep when paced)
        has moved on: a bag then starts a few tenths of a second late (seen on a loaded
        machine: 16 of 51 states missing at the start)."""
        import time

        from rclpy.duration import Duration

        deadline = time.monotonic() + FIRST_ACK_WAIT_S
        for pub in (self.state_pub, self.clock_pub, self.joint_pub, self.tf_pub,
                    self.odom_pub, self.display_pub):
            left = deadline - time.monotonic()
            if pub is not None and left > 0:
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def close(self):
        if self.rerun is not None:
            self.rerun.flush()
            self.rerun.disconnect()
