"""The heading controller node: ``ros2 run snake_glider_control heading`` (the law:
snake_glider_sim.model.heading_controller)."""
from __future__ import annotations

import math
import time

import numpy as np

from snake_glider_sim.model import ModelInputError
from snake_glider_sim.ros import names, parameters, runtime

from .controller_node import ControllerNode


class HeadingNode(ControllerNode):
    """The heading law of snake_glider_sim.model.heading_controller (HeadingController: LQR
    about the fixed point plus torque undulation switched by the heading error, law
    ``undulation``; or the LQR with a yaw term, law ``yaw_feedback``), toward a goal heading.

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
        from snake_glider_sim.model.heading_controller import LAWS

        def restart(name):
            return (f"{name} cannot change at run time; restart the heading controller with "
                    "the new value")

        return dict(super().rules(), **{
            "goal_heading_deg": parameters.ParameterRule(
                0.0, "goal heading, deg, in the frame of goal_frame (applied at once)"),
            "goal_frame": parameters.ParameterRule("initial", "'initial' (relative to the first "
                                                   "heading, as glide --goal-deg) or 'absolute'",
                                                   choices=cls.FRAMES,
                                                   runtime=restart("goal_frame")),
            "law": parameters.ParameterRule("undulation", "heading law", choices=tuple(LAWS),
                                            runtime=restart("law")),
            "settle_s": parameters.ParameterRule(3.0, "settling time of the heading law, s", 1e-3,
                                                 1e4, "s", runtime=restart("settle_s")),
            "on_band_deg": parameters.ParameterRule(5.0, "on-heading band, deg", 0.01, 90.0, "deg",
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
                                 runtime.guarded(self, self._on_goal), 10)
        from diagnostic_msgs.msg import DiagnosticArray

        self._reported = (False, False)  # (long_way, blocked) last logged
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS_TOPIC, 10)
        self.create_timer(1.0, runtime.guarded(self, self._publish_diagnostics))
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
        from snake_glider_sim.model.heading_controller import HeadingController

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


def main(argv=None):
    return runtime.run_node(HeadingNode, argv)
