"""The base of the controller nodes (snake_glider_control.controllers, .heading_node): one
``joint_command`` per ``state``, stamped with that state's time (so a lockstep simulator can
advance).

The controller law comes from the model library; a node only moves numbers between messages
and that law. Joints are addressed by name. In wind the laws are given the state relative to
the air (the state message's ``wind_velocity`` subtracted from the body velocity), as the
library's simulate does by default: the fixed point is an equilibrium relative to the air.
"""
from __future__ import annotations

import math
import time

import numpy as np
from rclpy.node import Node
from snake_glider_msgs.msg import ChainState, JointCommand

from snake_glider_sim.model import ChainModel, ModelInputError
from snake_glider_sim.model.chain import air_relative
from snake_glider_sim.ros import cdr, names, parameters, runtime
from snake_glider_sim.ros.hot_loop import HotLoop


class ControllerNode(Node):
    """Base: lazily builds the law for the n_links of the first state (or the parameter).

    A state message never ends the node: one that is too large, names an n_links this law
    cannot serve, has arrays that do not match its n_links or non-finite numbers is refused
    and logged (at most every 5 s); any other exception in the callback is logged and
    counted (runtime.guarded)."""

    mode = JointCommand.MODE_EFFORT
    min_links = 2
    #: Largest serialized state accepted, bytes: a ChainState of MAX_LINKS links is ~25 kB
    #: (n+1 points and n forces of 24 bytes, seven float64 arrays of ~n, n-1 names).
    MAX_STATE_BYTES = 1024 + names.MAX_LINKS * 400

    #: Reason given when a parameter that cannot change at run time is set.
    RESTART = "cannot change at run time; restart the controller with the new value"

    @classmethod
    def rules(cls):
        """The node's parameters (parameters.ParameterRule): the same rules check start-up
        values, params files and set_parameters. Subclasses add their own."""
        return {"n_links": parameters.ParameterRule(
            0, "number of links the law is built for (0: from the first state message)",
            cls.min_links, names.MAX_LINKS, zero="from the state",
            runtime="n_links " + cls.RESTART + " (0: take it from the state)")}

    def __init__(self, name):
        super().__init__(name)
        self.callback_errors = 0
        self.parameter_rules = self.rules()
        self.cfg = parameters.declare_rules(self, self.parameter_rules)
        for name_, value in self.cfg.items():
            self.cfg[name_] = self.check_extra(name_, value)
        n = self.cfg["n_links"]
        self.fixed_n = n
        self.refused = 0
        self._last_logged = {}
        self.model = None
        self._decoder = None
        self._built = {}  # n -> (model, law, gait): a chain that changes n back is not rebuilt
        self.pub = self.create_publisher(JointCommand, names.COMMAND_TOPIC, 10)
        # Raw: the size is checked before rclpy builds Python lists of a huge message. Taken
        # by the node's own wait loop, not the executor's (ros/hot_loop.py: the lockstep
        # glide's pace is set by this reception and the simulator's of the command).
        self.hot_loop = HotLoop(self)
        self.hot_loop.active = True
        on_state = runtime.guarded(self, self._on_raw_state)
        self.hot_loop.add(self.create_subscription(
            ChainState, names.STATE_TOPIC, on_state, 10, raw=True,
            callback_group=self.hot_loop.group), on_state)
        self.add_on_set_parameters_callback(
            runtime.guarded(self, self._on_set_parameters, parameters=True))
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

        changed, reason = parameters.changes_by_rules(self.parameter_rules, self.cfg, params)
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
            # writes them (cdr.StateEncoder); anything else takes the general path.
            decoder = cdr.StateEncoder(n, model.joint_names)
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
            encoder = cdr.CommandEncoder(model.joint_names,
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
                                f"{names.MAX_LINKS} links ({self.MAX_STATE_BYTES} bytes)")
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
        if not self.min_links <= n <= names.MAX_LINKS:
            return self._refuse("n_links", f"n_links={n}: {self.get_name()} needs "
                                f"{self.min_links}..{names.MAX_LINKS}")
        if self.model is None or n != self.model.n:
            if self.fixed_n:
                return self._refuse("n_links", f"n_links={n}, this controller's parameter "
                                    f"n_links is {self.fixed_n}")
            try:
                if self.model is not None:
                    self.get_logger().warning(f"state has n_links={n}, this controller was "
                                              f"built for {self.model.n}; rebuilding")
                self._build(n)
            except (ModelInputError, ValueError, np.linalg.LinAlgError) as exc:
                return self._refuse("law", f"cannot build the law for n_links={n}: {exc}")
        t = cdr.msg_to_time(msg.header.stamp)
        try:
            # (make_state checks the array lengths against n_links and finiteness)
            w = msg.wind_velocity
            wind = np.array([w.x, w.y, w.z])
            if not np.all(np.isfinite(wind)):
                raise ModelInputError("wind_velocity contains NaN or infinite values")
            x = air_relative(cdr.state_from_msg(self.model, msg), wind)
        except ModelInputError as exc:
            return self._refuse("state", str(exc))
        self.publish_command(msg.header.stamp.sec, msg.header.stamp.nanosec, t, x)
