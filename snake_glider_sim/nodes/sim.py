"""The simulator node: ``ros2 run snake_glider_sim sim``.

Each timer tick advances the model by one publish period (``1 / rate_hz`` of sim time, in
fixed RK4 steps of ``step_dt`` s) and publishes the state. Like turtlesim it knows nothing
of who commands it: commands arrive on ``joint_command`` and are held (zero-order hold)
until the next one or until the watchdog fires.

Topics (relative names): publishes ``state`` (snake_glider_msgs/ChainState),
``joint_states`` (sensor_msgs/JointState), ``/clock`` (rosgraph_msgs/Clock); subscribes
``joint_command`` (snake_glider_msgs/JointCommand). Services: ``reset``
(snake_glider_msgs/Reset), ``pause`` and ``resume`` (std_srvs/Trigger), ``step``
(snake_glider_msgs/Step). Parameters: see README.
"""
from __future__ import annotations

import math
import time

import numpy as np

from . import common  # noqa: F401  (environment defaults before rclpy is imported)

import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402

from geometry_msgs.msg import Point, Vector3  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from snake_glider_msgs.msg import ChainState, JointCommand  # noqa: E402
from snake_glider_msgs.srv import Reset, Step  # noqa: E402

from snake_glider_sim.model import (ChainModel, ModelInputError, Parameters,  # noqa: E402
                                    TravellingWaveGait, initial_state)
from snake_glider_sim.model.simulate import (DIVERGENCE_ANGLE_DEG,  # noqa: E402
                                             passive_initial_state, rk4_step)

#: Parameters: name -> (default, description). Validated in _validate.
PARAMETERS = {
    "n_links": (3, "number of links (>= 2)"),
    "rate_hz": (100.0, "state publish rate in sim time, Hz (> 0)"),
    "step_dt": (0.001, "fixed RK4 integration step, s (> 0, <= 1/rate_hz)"),
    "real_time_factor": (1.0, "sim seconds per wall second; 0 = as fast as possible"),
    "wait_for_command": (True, "hold the initial state (time stopped) until the first command"),
    "min_subscribers": (0, "publish nothing until the state topic has this many subscribers"),
    "end_time_s": (0.0, "stop integrating and publishing at this sim time, s (0: never)"),
    "lockstep": (False, "wait for a command stamped with the current state before each step"),
    "command_mode": ("effort", "'effort' (joint torques) or 'position' (prescribed shape)"),
    "command_timeout_s": (0.5, "watchdog: wall seconds without a command before the safe state"),
    "max_effort": (0.05, "|joint torque| limit, N m; larger commands are clamped"),
    "initial_condition": ("perturbed", "'perturbed', 'fixed_point' or 'passive' (fig. 8D)"),
    "phi_i_deg": (30.0, "initial roll offset of link 1 from the fixed point, deg"),
    "psi_i_deg": (40.0, "initial pitch offset of link 1 from the fixed point, deg"),
    "velocity_deviation": (0.02, "initial velocity scale - 1 (0.02 = 2 %)"),
    "passive_frequency_hz": (1.6, "gait frequency for the 'passive' initial shape, Hz"),
    "divergence_deg": (DIVERGENCE_ANGLE_DEG, "|phi| or |psi| at which the chain has toppled"),
    "on_divergence": ("freeze", "'freeze' (stop integrating) or 'reset'"),
    "rerun_rrd": ("", "log the run live to this Rerun .rrd file (empty: off)"),
    "coefficient_file": ("", "CSV of aoa_deg, cl, cd (empty: Holden et al. 2014 Re 13000)"),
    "publish_clock": (True, "publish sim time on /clock; false for a second simulator on the "
                            "same domain, which then relies on another sim's clock or none"),
}


class SimNode(Node):
    def __init__(self):
        super().__init__("sim")
        for name, (default, desc) in PARAMETERS.items():
            self.declare_parameter(name, default)
        self.cfg = self._validate({name: self.get_parameter(name).value for name in PARAMETERS})
        self._params = self._make_params(self.cfg["coefficient_file"])
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.state_pub = self.create_publisher(ChainState, common.STATE_TOPIC, 10)
        self.joint_pub = self.create_publisher(JointState, common.JOINT_STATES_TOPIC, 10)
        # One /clock per domain: a second simulator must not publish it (two clocks jump).
        self.clock_pub = (self.create_publisher(Clock, common.CLOCK_TOPIC, 10)
                          if self.cfg["publish_clock"] else None)
        self.create_subscription(JointCommand, common.COMMAND_TOPIC, self._on_command, 10)
        self.create_service(Reset, "reset", self._on_reset)
        self.create_service(Trigger, "pause", self._on_pause)
        self.create_service(Trigger, "resume", self._on_resume)
        self.create_service(Step, "step", self._on_step)

        self._rerun = None
        if self.cfg["rerun_rrd"]:
            import rerun as rr

            from .replay import send_blueprint

            self._rerun = rr.RecordingStream("snake_glider_sim")
            self._rerun.save(self.cfg["rerun_rrd"])
            send_blueprint(self._rerun)
            self._rerun_trail = []
        from diagnostic_msgs.msg import DiagnosticArray

        self.diag_pub = self.create_publisher(DiagnosticArray, common.DIAGNOSTICS_TOPIC, 10)
        self.refused = {kind: 0 for kind in self.REFUSALS}
        self._warned = set()
        self.accepted = 0
        self.watchdog_trips = 0
        self.create_timer(1.0, self._publish_diagnostics)  # wall time, like diagnostic_updater
        self.paused = False
        self.published = 0
        self._last_publish_wall = -math.inf
        self.finished = False
        self.reset_simulation(self.cfg["n_links"], self.cfg["initial_condition"])
        self._timer = None
        self._start_timer()
        self.get_logger().info(
            f"sim: n_links={self.model.n}, {self.cfg['rate_hz']:g} Hz, "
            f"step {self.cfg['step_dt'] * 1e3:g} ms, mode {self.cfg['command_mode']}, "
            f"real-time factor {self.cfg['real_time_factor']:g}"
            f"{', lockstep' if self.cfg['lockstep'] else ''}")

    # ------------------------------------------------------------------ configuration
    @staticmethod
    def _validate(cfg):
        def positive(name):
            v = cfg[name]
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ModelInputError(f"parameter {name} must be a positive number, got {v!r}")

        if not isinstance(cfg["n_links"], int) or cfg["n_links"] < 2:
            raise ModelInputError(f"parameter n_links must be an integer >= 2, "
                                  f"got {cfg['n_links']!r}")
        for name in ("rate_hz", "step_dt", "command_timeout_s", "max_effort", "divergence_deg"):
            positive(name)
        if not isinstance(cfg["min_subscribers"], int) or cfg["min_subscribers"] < 0:
            raise ModelInputError("parameter min_subscribers must be an integer >= 0")
        if not isinstance(cfg["end_time_s"], (int, float)) or not cfg["end_time_s"] >= 0:
            raise ModelInputError("parameter end_time_s must be >= 0 (0: never)")
        rtf = cfg["real_time_factor"]
        if not isinstance(rtf, (int, float)) or not math.isfinite(rtf) or rtf < 0:
            raise ModelInputError(f"parameter real_time_factor must be >= 0 (0 = as fast as "
                                  f"possible), got {rtf!r}")
        if cfg["step_dt"] > 1.0 / cfg["rate_hz"] + 1e-12:
            raise ModelInputError(f"parameter step_dt ({cfg['step_dt']} s) must not exceed the "
                                  f"publish period 1/rate_hz ({1.0 / cfg['rate_hz']} s)")
        choices = {"command_mode": ("effort", "position"),
                   "initial_condition": ("perturbed", "fixed_point", "passive"),
                   "on_divergence": ("freeze", "reset")}
        for name, allowed in choices.items():
            if cfg[name] not in allowed:
                raise ModelInputError(f"parameter {name} must be one of {allowed}, "
                                      f"got {cfg[name]!r}")
        for name in ("phi_i_deg", "psi_i_deg", "velocity_deviation", "passive_frequency_hz"):
            v = cfg[name]
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ModelInputError(f"parameter {name} must be a finite number, got {v!r}")
        return dict(cfg)

    @staticmethod
    def _make_params(path):
        if not path:
            return Parameters()
        from snake_glider_sim.model import CoefficientTable

        return Parameters(coefficient_table=CoefficientTable.from_csv(path))

    def _on_set_parameters(self, params):
        new = dict(self.cfg)
        for p in params:
            if p.name not in PARAMETERS:
                continue
            new[p.name] = p.value
        try:
            new = self._validate(new)
            if new["coefficient_file"] != self.cfg["coefficient_file"]:
                self._params = self._make_params(new["coefficient_file"])
        except ModelInputError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        restart_timer = (new["rate_hz"], new["real_time_factor"]) != \
            (self.cfg["rate_hz"], self.cfg["real_time_factor"])
        self.cfg = new
        if restart_timer:
            self._start_timer()
        return SetParametersResult(successful=True)

    def _start_timer(self):
        if self._timer is not None:
            self.destroy_timer(self._timer)
        period = 1.0 / self.cfg["rate_hz"]
        rtf = self.cfg["real_time_factor"]
        wall = period / rtf if rtf > 0 else 0.0
        self._timer = self.create_timer(max(wall, 1e-5), self._on_timer)

    # ------------------------------------------------------------------ simulation state
    def reset_simulation(self, n_links, initial_condition, phi_i_deg=None, psi_i_deg=None,
                         velocity_deviation=None):
        cfg = self.cfg
        model = ChainModel(n_links, self._params)
        if initial_condition == "passive":
            gait = TravellingWaveGait(n_links, cfg["passive_frequency_hz"])
            x = passive_initial_state(model, gait)
            fp = None
        else:
            fp = model.fixed_point()
            if initial_condition == "fixed_point":
                x = fp.state.copy()
            else:
                x = initial_state(
                    model, fp,
                    cfg["phi_i_deg"] if phi_i_deg is None else phi_i_deg,
                    cfg["psi_i_deg"] if psi_i_deg is None else psi_i_deg,
                    cfg["velocity_deviation"] if velocity_deviation is None
                    else velocity_deviation)
        self.model = model
        self.x = x
        self.t = 0.0
        self.steps = 0
        self.status = ChainState.STATUS_RUNNING
        self.effort = np.zeros(model.n_joints)
        s = model.slices
        self.shape_cmd = (x[s["theta"]].copy(), x[s["theta_dot"]].copy(),
                          np.zeros(model.n_joints))
        self.last_command_wall = None
        self.last_command_stamp = -math.inf
        self.watchdog_tripped = False
        self.joint_index = {name: i for i, name in enumerate(model.joint_names)}

    # ------------------------------------------------------------------ commands
    #: Kinds of refused (or clamped) commands, counted on the diagnostics topic.
    REFUSALS = ("wrong_joint_count", "unknown_joint_names", "non_finite", "wrong_mode",
                "out_of_order_stamp", "effort_clamped")

    def _refuse(self, kind, detail):
        """Count a bad command; log each kind once (then only on the diagnostics topic)."""
        self.refused[kind] += 1
        if kind not in self._warned:
            self._warned.add(kind)
            verb = "clamped" if kind == "effort_clamped" else "refused"
            self.get_logger().warning(f"command {verb} ({kind}): {detail}; further ones are "
                                      f"counted on '{common.DIAGNOSTICS_TOPIC}', not logged")

    def _on_command(self, msg):
        n_j = self.model.n_joints
        names = list(msg.joint_names)
        if len(names) != n_j:
            return self._refuse("wrong_joint_count",
                                f"{len(names)} joint names for {n_j} joints")
        if sorted(names) != sorted(self.model.joint_names):
            return self._refuse("unknown_joint_names",
                                f"joint names {names} are not {list(self.model.joint_names)}")
        want = JointCommand.MODE_EFFORT if self.cfg["command_mode"] == "effort" \
            else JointCommand.MODE_POSITION
        if msg.mode != want:
            return self._refuse("wrong_mode", f"mode {msg.mode} while the simulator is in "
                                              f"'{self.cfg['command_mode']}' mode")
        order = [self.joint_index[name] for name in names]
        if msg.mode == JointCommand.MODE_EFFORT:
            arrays = [np.asarray(msg.effort, dtype=float)]
        else:
            arrays = [np.asarray(a, dtype=float) for a in
                      (msg.position, msg.velocity, msg.acceleration)]
        if any(a.size != n_j for a in arrays):
            return self._refuse("wrong_joint_count", "value arrays must hold one value per "
                                "joint (position mode: position, velocity and acceleration)")
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return self._refuse("non_finite", "NaN or infinite values")
        stamp = common.msg_to_time(msg.header.stamp)
        if stamp < self.last_command_stamp - 1e-9:
            return self._refuse("out_of_order_stamp", f"stamp {stamp:.3f} s is older than the "
                                f"last accepted command ({self.last_command_stamp:.3f} s)")
        if msg.mode == JointCommand.MODE_EFFORT:
            limit = self.cfg["max_effort"]
            values = arrays[0]
            if np.any(np.abs(values) > limit):
                self._refuse("effort_clamped", f"|effort| above max_effort = {limit:g} N m")
            effort = np.empty(n_j)
            effort[order] = np.clip(values, -limit, limit)
            self.effort = effort
        else:
            q, qd, qdd = (np.empty(n_j) for _ in range(3))
            q[order], qd[order], qdd[order] = arrays
            m = self.model
            self.shape_cmd = (m.shape_from_joint_positions(q), m.shape_from_joint_positions(qd),
                              m.shape_from_joint_positions(qdd))
        self.accepted += 1
        self.last_command_wall = time.monotonic()
        # Capped at the simulation time: a command still in flight from before a reset
        # (stamped ahead of the restarted clock) must not make every later one look old.
        self.last_command_stamp = max(self.last_command_stamp, min(stamp, self.t))
        if self.watchdog_tripped:
            self.get_logger().info("commands resumed")
            self.watchdog_tripped = False

    def _publish_diagnostics(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        st = DiagnosticStatus()
        # Fully qualified name (namespace included): two robots' statuses stay apart on the
        # shared /diagnostics.
        st.name = f"{self.get_fully_qualified_name()}: commands"
        st.hardware_id = "snake_glider_sim"
        bad = sum(self.refused.values())
        st.level = DiagnosticStatus.WARN if (bad or self.watchdog_tripped) else DiagnosticStatus.OK
        st.message = ("watchdog: no commands, joints in the safe state" if self.watchdog_tripped
                      else f"{bad} commands refused or clamped" if bad else "ok")
        values = {"accepted": self.accepted, **self.refused,
                  "watchdog_trips": self.watchdog_trips,
                  "status": {0: "running", 1: "diverged", 2: "paused", 3: "failed"}[self.status],
                  "sim_time_s": f"{self.t:.3f}", "published_states": self.published}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = common.time_to_msg(self.t)
        arr.status = [st]
        self.diag_pub.publish(arr)

    def _watchdog(self):
        if self.last_command_wall is None:
            return
        if time.monotonic() - self.last_command_wall > self.cfg["command_timeout_s"]:
            if not self.watchdog_tripped:
                self.watchdog_trips += 1
                self.get_logger().warning(
                    f"no command for {self.cfg['command_timeout_s']:g} s: "
                    + ("joint torques set to zero (limp joints)"
                       if self.cfg["command_mode"] == "effort"
                       else "holding the last shape"))
                self.watchdog_tripped = True
            self._apply_safe_state()

    def _apply_safe_state(self):
        self.effort = np.zeros(self.model.n_joints)
        th, _, _ = self.shape_cmd
        zeros = np.zeros(self.model.n_joints)
        self.shape_cmd = (th, zeros, zeros)

    # ------------------------------------------------------------------ stepping
    def _on_timer(self):
        if self.state_pub.get_subscription_count() < self.cfg["min_subscribers"]:
            return  # nobody (or not everybody) listening yet: nothing would be recorded
        end = self.cfg["end_time_s"]
        if end > 0 and self.t >= end - 1e-9:
            if not self.finished:
                self.finished = True
                self.get_logger().info(f"run complete at t = {self.t:.3f} s: published "
                                       f"{self.published} state messages")
            return
        self._watchdog()
        if self.paused or self.status != ChainState.STATUS_RUNNING:
            if self.status != ChainState.STATUS_RUNNING:
                self.t = self._next_time(1.0 / self.cfg["rate_hz"])  # clock on, state frozen
            self.publish()
            return
        waiting = (self.cfg["wait_for_command"] and self.last_command_wall is None) or \
            (self.cfg["lockstep"] and self.last_command_stamp < self.t - 1e-9)
        if waiting:
            # A glider left alone topples: hold the state until a controller answers, and
            # repeat it (at most every 0.2 s) so that a newly started controller sees it.
            if time.monotonic() - self._last_publish_wall > 0.2:
                self.publish()
            return
        self.advance(1)
        self.publish()

    def _next_time(self, period):
        """t + period on the grid of periods (repeated addition would drift: 600000 additions
        of 1 ms miss 600 s by ~1e-8 s)."""
        return round(self.t / period + 1.0) * period

    def advance(self, periods):
        period = 1.0 / self.cfg["rate_hz"]
        n_sub = max(1, int(round(period / self.cfg["step_dt"])))
        dt = period / n_sub
        m, s = self.model, self.model.slices
        limit = math.radians(self.cfg["divergence_deg"])
        for _ in range(periods):
            x = self.x
            for _ in range(n_sub):
                if self.cfg["command_mode"] == "effort":
                    x = rk4_step(m, x, dt, tau=self.effort)
                else:
                    th, thd, thdd = self.shape_cmd
                    x = rk4_step(m, x, dt, shape=(th, thd, thdd))
                    self.shape_cmd = (x[s["theta"]].copy(), x[s["theta_dot"]].copy(), thdd)
                if not np.all(np.isfinite(x)):
                    self.status = ChainState.STATUS_FAILED
                    self.get_logger().error(f"integration failed at t = {self.t:.3f} s "
                                            "(non-finite state); state frozen")
                    return
            self.x = x
            self.t = self._next_time(period)
            self.steps += 1
            if abs(x[3]) >= limit or abs(x[4]) >= limit:
                self.get_logger().warning(
                    f"chain toppled at t = {self.t:.3f} s (|phi| or |psi| >= "
                    f"{self.cfg['divergence_deg']:g} deg)")
                if self.cfg["on_divergence"] == "reset":
                    self.reset_simulation(self.model.n, self.cfg["initial_condition"])
                else:
                    self.status = ChainState.STATUS_DIVERGED
                return

    def publish(self):
        m, x = self.model, self.x
        tel = m.telemetry(x)
        s = m.slices
        stamp = common.time_to_msg(self.t)
        msg = ChainState()
        msg.header.stamp = stamp
        msg.header.frame_id = "world"
        msg.status = ChainState.STATUS_PAUSED if (self.paused and self.status ==
                                                  ChainState.STATUS_RUNNING) else self.status
        msg.step = self.steps
        msg.n_links = m.n
        msg.joint_names = list(m.joint_names)
        msg.head_position = Point(x=x[0], y=x[1], z=x[2])
        qx, qy, qz, qw = tel.quaternion
        msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = \
            float(qx), float(qy), float(qz), float(qw)
        msg.euler = [float(v) for v in x[s["euler"]]]
        msg.roll_pitch_yaw = [float(v) for v in np.radians(tel.roll_pitch_yaw_deg)]
        msg.head_velocity = Vector3(x=x[6], y=x[7], z=x[8])
        msg.angular_velocity = Vector3(x=x[9], y=x[10], z=x[11])
        cv = tel.com_velocity
        msg.com_velocity = Vector3(x=float(cv[0]), y=float(cv[1]), z=float(cv[2]))
        msg.shape_angle = x[s["theta"]].tolist()
        msg.shape_rate = x[s["theta_dot"]].tolist()
        msg.joint_position = tel.joint_position.tolist()
        msg.joint_velocity = tel.joint_velocity.tolist()
        if self.cfg["command_mode"] == "effort":
            effort = self.effort
        else:
            effort = m.prescribed_torque(x, self.shape_cmd[2])
        msg.joint_effort = [float(v) for v in effort]
        msg.link_points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                           for p in tel.link_points]
        msg.angle_of_attack = np.radians(tel.angle_of_attack_deg).tolist()
        msg.sweep = np.radians(tel.sweep_deg).tolist()
        msg.aero_force = [Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2]))
                          for f in tel.aero_force]
        # /clock first: a use_sim_time recorder then stamps this state with its own time.
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=stamp))
        self.state_pub.publish(msg)
        if self._rerun is not None:
            from .replay import log_state

            log_state(self._rerun, msg, self._rerun_trail)
        self.published += 1
        self._last_publish_wall = time.monotonic()
        js = JointState()
        js.header = msg.header
        js.name = msg.joint_names
        js.position = msg.joint_position
        js.velocity = msg.joint_velocity
        js.effort = msg.joint_effort
        self.joint_pub.publish(js)

    def close(self):
        """Called on shutdown: say how much was published (the recorder tests compare)."""
        print(f"sim: published {self.published} state messages, last t = {self.t:.3f} s",
              flush=True)
        if self._rerun is not None:
            self._rerun.flush()
            self._rerun.disconnect()

    # ------------------------------------------------------------------ services
    def _on_reset(self, request, response):
        n = request.n_links or self.model.n
        try:
            if request.to_fixed_point:
                self.reset_simulation(n, "fixed_point")
            else:
                self.reset_simulation(n, "perturbed", request.phi_i_deg, request.psi_i_deg,
                                      request.velocity_deviation)
        except ModelInputError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.message = f"reset: n_links={self.model.n}"
        self.publish()
        return response

    def _on_pause(self, request, response):
        self.paused = True
        response.success, response.message = True, f"paused at t = {self.t:.3f} s"
        return response

    def _on_resume(self, request, response):
        self.paused = False
        response.success, response.message = True, f"resumed at t = {self.t:.3f} s"
        return response

    def _on_step(self, request, response):
        if not self.paused:
            response.success, response.message = False, "step needs a paused simulator"
        elif self.status != ChainState.STATUS_RUNNING:
            response.success, response.message = False, "the chain has diverged: reset first"
        else:
            for _ in range(request.steps):
                self.advance(1)
                self.publish()
            response.success, response.message = True, f"t = {self.t:.3f} s"
        response.step = self.steps
        return response


def main(argv=None):
    return common.run_node(SimNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
