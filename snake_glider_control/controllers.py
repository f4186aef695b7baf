"""Controller nodes: ``ros2 run snake_glider_control lqr | torque_undulation | kinematic_gait``.

Each subscribes to the simulator's ``state`` and answers every state with one
``joint_command`` stamped with that state's time (so a lockstep simulator can advance). The
controller law comes from the model library; this file only moves numbers between messages
and that law. Joints are addressed by name.
"""
from __future__ import annotations

import math
import time

import numpy as np

from snake_glider_sim.nodes import common

from rclpy.node import Node  # noqa: E402

from snake_glider_msgs.msg import ChainState, JointCommand  # noqa: E402

from snake_glider_sim.model import (ChainModel, ModelInputError, TravellingWaveGait,  # noqa: E402
                                    lqr_controller, torque_undulation_controller)


class ControllerNode(Node):
    """Base: lazily builds the law for the n_links of the first state (or the parameter).

    A state message never ends the node: one that is too large, names an n_links this law
    cannot serve, has arrays that do not match its n_links or non-finite numbers is refused
    and logged (at most every 5 s); any other exception in the callback is logged and
    counted (common.guarded)."""

    mode = JointCommand.MODE_EFFORT
    min_links = 2
    #: Largest serialized state accepted, bytes: a ChainState of MAX_LINKS links is ~25 kB
    #: (n+1 points and n forces of 24 bytes, seven float64 arrays of ~n, n-1 names).
    MAX_STATE_BYTES = 1024 + common.MAX_LINKS * 400

    def __init__(self, name):
        super().__init__(name)
        self.declare_parameter("n_links", 0)  # 0: take it from the first state message
        n = self.get_parameter("n_links").value
        if not isinstance(n, int) or (n != 0 and not self.min_links <= n <= common.MAX_LINKS):
            raise ModelInputError(f"parameter n_links must be 0 (from the state) or an integer "
                                  f"in {self.min_links}..{common.MAX_LINKS}, got {n!r}")
        self.fixed_n = n
        self.callback_errors = 0
        self.refused = 0
        self._last_logged = {}
        self.model = None
        self._decoder = None
        self._built = {}  # n -> (model, law, gait): a chain that changes n back is not rebuilt
        self.pub = self.create_publisher(JointCommand, common.COMMAND_TOPIC, 10)
        # Raw: the size is checked before rclpy builds Python lists of a huge message.
        self.create_subscription(ChainState, common.STATE_TOPIC,
                                 common.guarded(self, self._on_raw_state), 10, raw=True)
        if n:
            self._build(n)

    def _build(self, n):
        if n not in self._built:
            model = ChainModel(n)
            self.build(model)  # sets self.law (effort laws) or self.gait (position law)
            # Bytes in and out without message objects for states laid out as the simulator
            # writes them (common.StateEncoder); anything else takes the general path.
            decoder = common.StateEncoder(n, model.joint_names)
            lay = decoder.layout
            index = np.r_[np.arange(lay["head_position"].start, lay["head_position"].stop),
                          np.arange(lay["euler"].start, lay["euler"].stop),
                          np.arange(lay["head_velocity"].start, lay["head_velocity"].stop),
                          np.arange(lay["angular_velocity"].start, lay["angular_velocity"].stop),
                          np.arange(lay["shape_angle"].start, lay["shape_angle"].stop),
                          np.arange(lay["shape_rate"].start, lay["shape_rate"].stop)]
            encoder = common.CommandEncoder(model.joint_names,
                                            self.mode == JointCommand.MODE_POSITION)
            self._built[n] = (model, getattr(self, "law", None), getattr(self, "gait", None),
                              decoder, index, encoder)
            self.get_logger().info(f"{self.get_name()}: ready for n_links={n}")
        self.model, self.law, self.gait, self._decoder, self._state_index, self._encoder = \
            self._built[n]

    #: Seconds between two log lines of one kind of refusal (a bad publisher at 100 Hz
    #: must not flood the log; each kind still shows up).
    LOG_EVERY_S = 5.0

    def _refuse(self, kind, reason):
        """Count a refused state; log it unless the same kind was logged < LOG_EVERY_S ago."""
        self.refused += 1
        now = time.monotonic()
        if now - self._last_logged.get(kind, -math.inf) >= self.LOG_EVERY_S:
            self._last_logged[kind] = now
            self.get_logger().error(f"state refused ({kind}): {reason} [{self.refused} "
                                    f"refused so far]")

    def _on_raw_state(self, raw):
        if len(raw) > self.MAX_STATE_BYTES:
            return self._refuse("oversized", f"{len(raw)} bytes, larger than any state of at most "
                                f"{common.MAX_LINKS} links ({self.MAX_STATE_BYTES} bytes)")
        parsed = self._decoder.decode(raw) if self._decoder is not None else None
        if parsed is not None:
            return self._on_state_values(*parsed)
        from rclpy.serialization import deserialize_message

        try:
            msg = deserialize_message(raw, ChainState)
        except Exception as exc:  # (pybind11 raises plain RuntimeError / TypeError here)
            return self._refuse("malformed", f"cannot be deserialised ({type(exc).__name__})")
        return self._on_state(msg)

    def _on_state_values(self, sec, nanosec, status, values):
        """A state in the simulator's own layout for the current n (StateEncoder.decode):
        the same law and checks as _on_state, without message objects."""
        if status != ChainState.STATUS_RUNNING:
            return
        x = values[self._state_index]
        if not np.all(np.isfinite(x)):
            return self._refuse("state", "state contains NaN or infinite values")
        arrays = self.values(sec + nanosec * 1e-9, x)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return self._refuse("law", "the law gives a non-finite command for this state")
        self.pub.publish(self._encoder.encode(sec, nanosec, *arrays))

    def fill(self, cmd, t, x):
        """Set the command's value arrays from the law at (t, x)."""
        arrays = [a.tolist() for a in self.values(t, x)]
        if self.mode == JointCommand.MODE_EFFORT:
            cmd.effort = arrays[0]
        else:
            cmd.position, cmd.velocity, cmd.acceleration = arrays

    def _on_state(self, msg):
        if msg.status != ChainState.STATUS_RUNNING:
            return
        n = int(msg.n_links)
        if not self.min_links <= n <= common.MAX_LINKS:
            return self._refuse("n_links", f"n_links={n}: {self.get_name()} needs "
                                f"{self.min_links}..{common.MAX_LINKS}")
        if self.model is None or n != self.model.n:
            if self.fixed_n:
                return self._refuse("n_links", f"n_links={n}, this controller's parameter n_links is "
                                    f"{self.fixed_n}")
            try:
                if self.model is not None:
                    self.get_logger().warning(f"state has n_links={n}, this controller was "
                                              f"built for {self.model.n}; rebuilding")
                self._build(n)
            except (ModelInputError, ValueError, np.linalg.LinAlgError) as exc:
                return self._refuse("law", f"cannot build the law for n_links={n}: {exc}")
        t = common.msg_to_time(msg.header.stamp)
        cmd = JointCommand()
        cmd.header.stamp = msg.header.stamp
        cmd.mode = self.mode
        cmd.joint_names = list(self.model.joint_names)
        try:
            # (make_state checks the array lengths against n_links and finiteness)
            self.fill(cmd, t, common.state_from_msg(self.model, msg))
        except ModelInputError as exc:
            return self._refuse("state", str(exc))
        values = list(cmd.effort) + list(cmd.position) + list(cmd.velocity) + \
            list(cmd.acceleration)
        if not np.all(np.isfinite(values)):
            return self._refuse("law", "the law gives a non-finite command for this state")
        self.pub.publish(cmd)


class LQRNode(ControllerNode):
    """Equation (5) about the model's default fixed point."""

    min_links = 3

    def __init__(self, name="lqr"):
        super().__init__(name)

    def build(self, model):
        self.law = lqr_controller(model)

    def values(self, t, x):
        """(joint torques, N m,) of the law at (t, x)."""
        return (np.asarray(self.law(t, x), dtype=float),)


class TorqueUndulationNode(LQRNode):
    """Equation (6): LQR plus alpha_u h sin(2 pi f t); parameters amplitude, frequency_hz."""

    def __init__(self):
        self._amplitude = None
        super().__init__("torque_undulation")

    def build(self, model):
        if self._amplitude is None:
            self.declare_parameter("amplitude", 0.5)
            self.declare_parameter("frequency_hz", 1.4)
            self._amplitude = True
        self.law = torque_undulation_controller(
            model, amplitude=float(self.get_parameter("amplitude").value),
            frequency_hz=float(self.get_parameter("frequency_hz").value))


class KinematicGaitNode(ControllerNode):
    """Equation (7) as position commands (joint angles, rates and accelerations)."""

    mode = JointCommand.MODE_POSITION

    def __init__(self):
        self._declared = False
        super().__init__("kinematic_gait")

    def build(self, model):
        if not self._declared:
            self.declare_parameter("frequency_hz", 1.6)
            self.declare_parameter("amplitude_rad", float(np.pi / 2))
            self.declare_parameter("link1_in_wave", False)
            self._declared = True
        self.gait = TravellingWaveGait(
            model.n, float(self.get_parameter("frequency_hz").value),
            float(self.get_parameter("amplitude_rad").value),
            bool(self.get_parameter("link1_in_wave").value))

    def values(self, t, x):
        """Joint angles, rates and accelerations (rad, rad/s, rad/s^2) of eq. (7) at t."""
        th, thd, thdd = self.gait(t)
        L = self.model.joint_matrix
        return L @ th, L @ thd, L @ thdd


def lqr_main(argv=None):
    return common.run_node(LQRNode, argv)


def torque_undulation_main(argv=None):
    return common.run_node(TorqueUndulationNode, argv)


def kinematic_gait_main(argv=None):
    return common.run_node(KinematicGaitNode, argv)
