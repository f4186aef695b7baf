"""Controller nodes: ``ros2 run snake_glider_control lqr | torque_undulation | kinematic_gait |
heading``.

Each subscribes to the simulator's ``state`` and answers every state with one
``joint_command`` stamped with that state's time (so a lockstep simulator can advance). The
controller law comes from the model library; this file only moves numbers between messages
and that law. Joints are addressed by name. In wind the laws are given the state relative to
the air (the state message's ``wind_velocity`` subtracted from the body velocity), as the
library's simulate does by default: the fixed point is an equilibrium relative to the air.
"""
from __future__ import annotations

import math
import time

import numpy as np

from snake_glider_sim.nodes import common

from rclpy.node import Node  # noqa: E402

from snake_glider_msgs.msg import ChainState, JointCommand  # noqa: E402

from snake_glider_sim.model.chain import air_relative  # noqa: E402
from snake_glider_sim.model.joint_trajectory import MAX_POINTS as MAX_TRAJECTORY_POINTS  # noqa: E402,E501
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

    #: Reason given when a parameter that cannot change at run time is set.
    RESTART = "cannot change at run time; restart the controller with the new value"

    @classmethod
    def rules(cls):
        """The node's parameters (common.ParameterRule): the same rules check start-up
        values, params files and set_parameters. Subclasses add their own."""
        return {"n_links": common.ParameterRule(
            0, "number of links the law is built for (0: from the first state message)",
            cls.min_links, common.MAX_LINKS, zero="from the state",
            runtime="n_links " + cls.RESTART + " (0: take it from the state)")}

    def __init__(self, name):
        super().__init__(name)
        self.callback_errors = 0
        self.parameter_rules = self.rules()
        self.cfg = common.declare_rules(self, self.parameter_rules)
        for name_, value in self.cfg.items():
            self.cfg[name_] = self.check_extra(name_, value)
        n = self.cfg["n_links"]
        self.fixed_n = n
        self.refused = 0
        self._last_logged = {}
        self.model = None
        self._decoder = None
        self._built = {}  # n -> (model, law, gait): a chain that changes n back is not rebuilt
        self.pub = self.create_publisher(JointCommand, common.COMMAND_TOPIC, 10)
        # Raw: the size is checked before rclpy builds Python lists of a huge message.
        self.create_subscription(ChainState, common.STATE_TOPIC,
                                 common.guarded(self, self._on_raw_state), 10, raw=True)
        self.add_on_set_parameters_callback(
            common.guarded(self, self._on_set_parameters, parameters=True))
        if n:
            self._build(n)

    # ------------------------------------------------------------------ parameters
    def check_extra(self, name, value):
        """A node's own rule beyond its table (ModelInputError naming the problem)."""
        return value

    def _on_set_parameters(self, params):
        """Run-time changes by the start-up rules: refused with the reason, or applied (the
        law rebuilt for every chain built so far, used from the next state on)."""
        from rcl_interfaces.msg import SetParametersResult

        changed, reason = common.changes_by_rules(self.parameter_rules, self.cfg, params)
        if reason is None:
            try:
                for name, value in changed.items():
                    changed[name] = self.check_extra(name, value)
                if changed:
                    self.apply(dict(self.cfg, **changed), changed)
            except ModelInputError as exc:
                reason = str(exc)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        self.cfg.update(changed)
        if changed:
            self.get_logger().info("parameters " + ", ".join(
                f"{k}={v!r}" for k, v in changed.items()) + " applied")
        return SetParametersResult(successful=True)

    def apply(self, cfg, changed):
        """Rebuild what depends on the ``changed`` parameters (``cfg``: all new values) for
        every chain built so far; raise ModelInputError to refuse the change. Only called
        for parameters whose rule's runtime is None."""
        built = {n: (entry[0],) + tuple(self.rebuild(entry[0], entry[1], entry[2], cfg)) +
                 entry[3:] for n, entry in self._built.items()}  # (all, before any is used)
        self._built = built
        if self.model is not None:
            self._build(self.model.n)

    def rebuild(self, model, law, gait, cfg):
        """(law, gait) for ``model`` with the parameters ``cfg``."""
        return law, gait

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
            # (the wind at the head: appended, so that the state's velocity can be taken
            # relative to the air)
            index = np.r_[index, np.arange(lay["wind_velocity"].start,
                                           lay["wind_velocity"].stop)]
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
        xw = values[self._state_index]
        if not np.all(np.isfinite(xw)):
            return self._refuse("state", "state contains NaN or infinite values")
        self.publish_command(sec, nanosec, sec + nanosec * 1e-9, air_relative(xw[:-3], xw[-3:]))

    def publish_command(self, sec, nanosec, t, x):
        """The law's command for the state ``x`` (air-relative) at time ``t`` (s), stamped
        (sec, nanosec), published (a non-finite one refused)."""
        arrays = self.values(t, x)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return self._refuse("law", "the law gives a non-finite command for this state")
        self.pub.publish(self._encoder.encode(sec, nanosec, *arrays))
        self.after_command(sec, nanosec)

    def after_command(self, sec, nanosec):
        """Called after each command (stamp sec, nanosec) is published; a law's own topics."""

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
        try:
            # (make_state checks the array lengths against n_links and finiteness)
            w = msg.wind_velocity
            wind = np.array([w.x, w.y, w.z])
            if not np.all(np.isfinite(wind)):
                raise ModelInputError("wind_velocity contains NaN or infinite values")
            x = air_relative(common.state_from_msg(self.model, msg), wind)
        except ModelInputError as exc:
            return self._refuse("state", str(exc))
        self.publish_command(msg.header.stamp.sec, msg.header.stamp.nanosec, t, x)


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
    """Equation (6): LQR plus alpha_u h sin(2 pi f t); parameters amplitude, frequency_hz
    (both applied at run time: the law is rebuilt with the same gain)."""

    #: Largest amplitude (normalised: 1 gives the library's max_effort, 0.0005 N m RMS joint
    #: torque) and frequency, Hz, the node accepts.
    MAX_AMPLITUDE = 10.0
    MAX_FREQUENCY_HZ = 20.0

    @classmethod
    def rules(cls):
        return dict(super().rules(), **{
            "amplitude": common.ParameterRule(
                0.5, "normalised torque-undulation amplitude (1 = 0.0005 N m RMS joint torque)",
                0.0, cls.MAX_AMPLITUDE),
            "frequency_hz": common.ParameterRule(1.4, "torque-undulation frequency, Hz", 0.0,
                                                 cls.MAX_FREQUENCY_HZ, "Hz")})

    def __init__(self):
        super().__init__("torque_undulation")

    def build(self, model):
        self.law = torque_undulation_controller(
            model, amplitude=float(self.cfg["amplitude"]),
            frequency_hz=float(self.cfg["frequency_hz"]))

    def rebuild(self, model, law, gait, cfg):
        from snake_glider_sim.model import LQRController

        # The same gain and fixed point: only the periodic term changes.
        return LQRController(model, law.fixed_point, law.K, law.A, law.B, law.Q, law.R,
                             amplitude=float(cfg["amplitude"]),
                             frequency_hz=float(cfg["frequency_hz"]),
                             max_effort=law.max_effort), gait


class KinematicGaitNode(ControllerNode):
    """Equation (7) as position commands (joint angles, rates and accelerations); parameters
    frequency_hz, amplitude_rad, link1_in_wave (applied at run time: the wave is rebuilt, the
    next command is of the new wave at the state's time).

    ``command_interface`` ``joint_trajectory`` (default): for each state a
    trajectory_msgs/JointTrajectory on ``joint_trajectory`` stamped with the state's time,
    points every ``trajectory_step_s`` from the state's time to ``trajectory_horizon_s``
    ahead, which the simulator samples at its periods (a late answer costs nothing while the
    trajectory lasts); its first point is the state's command, so a lockstep glide is the
    same as with ``joint_command`` (one JointCommand per state)."""

    mode = JointCommand.MODE_POSITION
    #: Largest gait frequency the node accepts, Hz (the simulator's passive gait: 0.01..20).
    MAX_FREQUENCY_HZ = 20.0
    INTERFACES = ("joint_trajectory", "joint_command")

    @classmethod
    def rules(cls):
        restart = "cannot change at run time; restart the controller with the new value"
        return dict(super().rules(), **{
            "frequency_hz": common.ParameterRule(1.6, "travelling-wave frequency, Hz", 0.0,
                                                 cls.MAX_FREQUENCY_HZ, "Hz"),
            "amplitude_rad": common.ParameterRule(float(np.pi / 2), "wave amplitude A, rad "
                                                  "(pi/2 in the paper)", 0.0, float(np.pi),
                                                  "rad"),
            "link1_in_wave": common.ParameterRule(False, "link 1 takes part in the wave"),
            "command_interface": common.ParameterRule(
                "joint_trajectory", "joint_trajectory (timed points ahead, ros2_control's "
                "convention) or joint_command (one command per state)",
                choices=cls.INTERFACES, runtime=restart),
            "trajectory_horizon_s": common.ParameterRule(
                0.3, "how far ahead each trajectory reaches, s of sim time", 0.0, 10.0, "s",
                runtime=restart),
            "trajectory_step_s": common.ParameterRule(
                0.05, "time between two trajectory points, s", 0.001, 10.0, "s",
                runtime=restart)})

    def __init__(self):
        super().__init__("kinematic_gait")
        if self.cfg["command_interface"] == "joint_trajectory":
            from trajectory_msgs.msg import JointTrajectory

            step, horizon = self.cfg["trajectory_step_s"], self.cfg["trajectory_horizon_s"]
            count = 1 + int(math.ceil(horizon / step - 1e-9))
            if count > MAX_TRAJECTORY_POINTS:
                raise ModelInputError(
                    f"trajectory_horizon_s / trajectory_step_s gives {count} points per "
                    f"trajectory, more than {MAX_TRAJECTORY_POINTS}")
            self.ahead_s = step * np.arange(count)
            self.trajectory_pub = self.create_publisher(JointTrajectory,
                                                        common.TRAJECTORY_TOPIC, 10)
            self._trajectory_encoders = {}

    def build(self, model):
        self.gait = self._gait(model, self.cfg)

    @staticmethod
    def _gait(model, cfg):
        return TravellingWaveGait(model.n, float(cfg["frequency_hz"]),
                                  float(cfg["amplitude_rad"]), bool(cfg["link1_in_wave"]))

    def rebuild(self, model, law, gait, cfg):
        return law, self._gait(model, cfg)

    def values(self, t, x):
        """Joint angles, rates and accelerations (rad, rad/s, rad/s^2) of eq. (7) at t (s)."""
        th, thd, thdd = self.gait(t)
        L = self.model.joint_matrix
        return L @ th, L @ thd, L @ thdd

    def publish_command(self, sec, nanosec, t, x):
        if self.cfg["command_interface"] == "joint_command":
            return super().publish_command(sec, nanosec, t, x)
        # (point by point, the first at t itself: the same numbers as the state's command)
        arrays = [np.array(a) for a in zip(*(self.values(t + dt, x) for dt in self.ahead_s))]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return self._refuse("law", "the law gives a non-finite command for this state")
        enc = self._trajectory_encoders.get(self.model.n)
        if enc is None:
            enc = self._trajectory_encoders[self.model.n] = common.TrajectoryEncoder(
                self.model.joint_names, self.ahead_s)
        self.trajectory_pub.publish(enc.encode(sec, nanosec, *arrays))
        self.after_command(sec, nanosec)


class HeadingNode(ControllerNode):
    """The heading law of snake_glider_sim.model.heading (HeadingController: LQR about the
    fixed point plus torque undulation switched by the heading error, law ``undulation``; or
    the LQR with a yaw term, law ``yaw_feedback``), toward a goal heading.

    Heading (model.heading): atan2(V_Y, V_X) of the centre-of-mass velocity, inertial frame,
    counter-clockwise seen from above. Goal: parameter ``goal_heading_deg`` (start-up and run
    time) and topic ``heading_goal`` (std_msgs/Float64, **radians**), both in the frame of
    ``goal_frame``: ``initial`` (the default, as ``glide --goal-deg``: relative to the
    heading of the first state after the controller starts or the simulator resets: "turn
    by") or ``absolute`` (the heading itself). The
    last one received counts. Publishes ``heading_status`` (snake_glider_msgs/HeadingStatus,
    absolute angles, rad) with each command, stamped with the state's time.
    """

    min_links = 3
    #: Largest |goal| accepted, rad (deg for the parameter: the same angle); beyond it a
    #: float keeps too few digits below one turn to wrap it meaningfully.
    MAX_GOAL_RAD = 1.0e6
    GOAL_TOPIC = "heading_goal"
    STATUS_TOPIC = "heading_status"
    FRAMES = ("initial", "absolute")

    @classmethod
    def rules(cls):
        from snake_glider_sim.model.heading import LAWS

        def restart(name):
            return (f"{name} cannot change at run time; restart the heading controller with "
                    "the new value")

        return dict(super().rules(), **{
            "goal_heading_deg": common.ParameterRule(
                0.0, "goal heading, deg, in the frame of goal_frame (applied at once)"),
            "goal_frame": common.ParameterRule("initial", "'initial' (relative to the first "
                                               "heading, as glide --goal-deg) or 'absolute'",
                                               choices=cls.FRAMES,
                                               runtime=restart("goal_frame")),
            "law": common.ParameterRule("undulation", "heading law", choices=tuple(LAWS),
                                        runtime=restart("law")),
            "settle_s": common.ParameterRule(3.0, "settling time of the heading law, s", 1e-3,
                                             1e4, "s", runtime=restart("settle_s")),
            "on_band_deg": common.ParameterRule(5.0, "on-heading band, deg", 0.01, 90.0, "deg",
                                                runtime=restart("on_band_deg"))})

    def __init__(self):
        self.law = None
        self._goal_deg = None
        self._h0 = None          # heading of the first state of this run (goal_frame initial)
        self._t_last = None
        self._law_now = None
        self.goals_refused = 0
        self._goal_logged = -math.inf
        super().__init__("heading")
        self._take_cfg()
        from std_msgs.msg import Float64

        from snake_glider_msgs.msg import HeadingStatus

        self._status_type = HeadingStatus
        self.status_pub = self.create_publisher(HeadingStatus, self.STATUS_TOPIC, 10)
        self.create_subscription(Float64, self.GOAL_TOPIC,
                                 common.guarded(self, self._on_goal), 10)
        from diagnostic_msgs.msg import DiagnosticArray

        self._reported = (False, False)  # (long_way, blocked) last logged
        self.diag_pub = self.create_publisher(DiagnosticArray, common.DIAGNOSTICS_TOPIC, 10)
        self.create_timer(1.0, common.guarded(self, self._publish_diagnostics))
        self.get_logger().info(
            f"heading: law {self.law_name}, goal {self._goal_deg:g} deg "
            f"({self.goal_frame}), goal topic '{self.GOAL_TOPIC}' (std_msgs/Float64, rad)")

    # ------------------------------------------------------------------ parameters
    def _take_cfg(self):
        """The start-up parameters (checked by the rules) as attributes."""
        if self._goal_deg is None:
            self._goal_deg = float(self.cfg["goal_heading_deg"])
        self.goal_frame = self.cfg["goal_frame"]
        self.law_name = self.cfg["law"]
        self.settle_s = float(self.cfg["settle_s"])
        self.on_band_deg = float(self.cfg["on_band_deg"])

    def check_extra(self, name, value):
        if name == "goal_heading_deg":
            return self._check_goal(value, "parameter goal_heading_deg", "deg")
        return value

    def _check_goal(self, value, what, unit):
        limit = self.MAX_GOAL_RAD if unit == "rad" else math.degrees(self.MAX_GOAL_RAD)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ModelInputError(f"{what} must be a number ({unit}), got {value!r}"[:200])
        if not math.isfinite(value) or abs(value) > limit:
            raise ModelInputError(f"{what} must be finite and within +-{limit:g} {unit}, "
                                  f"got {value!r}")
        return float(value)

    def apply(self, cfg, changed):
        if "goal_heading_deg" in changed:
            self._set_goal_deg(changed["goal_heading_deg"], "parameter goal_heading_deg")

    # ------------------------------------------------------------------ goal
    def _on_goal(self, msg):
        try:
            goal = self._check_goal(msg.data, f"{self.GOAL_TOPIC} (std_msgs/Float64)", "rad")
        except ModelInputError as exc:
            self.goals_refused += 1
            now = time.monotonic()
            if now - self._goal_logged >= self.LOG_EVERY_S:
                self._goal_logged = now
                self.get_logger().error(f"goal refused: {exc}; the goal stays "
                                        f"{self._goal_deg:g} deg [{self.goals_refused} refused "
                                        "so far]")
            return
        self._set_goal_deg(math.degrees(goal), f"topic {self.GOAL_TOPIC}")

    def _set_goal_deg(self, goal_deg, source):
        self._goal_deg = goal_deg
        self._apply_goal()
        self.get_logger().info(f"goal heading {goal_deg:g} deg ({self.goal_frame}) from "
                               f"{source}")

    def _apply_goal(self):
        """Give the law the absolute goal (goal_frame initial: once the first heading is
        known)."""
        if self.law is None:
            return
        if self.goal_frame == "initial":
            if self._h0 is None:
                return  # (applied at the first state)
            self.law.set_goal(self._h0 + math.radians(self._goal_deg))
        else:
            self.law.set_goal(math.radians(self._goal_deg))

    # ------------------------------------------------------------------ the law
    def build(self, model):
        from snake_glider_sim.model.heading import HeadingController

        self._take_cfg()
        self.law = HeadingController(model, law=self.law_name, settle_s=self.settle_s,
                                     on_band_rad=math.radians(self.on_band_deg))
        self._h0 = None
        self._apply_goal()

    def values(self, t, x):
        """(joint torques, N m,) of the heading law at (t, x)."""
        from snake_glider_sim.model.heading import heading

        if self.law is not self._law_now or (self._t_last is not None
                                             and t < self._t_last - 1e-9):
            # A new chain, or the simulator was reset (its time went back): a new run.
            self._law_now = self.law
            self.law.reset()
            self._h0 = None
        if self._h0 is None:
            self._h0 = float(heading(self.model, x))
            self._apply_goal()
        self._t_last = t
        return (np.asarray(self.law(t, x), dtype=float),)

    def after_command(self, sec, nanosec):
        st = self.law.status()
        msg = self._status_type()
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(sec), int(nanosec)
        msg.turning = bool(st.turning)
        msg.direction = int(st.direction)
        msg.heading = float(st.heading_rad)
        msg.goal_heading = float(st.goal_heading_rad)
        msg.heading_error = float(st.heading_error_rad)
        msg.amplitude = float(getattr(st, "amplitude", 0.0))
        msg.frequency_hz = float(getattr(st, "frequency_hz", 0.0))
        msg.long_way = bool(st.long_way)
        msg.blocked = bool(st.blocked)
        now = (msg.long_way, msg.blocked)
        if now != self._reported:  # (logged first: whoever sees the status finds the line)
            self._reported = now
            self._log_reach(st)
        self.status_pub.publish(msg)

    def _turn_words(self):
        """The directions ('left', 'right') that law undulation has no input for."""
        if self.law_name != "undulation":
            return []
        return [{1: "left", -1: "right"}[d] for d in (1, -1) if not self.law.turns.get(d)]

    def _log_reach(self, st):
        """A goal this chain cannot turn towards the short way, said once when it starts."""
        err = math.degrees(st.heading_error_rad)
        side = "left" if err > 0 else "right"
        missing = " or ".join(self._turn_words()) or "that way"
        if st.long_way:
            self.get_logger().warning(
                f"goal {math.degrees(st.goal_heading_rad):.1f} deg is {abs(err):.1f} deg to "
                f"the {side}, but this chain has no input that turns it {missing}: turning "
                f"{'left' if st.direction > 0 else 'right'} the long way round "
                f"({360.0 - abs(err):.1f} deg)")
        elif st.blocked:
            self.get_logger().warning(
                f"goal {math.degrees(st.goal_heading_rad):.1f} deg is {abs(err):.1f} deg to "
                f"the {side}, but this chain has no input that turns it {missing} (the long "
                f"way is taken only beyond {math.degrees(self.law.long_way_band_rad):g} deg): "
                "holding the heading, goal not reached")

    def _publish_diagnostics(self):
        """1 Hz (wall): the heading law's state; WARN while the goal cannot be reached the
        short way (HeadingStatus long_way / blocked)."""
        if self.law is None:
            return
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        st = self.law.status()
        d = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: heading",
                             hardware_id="snake_glider_control")
        if st.blocked:
            d.level, d.message = DiagnosticStatus.WARN, "goal not reachable: holding"
        elif st.long_way:
            d.level, d.message = DiagnosticStatus.WARN, "turning the long way round"
        else:
            d.level = DiagnosticStatus.OK
            d.message = "turning" if st.turning else "holding"
        values = {"law": self.law_name, "goal_frame": self.goal_frame,
                  "heading_deg": f"{math.degrees(st.heading_rad):.2f}",
                  "goal_heading_deg": f"{math.degrees(st.goal_heading_rad):.2f}",
                  "heading_error_deg": f"{math.degrees(st.heading_error_rad):.2f}",
                  "direction": st.direction, "long_way": st.long_way, "blocked": st.blocked,
                  "cannot_turn": ",".join(self._turn_words()) or "none",
                  "goals_refused": self.goals_refused}
        d.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self.diag_pub.publish(DiagnosticArray(status=[d]))


def lqr_main(argv=None):
    return common.run_node(LQRNode, argv)


def torque_undulation_main(argv=None):
    return common.run_node(TorqueUndulationNode, argv)


def kinematic_gait_main(argv=None):
    return common.run_node(KinematicGaitNode, argv)


def heading_main(argv=None):
    return common.run_node(HeadingNode, argv)
