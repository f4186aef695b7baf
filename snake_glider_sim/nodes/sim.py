"""The simulator node: ``ros2 run snake_glider_sim sim``.

A thin host over the ROS-free simulator core, :class:`model.simulator.Simulator` (state, time,
the held command, the wind, one period at a time, divergence, pause and end time): parameters
(:mod:`ros.sim_parameters`) become its configuration, commands (:mod:`ros.sim_commands`) and
services its calls, its numbers message bytes (:mod:`ros.sim_outputs`).

Each timer tick advances the model by one publish period (``1 / rate_hz`` of sim time, in
fixed RK4 steps of ``step_dt`` s, one compiled call per period) and publishes the state. In
lockstep as fast as possible (``lockstep`` with ``real_time_factor`` 0) the step is taken on
the arrival of the command for the current state instead, taken by the node's own wait loop
(:mod:`ros.hot_loop`, which every 5 ms keeps the watchdog, the repeats while waiting and the
frozen states). Like turtlesim it knows nothing of who
commands it: commands are held until the next one or until the watchdog fires.

Topics (relative names): publishes ``state`` (snake_glider_msgs/ChainState),
``joint_states``, ``/clock``, the robot's ``/tf``, ``/tf_static``, ``odom`` and
``robot_description``; subscribes ``joint_command`` (snake_glider_msgs/JointCommand) and
``joint_trajectory`` (trajectory_msgs/JointTrajectory). Services: ``reset``, ``pause``,
``resume``, ``step``, ``start_gust``. Parameters, wind and gusts: docs/ros_interface.md.
"""
from __future__ import annotations

import math
import time
from functools import partial

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from snake_glider_msgs.srv import Reset, StartGust, Step
from std_srvs.srv import Trigger

from snake_glider_sim.model import ChainModel, ModelInputError, Parameters, stepper
from snake_glider_sim.model.simulator import Simulator
from snake_glider_sim.ros import names, parameters, runtime, sim_reports, sim_services
from snake_glider_sim.ros.hot_loop import HotLoop
from snake_glider_sim.ros.pacing import WallPacer
from snake_glider_sim.ros.sim_commands import CommandIntake
from snake_glider_sim.ros.sim_outputs import SimOutputs
from snake_glider_sim.ros.sim_parameters import (NEXT_RESET, PARAMETERS, USE_SIM_TIME_REASON,
                                                 check_value, validate)

#: Lockstep, waiting for the current state's command, after a refused command: the state is
#: published again after this many wall seconds (else after REPEAT_WAITING_S), since the
#: controller's answer may have been pushed out of the reader's history by the bad one.
REREQUEST_S = 0.005
#: Waiting for a (first) command: the state is published again after this many seconds, so
#: that a newly started controller sees it.
REPEAT_WAITING_S = 0.2
#: As fast as possible without lockstep, nothing but acknowledgements paces the sim: every
#: this many states it waits (at most ACK_WAIT_S) until its subscribers have taken them, so
#: that a slower recorder never falls a writer history (STATE_DEPTH) behind and loses states.
ACK_EVERY = 250
ACK_WAIT_S = 1.0
#: History depth of the state, joint_states and /clock publishers when started as fast as
#: possible (messages; paced: 10).
STATE_DEPTH = 1000


class SimNode(Node):
    def __init__(self):
        super().__init__("sim")
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.msg import ParameterDescriptor

        for name, spec in PARAMETERS.items():
            self.declare_parameter(name, spec.default,
                                   ParameterDescriptor(description=spec.description))
        self.cfg = validate({name: self.get_parameter(name).value for name in PARAMETERS})
        if self.get_parameter("use_sim_time").value is not False:
            raise ModelInputError(USE_SIM_TIME_REASON)
        # The full descriptors (ranges, read-only) once the start-up values passed the rules.
        parameters.describe_parameters(self, {name: parameters.parameter_descriptor(
            spec.default, spec.description, spec.lo, spec.hi, spec.zero, spec.choices,
            read_only=spec.runtime not in (None, NEXT_RESET))
            for name, spec in PARAMETERS.items()})
        self._params = self._make_params(self.cfg["coefficient_file"])
        self.callback_errors = 0
        self.add_on_set_parameters_callback(
            runtime.guarded(self, self._on_set_parameters, parameters=True))

        # Reliable, KEEP_LAST: started as fast as possible (real_time_factor 0) nothing paces
        # the sim but its subscribers; a deep writer history (STATE_DEPTH) lets a recorder
        # that falls behind for a while (its own queue is 1000 deep) catch up instead of
        # losing states. Paced, the usual 10. (Chosen at start-up.)
        depth = STATE_DEPTH if self.cfg["real_time_factor"] == 0 else 10
        # Unpaced, wait for the acknowledgements well within the history: every ACK_EVERY
        # states, or half the history when started paced and switched to 0 at run time.
        self._ack_every = max(1, min(ACK_EVERY, depth // 2))
        # (None while SimOutputs declares robot_description: a change the callback sees)
        self.outputs = self.sim = None
        self.outputs = SimOutputs(self, self.cfg, depth)
        self.state_pub = self.outputs.state_pub
        # Lockstep as fast as possible, the commands are taken by the node's own wait loop
        # (ros/hot_loop.py), which also does the housekeeping timer's work.
        self.hot_loop = HotLoop(self, runtime.guarded(self, self._on_timer))
        self.commands = CommandIntake(self, self._after_command)
        for srv, name, handler in ((Reset, "reset", self._on_reset),
                                   (Trigger, "pause", partial(sim_services.pause, self)),
                                   (Trigger, "resume", partial(sim_services.resume, self)),
                                   (Step, "step", partial(sim_services.step, self)),
                                   (StartGust, "start_gust", self._on_start_gust)):
            self.create_service(srv, name, runtime.guarded(self, handler))
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS_TOPIC, 10)
        self._oversized_trimmed = 0
        # wall time, like diagnostic_updater
        self.create_timer(1.0, runtime.guarded(self, self._publish_diagnostics))
        self._console_last = None
        if self.cfg["console_period_s"] > 0:
            self.create_timer(self.cfg["console_period_s"], runtime.guarded(self, self._console))
        self.published = 0
        self._last_publish_wall = -math.inf
        self.timing = runtime.PeriodTiming()
        self.finished = False
        self._named_ready = False
        cached = stepper.kernels_cached()
        if cached is False:
            self.get_logger().info(
                "compiling the model's kernels (the first start of this installation: about "
                "a minute on 2 cores; cached for the next starts; Ctrl-C stops it)")
        t0 = time.monotonic()
        self.sim = Simulator(self.cfg, self._params, self._parameter_gusts)
        self._after_reset()
        # The compiled kernels of a period (integration, message numbers) loaded now, from
        # Numba's disk cache (~0.1 s each on first call), not in the first periods.
        self.sim.core.load_kernels()
        if cached is False or time.monotonic() - t0 > 5.0:
            self.get_logger().info(f"kernels ready in {time.monotonic() - t0:.1f} s")
        self._timer = None
        # Periods taken late to keep sim time on wall time, and dropped (ros/pacing.py).
        self.pacing = {"caught_up": 0, "skipped": 0}
        self._start_timer()
        self.get_logger().info(
            f"sim: n_links={self.sim.model.n}, {self.cfg['rate_hz']:g} Hz, "
            f"step {self.cfg['step_dt'] * 1e3:g} ms, mode {self.cfg['command_mode']}, "
            f"real-time factor {self.cfg['real_time_factor']:g}"
            f"{', lockstep' if self.cfg['lockstep'] else ''}")

    # ------------------------------------------------------------------ configuration
    @staticmethod
    def _make_params(path):
        if not path:
            return Parameters()
        from snake_glider_sim.model import CoefficientTable

        try:
            return Parameters(coefficient_table=CoefficientTable.from_csv(path))
        except ModelInputError as exc:
            raise ModelInputError(f"parameter coefficient_file: {exc}") from None

    def _on_set_parameters(self, params):
        new = dict(self.cfg)
        for p in params:
            if p.name == "use_sim_time" and p.value is not False:
                return SetParametersResult(successful=False, reason=USE_SIM_TIME_REASON)
            if p.name == "robot_description" and self.outputs is not None and \
                    not self.outputs.setting_description:
                return SetParametersResult(successful=False, reason=(
                    "robot_description is the simulator's description of its chain (set at "
                    "each reset); change the chain with the reset service"))
            if p.name not in PARAMETERS:
                continue  # (the other parameters rclpy declares: its business)
            rule = PARAMETERS[p.name].runtime
            if p.value != self.cfg[p.name] and rule not in (None, NEXT_RESET):
                return SetParametersResult(successful=False, reason=rule)
            new[p.name] = p.value
        try:
            new = validate(new)
            params_obj = self._params
            if new["coefficient_file"] != self.cfg["coefficient_file"]:
                params_obj = self._make_params(new["coefficient_file"])
                # The table must admit a glide for the current n, or the next reset would fail.
                ChainModel(self.sim.model.n, params_obj).fixed_point()
        except ModelInputError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._params = params_obj  # (applies at the next reset)
        wind_changed = any(new[k] != self.cfg[k] for k in
                           ("wind_x_m_s", "wind_y_m_s", "wind_z_m_s", "gusts"))
        # (lockstep too: as fast as possible, it decides whether the timer or the commands
        # drive the steps)
        restart_timer = (new["rate_hz"], new["real_time_factor"], new["lockstep"]) != \
            (self.cfg["rate_hz"], self.cfg["real_time_factor"], self.cfg["lockstep"])
        if new["wait_for_nodes"] != self.cfg["wait_for_nodes"]:
            self._named_ready = False  # (before the next state: check the new names)
        self.cfg = new
        if self.sim is not None:
            self.sim.cfg, self.sim.params = new, params_obj
        if wind_changed and self.sim is not None:
            self.sim.update_wind()
            self.get_logger().info(f"wind now {self.sim.model.wind!r}")
        if restart_timer:
            self._start_timer()
        return SetParametersResult(successful=True)

    def _start_timer(self):
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        period = 1.0 / self.cfg["rate_hz"]
        rtf = self.cfg["real_time_factor"]
        wall = period / rtf if rtf > 0 else 0.0  # (validate bounds it: 1e-6 s .. 1 h)
        # Lockstep as fast as possible: a step follows each command (_after_command), taken
        # by the hot loop, which keeps house every hot_loop.HOUSEKEEPING_S (watchdog,
        # repeats while waiting, frozen states of a stopped chain) in place of the timer.
        self._step_on_command = self.cfg["lockstep"] and rtf == 0
        self.hot_loop.active = self._step_on_command
        # Paced (real_time_factor > 0): the periods due on the wall clock, late ones caught
        # up (ros/pacing.py).
        self.pacer = WallPacer(wall) if rtf > 0 else None
        if not self._step_on_command:
            self._timer = self.create_timer(max(wall, 1e-5),
                                            runtime.guarded(self, self._on_timer))

    def _parameter_gusts(self, heading_rad):
        """The gusts of the gusts parameter, resolved against the initial heading."""
        return parameters.check_gusts(parameters.parse_gusts(self.cfg["gusts"],
                                                             "parameter gusts"),
                                      heading_rad, "parameter gusts")

    def reset_simulation(self, n_links, initial_condition, *initial):
        """A new chain (Simulator.reset; ModelInputError refuses it, nothing changed)."""
        self.sim.reset(n_links, initial_condition, *initial)
        self._after_reset()

    def _after_reset(self):
        self.commands.reset(self.sim.model)
        self._failure_logged = False
        self.outputs.describe(self.sim.model)

    def _after_command(self):
        """A command was taken: in lockstep as fast as possible, the step it allows."""
        if self._step_on_command and self._may_step():
            self.step_and_publish()

    # ------------------------------------------------------------------ reports
    def _console(self):
        """Every console_period_s of wall time: what the simulator is doing, in one line."""
        line, self._console_last = sim_reports.console_report(self, self._console_last)
        if line is not None:
            self.get_logger().info(line)

    def _publish_diagnostics(self):
        c, sim = self.commands, self.sim
        if c.refused["oversized"] != self._oversized_trimmed:
            self._oversized_trimmed = c.refused["oversized"]
            runtime.release_free_memory()  # (after a flood of big commands only: ~ms)
        values = {"accepted": c.accepted, **c.refused, "watchdog_trips": c.watchdog_trips,
                  "status": sim_reports.STATUS_NAMES[sim.status],
                  "sim_time_s": f"{sim.t:.3f}", "published_states": self.published,
                  "wind_m_s": " ".join(f"{v:.3f}" for v in sim.model.wind.velocity(sim.t)),
                  "gusts": len(sim.model.wind.gusts),
                  "callback_errors": self.callback_errors,
                  "command_lag_max_s": f"{c.lag['max_s']:.3f}",
                  "caught_up_periods": self.pacing["caught_up"],
                  "skipped_periods": self.pacing["skipped"]}
        self.diag_pub.publish(sim_reports.diagnostic_array(
            self.get_fully_qualified_name(), sim.t, sim.status, sim.paused,
            c.watchdog_tripped, c.refused, self.cfg["divergence_deg"], values))

    # ------------------------------------------------------------------ stepping
    def _on_timer(self):
        if not self._tick() and self.pacer is not None:
            self.pacer.restart()  # (not flying on: the schedule starts again when it does)

    def _tick(self):
        """The timer's work; True when it flew (took the periods due)."""
        sim, pacer = self.sim, self.pacer
        if not self._subscribers_ready():
            return  # nobody (or not everybody) listening yet: nothing would be recorded
        if sim.at_end():
            if not self.finished:
                self.finished = True
                self.outputs.display_last()  # (where the run stopped, for its readers)
                self.get_logger().info(f"run complete at t = {sim.t:.3f} s: published "
                                       f"{self.published} state messages")
            return
        self.commands.watchdog()
        if not sim.flying():
            if sim.status != stepper.RUNNING:
                sim.tick_frozen()  # clock on, state frozen
            self.publish()
            return
        if self._waiting():
            # A glider left alone topples: hold the state until a controller answers, and
            # repeat it (at most every REPEAT_WAITING_S) so that a newly started controller
            # sees it; soon after a refused command (REREQUEST_S), whose arrival may have
            # pushed the controller's answer out of the history.
            repeat = REREQUEST_S if self.commands.refused_since_state else REPEAT_WAITING_S
            if time.monotonic() - self._last_publish_wall > repeat:
                self.publish()
            return
        # Lockstep as fast as possible: the step normally follows the command at once
        # (_after_command). A command for this state can also be here already with no step
        # taken, e.g. when real_time_factor just changed to 0 after the controller answered:
        # then the timer takes the step (nothing else would ask again).
        if pacer is None:
            self.step_and_publish()
            return True
        # Paced: every period due on the wall clock (late ticks caught up, ros/pacing.py),
        # until the chain stops or (lockstep) waits for the next command.
        take, skipped = pacer.due(time.monotonic())
        self.pacing["skipped"] += skipped
        for k in range(take):
            if k:
                if not self._may_step():
                    break
                self.pacing["caught_up"] += 1
            self.step_and_publish()
        return True

    def _waiting(self):
        return self.sim.waiting(self.commands.last_command_wall is not None)

    def _subscribers_ready(self):
        """min_subscribers matched, and every node of wait_for_nodes seen subscribing to the
        state topic (checked until it first holds: the run has then started)."""
        if self.state_pub.get_subscription_count() < self.cfg["min_subscribers"]:
            return False
        if not self._named_ready:
            self._named_ready = runtime.nodes_subscribed(self, self.state_pub.topic_name,
                                                         self.cfg["wait_for_nodes"])
        return self._named_ready

    def _may_step(self):
        """A command just arrived in lockstep: may the chain advance now? (What the timer
        checks before a step, with the watchdog and frozen states left to the timer.)"""
        if not self._subscribers_ready() or self.sim.at_end():
            return False
        return self.sim.flying() and not self._waiting()

    def step_and_publish(self):
        """One publish period and its state; the wall period between two of them is counted
        in the timing (runtime.PeriodTiming)."""
        t0 = time.perf_counter()
        self.advance(1)
        self.timing.add("integrate", time.perf_counter() - t0)
        self.publish()
        if self.cfg["real_time_factor"] == 0 and not self.cfg["lockstep"] and \
                self.published % self._ack_every == 0:
            from rclpy.duration import Duration

            self.state_pub.wait_for_all_acked(Duration(nanoseconds=int(ACK_WAIT_S * 1e9)))
        self.timing.period(time.perf_counter())

    def advance(self, periods):
        """Integrate ``periods`` publish periods with the held command; True if it stopped
        early (toppled, reset by on_divergence, or failed)."""
        cfg, sim = self.cfg, self.sim
        for _ in range(periods):
            outcome = sim.advance()
            if outcome == "failed":
                self.get_logger().error(f"integration failed at t = {sim.t:.3f} s "
                                        "(non-finite state); state frozen")
                self._failure_logged = True
                return True
            if outcome == "diverged":
                self.get_logger().warning(
                    f"chain toppled at t = {sim.t:.3f} s (|phi| or |psi| >= "
                    f"{cfg['divergence_deg']:g} deg): "
                    + ("reset to the initial condition (on_divergence reset)"
                       if cfg["on_divergence"] == "reset" else
                       "state frozen until a reset (on_divergence freeze)"))
                if cfg["on_divergence"] == "reset":
                    self.reset_simulation(sim.model.n, cfg["initial_condition"])
                return True
        return False

    def publish(self):
        t0 = time.perf_counter()
        sim = self.sim
        values, status, failed_now = sim.state_values()
        if failed_now and not self._failure_logged:
            self._failure_logged = True
            self.get_logger().error(f"state at t = {sim.t:.3f} s has a non-finite value: "
                                    "status FAILED, last finite state frozen until reset")
        if values is None:
            return  # (cannot happen for a checked initial state; never publish NaN)
        state, joints, clock = self.outputs.state_bytes(sim.t, status, sim.steps, values)
        t1 = time.perf_counter()
        self.outputs.publish_state(state, clock)
        # (counted as soon as it is out: a stop signal during the rest of the period makes
        # the next publish raise, and a recorded state must not go uncounted)
        self.published += 1
        self.outputs.publish_views(sim.t, values, state, status)
        self._last_publish_wall = time.monotonic()
        self.commands.refused_since_state = False  # (refusals since this state count)
        self.outputs.joint_pub.publish(joints)
        if self.published == 1:
            # (wall-clock stamped by the logger: the benchmark's time to the first state)
            waiting = (f"; waiting for a controller on {self.commands.topics()} "
                       f"({self.cfg['command_mode']} mode)" if self._waiting() else "")
            self.get_logger().info(f"first state published{waiting}")
        t2 = time.perf_counter()
        self.timing.add("build", t1 - t0)
        self.timing.add("publish", t2 - t1)
        if self.published == 1:
            self.outputs.first_state_acked()  # (start-up, not a period's cost: not timed)

    def close(self):
        """Called on shutdown: say how much was published (the recorder tests compare)."""
        print(f"sim: published {self.published} state messages, last t = {self.sim.t:.3f} s",
              flush=True)
        print(f"sim: {self.timing.summary()}", flush=True)
        if self.pacer is not None:
            print(f"sim: paced, {self.pacing['caught_up']} late periods caught up, "
                  f"{self.pacing['skipped']} skipped", flush=True)
        lag = self.commands.lag
        if lag["count"]:
            print(f"sim: commands late by mean {1e3 * lag['sum_s'] / lag['count']:.1f} ms, max "
                  f"{1e3 * lag['max_s']:.1f} ms of sim time ({lag['over_100ms']} of "
                  f"{lag['count']} over 100 ms)", flush=True)
        self.outputs.close()

    # ------------------------------------------------------------------ services
    def _on_reset(self, request, response):
        try:
            # Same rules as the parameters of the same names (n_links 0: keep the current n).
            n = request.n_links and check_value("n_links", int(request.n_links), "reset:")
            n = n or self.sim.model.n
            if request.to_fixed_point:
                self.reset_simulation(n, "fixed_point")
            else:
                args = [check_value(name, getattr(request, name), "reset:")
                        for name in ("phi_i_deg", "psi_i_deg", "velocity_deviation")]
                self.reset_simulation(n, "perturbed", *args)
        except ModelInputError as exc:
            response.success, response.message = False, f"reset refused: {exc}"
            return response
        response.success = True
        response.message = f"reset: n_links={self.sim.model.n}"
        how = "to the fixed point" if request.to_fixed_point else (
            f"to phi_i {request.phi_i_deg:g} deg, psi_i {request.psi_i_deg:g} deg, velocity "
            f"deviation {request.velocity_deviation:g}")
        self.get_logger().info(f"reset (service) {how}, n_links {self.sim.model.n}: t = 0")
        self.publish()
        return response

    def _on_start_gust(self, request, response):
        """Start a 1-cosine gust ``delay_s`` after the current sim time (WindSchedule.start
        checks the numbers; its message is the refusal's)."""
        response.success = False
        try:
            gust = self.sim.start_gust(request.delay_s, request.peak_m_s, request.length_m,
                                       request.direction, request.encounter_speed_m_s)
        except ModelInputError as exc:
            response.message = f"start_gust refused: {exc}"
            return response
        response.success = True
        response.start_time_s, response.end_time_s = gust.start_s, gust.end_s
        response.message = (f"gust of {gust.peak_m_s:g} m/s over {gust.length_m:g} m "
                            f"({gust.duration_s:.3g} s) from t = {gust.start_s:.3f} s, direction "
                            f"({', '.join(f'{v:.3f}' for v in gust.direction)})")
        self.get_logger().info(response.message)
        return response


def main(argv=None):
    return runtime.run_node(SimNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
