"""The glide of ``ros2 run snake_glider_sim glide`` as a library, in its stages:
:func:`check_arguments` (nothing started on bad input), :func:`plan_glide` (domain, namespace,
bag and logs, every node's parameters), the children started (:class:`.launch.Children`),
:func:`watch_glide` (a monitor of the state topic until the sim time reaches the duration, the
chain topples, or a child fails or stalls), :func:`stop_glide`, :func:`final_state` and
:func:`write_rrd`; :func:`run_glide` runs them in order.

Standard library only at import (see :mod:`.launch`): rclpy is imported inside the watch, with
stop signals deferred.
"""
from __future__ import annotations

import contextlib
import datetime
import json
import math
import os
import time
from dataclasses import dataclass, field

from . import environment, names
from .launch import (Children, Interrupted, Progress, Signals, log_tail, log_text,
                     normalise_namespace, recorded_count, resolve_domain, ros2_run_cmd)

CONTROLLERS = ("lqr", "torque_undulation", "kinematic_gait", "heading")
#: The kinematic gait's command interfaces (its parameter command_interface).
GAIT_INTERFACES = ("joint_trajectory", "joint_command")
#: Laws of the heading controller (model.heading_controller.LAWS; not imported here:
#: glide's first imports must load fast).
HEADING_LAWS = ("undulation", "yaw_feedback")
STATE_TOPIC = "state"  # relative: the namespace moves it (names.STATE_TOPIC)
#: What glide's monitor reads: the sim's state_display (names.DISPLAY_STATE_TOPIC), the
#: first state of each 1/display_rate_hz s of sim time, each change of status and the run's
#: last state, off the state topic (a reader of ``state`` costs the lockstep loop a
#: delivery per period in series).
MONITOR_TOPIC = "state_display"
#: The node of the markers process that subscribes to the states (nodes/markers.py).
MARKERS_READER = "markers_state_reader"
#: What the sim logs once it is ready (before its first state).
_SIM_READY = "sim: n_links="
#: glide's watch on the states: reliable (it must see the last one), the newest 500 kept.
MONITOR_QOS_DEPTH = 500
#: Wall seconds without progress of the sim time (after the first state; a paused sim excepted)
#: before glide gives up, names the stalled child and stops everything (--stall-timeout-s).
DEFAULT_STALL_TIMEOUT_S = 30.0
#: Wall seconds from the start until the first state (--startup-timeout-s): start-up includes
#: the first compilation of the model's kernels on a fresh install (about a minute).
DEFAULT_STARTUP_TIMEOUT_S = 300.0


def _bag_paths(output, controller, n_links, overwrite):
    """(bag folder, logs folder); the logs folder is created. The default name is taken with
    an exclusive mkdir of its logs folder, so two glides never share one."""
    if output is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d_%H%M%S")
        base = os.path.join("bags", f"glide_{controller}_n{n_links}_{stamp}_{os.getpid()}")
        os.makedirs("bags", exist_ok=True)
        for k in range(1000):
            bag = base if k == 0 else f"{base}_{k}"
            if os.path.lexists(bag) or os.path.lexists(bag + ".rrd"):
                continue
            try:
                os.mkdir(bag + "_logs")
            except FileExistsError:
                continue
            return bag, bag + "_logs"
        raise RuntimeError(f"no free bag name next to {base}")
    bag = output.rstrip("/") or output
    if bag.endswith(".mcap"):
        raise ValueError(f"--output {output}: the recorder writes a rosbag2 bag folder, give a "
                         f"folder name (the MCAP inside is <folder>/<name>_0.mcap)")
    # The bag, its .rrd and its logs folder: none is written over without --overwrite, and
    # never through a symbolic link (that could land anywhere).
    taken = [p for p in (bag, bag + ".rrd", bag + "_logs") if os.path.lexists(p)]
    if taken and not overwrite:
        raise ValueError(f"--output {output}: {taken[0]} exists; choose another name or pass "
                         f"--overwrite")
    links = [p for p in (bag + ".rrd", bag + "_logs") if os.path.islink(p)]
    if links:
        raise ValueError(f"--output {output}: {links[0]} is a symbolic link; not writing "
                         f"through it")
    if os.path.isdir(bag + "_logs"):
        for name in os.listdir(bag + "_logs"):  # old logs (unlink: a link, not its target)
            if name.endswith(".log"):
                os.unlink(os.path.join(bag + "_logs", name))
    parent = os.path.dirname(os.path.abspath(bag))
    try:
        os.makedirs(parent, exist_ok=True)
        os.makedirs(bag + "_logs", exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--output {output}: cannot create {exc.filename}: "
                         f"{exc.strerror}") from None
    return bag, bag + "_logs"


def check_arguments(controller, duration, stall_timeout_s, startup_timeout_s,
                    controller_params=None, goal_deg=None, heading_law=None,
                    command_interface=None, gusts=""):
    """The controller's parameters for a glide with these arguments (``controller_params``
    with the goal, law or command interface added), or ValueError naming the bad argument
    (nothing has been started)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    if not isinstance(duration, (int, float)) or not math.isfinite(duration) or \
            not 0 < duration <= 1e6:
        raise ValueError(f"--duration must be in (0, 1e6] s of sim time, got {duration!r}")
    for name, value in (("--stall-timeout-s", stall_timeout_s),
                        ("--startup-timeout-s", startup_timeout_s)):
        if not isinstance(value, (int, float)) or not math.isfinite(value) or \
                not 1.0 <= value <= 1e6:
            raise ValueError(f"{name} must be in [1, 1e6] wall seconds, got {value!r}")
    controller_params = dict(controller_params or {})
    if controller == "heading":
        goal = 0.0 if goal_deg is None else goal_deg
        if not isinstance(goal, (int, float)) or not math.isfinite(goal) or abs(goal) > 1e6:
            raise ValueError(f"--goal-deg must be a finite number of degrees (at most 1e6 "
                             f"in magnitude), got {goal_deg!r}")
        if goal_deg is not None or "goal_heading_deg" not in controller_params:
            controller_params.update(goal_heading_deg=float(goal), goal_frame="initial")
        if heading_law is not None:
            if heading_law not in HEADING_LAWS:
                raise ValueError(f"--heading-law must be one of {HEADING_LAWS}, got "
                                 f"{heading_law!r}")
            controller_params["law"] = heading_law
    elif goal_deg is not None or heading_law is not None:
        raise ValueError("--goal-deg and --heading-law need --controller heading")
    if command_interface is not None:
        if controller != "kinematic_gait":
            raise ValueError("--command-interface needs --controller kinematic_gait")
        if command_interface not in GAIT_INTERFACES:
            raise ValueError(f"--command-interface must be one of {GAIT_INTERFACES}, got "
                             f"{command_interface!r}")
        controller_params["command_interface"] = command_interface
    if gusts:
        from snake_glider_sim.model import ModelInputError
        from snake_glider_sim.ros import parameters

        try:  # (the numbers now, before anything starts; the sim resolves 'lateral')
            parameters.check_gusts(parameters.parse_gusts(gusts, "--gust"), 0.0, "--gust")
        except ModelInputError as exc:
            raise ValueError(str(exc)) from None
    return controller_params


@dataclass
class GlidePlan:
    """What a glide starts and where it writes: ``nodes`` (name, package, executable,
    parameters, topic remappings or None) in start order (stopped in reverse), their
    environment ``env`` (domain, localhost DDS, ROS log folder), the bag folder and the logs
    folder."""

    bag: str
    logdir: str
    domain: int
    domain_source: str
    namespace: str
    env: dict
    nodes: list = field(default_factory=list)


def plan_glide(controller, n_links, duration, phi_deg, psi_deg, output, domain_id,
               real_time_factor, lockstep, controller_params, namespace, publish_clock,
               overwrite, markers, markers_rate_hz, gusts):
    """The GlidePlan of a glide (arguments as run_glide's; ``controller_params`` from
    check_arguments). Creates the logs folder; ValueError for a bad domain, namespace or
    output."""
    domain, domain_source = resolve_domain(domain_id)
    namespace = normalise_namespace(namespace)
    bag, logdir = _bag_paths(output, controller, n_links, overwrite)
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    environment.apply_defaults(env)
    # The nodes' ROS log files go with the run's logs, not into the current directory.
    env.setdefault("ROS_LOG_DIR", os.path.join(os.path.abspath(logdir), "ros_log"))
    mode = "position" if controller == "kinematic_gait" else "effort"
    sim_params = {
        "n_links": n_links, "command_mode": mode, "real_time_factor": real_time_factor,
        # recorder and controller: neither misses a state (this monitor and the markers
        # node read state_display, the sim's states at the display rate, its changes of
        # status and its last: off the state topic's hot path)
        "lockstep": str(lockstep).lower(), "end_time_s": duration,
        "min_subscribers": 2, "display_rate_hz": float(markers_rate_hz),
        # by name too: an onlooker (a test's watcher, rerun_view) must not make up the count
        # while the recorder is still connecting (its bag would miss the first states)
        # and the recorder on every topic of the sim's that it records (discovery is per
        # topic: a bag missed the first odometry while its state was there)
        "wait_for_nodes": ",".join(
            ["record", controller, f"glide_monitor@{MONITOR_TOPIC}"]
            + [f"record@{t}" for t in (names.JOINT_STATES_TOPIC, names.TF_TOPIC,
                                       names.ODOM_TOPIC)]
            + ([f"record@{names.CLOCK_TOPIC}"] if publish_clock else [])
            + ([f"{MARKERS_READER}@{names.DISPLAY_STATE_TOPIC}"] if markers else [])),
        "initial_condition": "passive" if controller == "kinematic_gait" else "perturbed",
        "phi_i_deg": phi_deg, "psi_i_deg": psi_deg,
    }
    if not publish_clock:
        sim_params["publish_clock"] = "false"
    if gusts:
        # (a start-up parameter: the same command gives the same bag; quoted: a string)
        sim_params["gusts"] = f"'{gusts}'"
    meta = {"controller": controller, "n_links": n_links, "duration_s": duration,
            "phi_i_deg": phi_deg, "psi_i_deg": psi_deg, "real_time_factor": real_time_factor,
            "lockstep": lockstep, "namespace": namespace or "/", **(controller_params or {})}
    if gusts:
        meta["gusts"] = gusts
    rec_params = {"output": bag, "metadata_json": json.dumps(json.dumps(meta)),
                  # log_time from the sim's /clock; without it (a second sim on the domain)
                  # wall time, as another sim's clock says nothing about this one.
                  "use_sim_time": str(publish_clock).lower()}
    if overwrite:
        rec_params["overwrite"] = "true"
    # (the markers node first, so it is stopped last: sim, controller, recorder and then
    # it; its arrays are recorded: 3D for RViz / Foxglove from the bag too)
    nodes = [("markers", "snake_glider_sim", "markers", {"rate_hz": float(markers_rate_hz)},
              {names.STATE_TOPIC: names.DISPLAY_STATE_TOPIC})] if markers else []
    nodes += [("record", "snake_glider_sim", "record", rec_params, None),
              (controller, "snake_glider_control", controller,
               {"n_links": n_links, **(controller_params or {})}, None),
              ("sim", "snake_glider_sim", "sim", sim_params, None)]
    return GlidePlan(bag, logdir, domain, domain_source, namespace, env, nodes)


class _Monitor:
    """glide's own reader of the sim's states (state_display: MONITOR_TOPIC; the sim waits
    for it by name), in a private context that leaves signal handling to glide. Raw and not
    spun: the states wait in the reader's queue (KEEP_LAST, the newest kept) and :meth:`take` drains
    it, reading only the stamp and status from the bytes; the last one is kept whole.
    (One callback per state cost this process ~1 ms per period, a quarter of the stack's
    CPU time in lockstep: benchmarks/bench_stack.py.)"""

    def __init__(self):
        self.ctx = self.node = None
        self.raw = None  # the newest state's bytes

    def open(self, plan, signals):
        os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE",
                              plan.env["FASTDDS_DEFAULT_PROFILES_FILE"])
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ.setdefault("ROS_LOG_DIR", plan.env["ROS_LOG_DIR"])
        # (a signal during the import of a C extension would come out as its ImportError:
        # it is raised once the import is complete instead)
        with signals.deferred():
            import rclpy
            from rclpy.context import Context
            from rclpy.node import Node
            from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
            from rclpy.signals import SignalHandlerOptions
            from snake_glider_msgs.msg import ChainState

            from snake_glider_sim.ros import cdr

        self._state_header = cdr.state_header
        self.ChainState = ChainState
        self.ctx = Context()
        rclpy.init(args=[], context=self.ctx, domain_id=plan.domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("glide_monitor", namespace=plan.namespace or "/", context=self.ctx,
                         start_parameter_services=False)
        self.sub = self.node.create_subscription(
            ChainState, MONITOR_TOPIC, lambda m: None, QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=MONITOR_QOS_DEPTH,
                reliability=ReliabilityPolicy.RELIABLE), raw=True)
        self.topic = self.node.resolve_topic_name(STATE_TOPIC)
        self.display_topic = self.node.resolve_topic_name(MONITOR_TOPIC)

    def take(self):
        """Drain the queue: (sec, nanosec, status, step) of the newest state, or None."""
        newest = None
        sub = self.sub
        for _ in range(MONITOR_QOS_DEPTH):
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, True)
            if got is None:
                break
            header = self._state_header(got[0])
            if header is not None:
                newest, self.raw = header, got[0]
        return newest

    def publishers(self):
        """Publishers of the state topic (or of state_display, if more: a simulator can
        publish either alone)."""
        return max(len(self.node.get_publishers_info_by_topic(t))
                   for t in (self.topic, self.display_topic))

    def close(self):
        """Tear down (the monitor may have been cut anywhere: this must not keep the
        children from being stopped)."""
        with contextlib.suppress(Exception):
            if self.node is not None:
                self.node.destroy_node()
        with contextlib.suppress(Exception):
            if self.ctx is not None:
                self.ctx.try_shutdown()
        self.node = self.ctx = None


def watch_glide(plan, monitor, children, summary, duration, stall_timeout_s,
                startup_timeout_s, phase):
    """Watch the glide until it is complete (the sim time at ``duration``, or the chain
    toppled or failed: ``(True, None)``) or it cannot be (a child exited or stalled, no
    state within ``startup_timeout_s``, another simulator on the topic: ``(False, why)``);
    ``summary["final_time_s"]`` follows the sim time."""
    ChainState = monitor.ChainState
    last = None
    next_graph_check, sim_up, ours = 0.0, False, False
    # (a diverged or failed sim freezes: its time will not reach the duration)
    ended = {ChainState.STATUS_DIVERGED, ChainState.STATUS_FAILED}
    sim_log = os.path.join(plan.logdir, "sim.log")
    phase("the glide")
    t0 = time.monotonic()
    progress = Progress(children, stall_timeout_s)
    while True:
        time.sleep(0.1)
        msg = last = monitor.take() or last
        if msg is not None:
            summary["final_time_s"] = msg[0] + msg[1] * 1e-9
        failure = progress.check(summary["final_time_s"],
                                 msg is not None and msg[2] == ChainState.STATUS_PAUSED)
        if failure:
            return False, failure
        if msg is None and time.monotonic() - t0 > startup_timeout_s:
            return False, (f"no state within {startup_timeout_s:g} s of the start "
                           f"(--startup-timeout-s; sim: {log_tail(sim_log) or 'no output'})")
        if time.monotonic() >= next_graph_check or (msg is not None and not ours):
            # Another simulator on this topic (a second glide on the domain without its own
            # namespace) would feed this monitor and the bag: refuse. Until our sim is up,
            # a state on the topic is someone else's.
            next_graph_check = time.monotonic() + 0.5
            publishers = monitor.publishers()
            sim_up = sim_up or _SIM_READY in log_text(sim_log)
            if publishers > 1 or (msg is not None and not sim_up):
                return False, (f"another simulator publishes {monitor.topic} on ROS domain "
                               f"{plan.domain}; give this glide its own --namespace or "
                               f"--domain-id")
            ours = sim_up and publishers == 1
        gone = children.failed()
        if gone:
            log = log_tail(os.path.join(plan.logdir, gone[0] + ".log")) or "no output"
            return False, f"{gone[0]} exited with code {gone[1]} ({log})"
        if msg is not None and ours and (summary["final_time_s"] >= duration - 1e-6
                                         or msg[2] in ended):
            time.sleep(0.5)  # let the recorder take the last messages
            return True, None


def stop_glide(monitor, children, signals, summary, phase):
    """Stop the monitor and every child (sim first, recorder last); a signal in the first
    lines of the cleanup starts it again, later ones are noted (Children.stop_all). The
    children's exit codes and the recorder's count go into ``summary``."""
    for attempt in range(3):
        try:
            with signals.deferred(raise_after=False):
                phase("stopping the nodes")
                monitor.close()
                children.stop_all()
            break
        except Interrupted:
            continue
    summary["exit_codes"] = children.codes()
    summary["recorded"] = recorded_count(os.path.join(summary["logs"], "record.log"))


def final_state(raw):
    """The summary's account of the last state (serialised ChainState ``raw``): status,
    roll and pitch, link 1's angles, heading, wind."""
    from rclpy.serialization import deserialize_message
    from snake_glider_msgs.msg import ChainState

    msg = deserialize_message(raw, ChainState)
    return {
        "status": {0: "running", 1: "diverged", 2: "paused", 3: "failed"}.get(
            msg.status, str(msg.status)),
        "roll_deg": math.degrees(msg.roll_pitch_yaw[0]),
        "pitch_deg": math.degrees(msg.roll_pitch_yaw[1]),
        "phi_deg": math.degrees(msg.euler[0]), "psi_deg": math.degrees(msg.euler[1]),
        # heading (model.heading): direction of the horizontal centre-of-mass velocity
        "heading_deg": math.degrees(math.atan2(msg.com_velocity.y, msg.com_velocity.x)),
        "wind_m_s": (msg.wind_velocity.x, msg.wind_velocity.y, msg.wind_velocity.z),
    }


def write_rrd(bag, signals):
    """The bag as a Rerun recording next to it: ``{"rrd": path}`` or ``{"rrd_error": why}``;
    a stop signal meanwhile removes the half-written file and is raised."""
    rrd_path = bag + ".rrd"
    try:
        with signals.deferred():  # (the import: as rclpy's in the monitor)
            from snake_glider_sim.ros.bag import ReplayError
            from snake_glider_sim.ros.rrd import mcap_to_rrd

        try:
            mcap_to_rrd(bag, rrd_path)
            return {"rrd": rrd_path}
        except ReplayError as exc:
            return {"rrd_error": str(exc)}
    except Interrupted:
        with contextlib.suppress(OSError):
            os.remove(rrd_path)  # half written
        raise


def run_glide(controller="lqr", n_links=3, duration=15.0, phi_deg=30.0, psi_deg=40.0,
              output=None, rrd=True, domain_id=None, real_time_factor=0.0, lockstep=True,
              controller_params=None, stall_timeout_s=DEFAULT_STALL_TIMEOUT_S,
              startup_timeout_s=DEFAULT_STARTUP_TIMEOUT_S, quiet=False, namespace=None,
              publish_clock=True, overwrite=False, signals=None, markers=True,
              markers_rate_hz=30.0, gusts="", goal_deg=None, heading_law=None,
              command_interface=None):
    """Run sim + controller + recorder; return a dict summary.

    No wall-clock limit on the glide itself: it stops when the sim time does not move for
    ``stall_timeout_s`` (wall seconds; a paused sim excepted), when no state came within
    ``startup_timeout_s`` of the start, or when a child is stopped (SIGSTOP) for
    STOPPED_CHILD_S, naming the child.

    ``gusts``: the sim's gusts parameter (parameters.GUST_SYNTAX; '' none). ``goal_deg``,
    ``heading_law`` (controller "heading" only): the turn, deg, relative to the heading of
    the initial state (the controller's goal_frame "initial"), and the law.
    ``command_interface`` (controller "kinematic_gait" only): its parameter of that name
    (``joint_trajectory``, the default, or ``joint_command``).

    Raises ValueError (bad arguments, nothing started), RuntimeError (a process failed; all
    stopped) or, when ``signals`` (installed handlers) saw a stop signal, Interrupted with
    ``.summary`` set, after every child has been stopped."""
    controller_params = check_arguments(controller, duration, stall_timeout_s,
                                        startup_timeout_s, controller_params, goal_deg,
                                        heading_law, command_interface, gusts)
    signals = signals or Signals()  # not installed: only the Python default handlers act
    # (the sim's parameters of these are doubles: an int from a Python caller, duration=20,
    # would reach the sim as an INTEGER and be refused by rclpy; anything else is left to the
    # sim's own checks, which name it)
    duration, phi_deg, psi_deg, real_time_factor, markers_rate_hz = (
        float(v) if isinstance(v, int) and not isinstance(v, bool) else v
        for v in (duration, phi_deg, psi_deg, real_time_factor, markers_rate_hz))
    plan = plan_glide(controller, n_links, duration, phi_deg, psi_deg, output, domain_id,
                      real_time_factor, lockstep, controller_params, namespace, publish_clock,
                      overwrite, markers, markers_rate_hz, gusts)
    summary = {"bag": plan.bag, "logs": plan.logdir, "domain_id": plan.domain,
               "domain_source": plan.domain_source, "namespace": plan.namespace or "/",
               "phase": "start-up", "started": [], "final_time_s": None}
    children = Children(signals)
    monitor = _Monitor()

    def phase(name):
        summary["phase"] = signals.phase = name
    ok, failure = False, None
    try:
        try:
            phase("starting the nodes")
            for name, pkg, exe, params, remaps in plan.nodes:
                children.spawn(name, ros2_run_cmd(pkg, exe, params, plan.namespace, remaps),
                               os.path.join(plan.logdir, f"{name}.log"), plan.env)
                summary["started"].append(name)
            monitor.open(plan, signals)
            ok, failure = watch_glide(plan, monitor, children, summary, duration,
                                      stall_timeout_s, startup_timeout_s, phase)
        finally:
            stop_glide(monitor, children, signals, summary, phase)
        with signals.deferred():  # a signal received while stopping: now
            pass
        if not ok:
            raise RuntimeError(f"glide did not complete: {failure}; logs in {plan.logdir}")
        summary.update(final_state(monitor.raw))
        if rrd:
            phase("writing the .rrd")
            summary.update(write_rrd(plan.bag, signals))
        phase("done")
        return summary
    except Interrupted as exc:
        summary["interrupted_during"] = signals.first_phase or summary["phase"]
        exc.summary = summary
        raise
