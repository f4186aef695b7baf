"""The main job: ``ros2 run snake_glider_sim glide`` (what ``make glide`` runs).

Starts the recorder, the markers node (unless --no-markers), the simulator and a controller
as separate processes on one ROS domain (and, with ``--namespace NS`` or ``--ros-args -r
__ns:=NS``, in one namespace), runs the glide for ``--duration`` seconds of sim time, stops
them (SIGINT, sim first, recorder last), converts the bag to a Rerun recording and prints a
summary.

glide owns what it starts: every child runs in its own process group and gets SIGTERM from the
kernel if glide dies; SIGINT, SIGTERM or SIGHUP to glide at any moment (start-up, spawning,
importing rclpy, the glide, the .rrd conversion) stops every child (SIGINT, then SIGTERM, then
SIGKILL, each after a timeout; a second signal skips to the next step), and glide exits with one
line and 128 + the signal number (130 for SIGINT, 143 for SIGTERM), no traceback.

Domain: ``--domain-id``, else ``ROS_DOMAIN_ID``, else a private one (pid % 200 + 1); the
summary says which. Output: a rosbag2 bag folder (default ``bags/glide_<controller>_n<N>_<time>
_<pid>``, never an existing one), the Rerun recording next to it (``<folder>.rrd``) and the
processes' logs in ``<folder>_logs``.
"""
from __future__ import annotations

# Only the standard library here: main() installs the signal handlers first thing, and the
# modules it imports before that must load fast.
import argparse
import contextlib
import datetime
import json
import math
import os
import re
import signal
import subprocess
import sys
import time

# (a child gets STOP_TIMEOUTS seconds to exit after SIGINT, then after SIGTERM)
from .processes import STOP_TIMEOUTS, die_with_parent, stop_group

CONTROLLERS = ("lqr", "torque_undulation", "kinematic_gait", "heading")
#: The kinematic gait's command interfaces (its parameter command_interface).
GAIT_INTERFACES = ("joint_trajectory", "joint_command")
#: Laws of the heading controller (snake_glider_sim.model.heading.LAWS; not imported here:
#: glide's first imports must load fast).
HEADING_LAWS = ("undulation", "yaw_feedback")
#: Signals that stop glide (and everything it started).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
STATE_TOPIC = "state"  # relative: the namespace moves it (common.STATE_TOPIC)


class Interrupted(BaseException):
    """glide got a stop signal. ``signum``; ``summary`` (what was done) once cleaned up."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum
        self.summary = None


class _Signals:
    """The stop-signal handlers: raise Interrupted at once, or, inside ``deferred()`` (while a
    child is being spawned and registered, or while the children are being stopped), only
    note the signal; it is raised when the section ends."""

    def __init__(self):
        self.first = None     # the first stop signal received
        self.count = 0        # how many were received
        self.pending = False  # received inside a deferred section, not raised yet
        self.phase = "start-up"  # what glide is doing (for the one-line report)
        self.first_phase = None  # what it was doing when the first signal came
        self._defer = 0

    def install(self):
        for s in STOP_SIGNALS:
            signal.signal(s, self._handler)

    def _handler(self, signum, frame):
        self.count += 1
        if self.first is None:
            self.first, self.first_phase = signum, self.phase
        if self._defer:
            self.pending = True
        else:
            raise Interrupted(signum)

    @contextlib.contextmanager
    def deferred(self, raise_after=True):
        self._defer += 1
        try:
            yield
        finally:
            self._defer -= 1
        if raise_after and self._defer == 0 and self.pending:
            self.pending = False
            raise Interrupted(self.first)


class _Children:
    """The processes glide started, each the leader of its own process group."""

    def __init__(self, signals):
        self.signals = signals
        self.procs = []  # (name, Popen, log file)
        self._preexec = die_with_parent()

    def spawn(self, name, cmd, log_path, env):
        with self.signals.deferred():  # a signal now is raised once the child is registered
            log = open(log_path, "w")
            try:
                p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=subprocess.STDOUT, env=env, process_group=0,
                                     preexec_fn=self._preexec)
            except BaseException:
                log.close()
                raise
            self.procs.append((name, p, log))
        return p

    def failed(self):
        """(name, exit code) of the first child that exited, or None."""
        for name, p, _ in self.procs:
            if p.poll() is not None:
                return name, p.returncode
        return None

    def stop_all(self):
        """Stop the sim first, then the controller, then the recorder (it takes the last
        messages); signals received meanwhile are noted, not raised, so this always runs to
        the end. Idempotent."""
        with self.signals.deferred(raise_after=False):
            for name, p, _ in reversed(self.procs):
                stop_group(p, STOP_TIMEOUTS, lambda: self.signals.count)
                if name == "sim" and not self.signals.count:
                    time.sleep(0.3)
            for _, _, log in self.procs:
                log.close()

    def codes(self):
        return {name: p.returncode for name, p, _ in self.procs}


class _Progress:
    """Watches the glide for a stall: a child stopped (process state T) for STOPPED_CHILD_S,
    or the sim time standing still for ``stall_timeout_s`` wall seconds once it has started
    (not while the sim says it is paused)."""

    def __init__(self, children, stall_timeout_s):
        self.children, self.stall_timeout_s = children, stall_timeout_s
        self.sim_time = None
        self.since = time.monotonic()
        self.stopped_since = {}
        self.next_check = 0.0

    def check(self, sim_time_s, paused):
        now = time.monotonic()
        if sim_time_s != self.sim_time or paused:
            self.sim_time, self.since = sim_time_s, now
        if now >= self.next_check:
            self.next_check = now + 0.25
            for name, p, _ in self.children.procs:
                if _process_state(p.pid) in ("T", "t"):
                    first = self.stopped_since.setdefault(name, now)
                    if now - first >= STOPPED_CHILD_S:
                        return (f"{name} (pid {p.pid}) is stopped (SIGSTOP or a debugger) "
                                f"for {now - first:.1f} s")
                else:
                    self.stopped_since.pop(name, None)
        if self.sim_time is not None and now - self.since > self.stall_timeout_s:
            return (f"the sim time stood still at t = {self.sim_time:.3f} s for "
                    f"{self.stall_timeout_s:g} s (--stall-timeout-s): no child answers; "
                    f"states: " + ", ".join(f"{name} {_process_state(p.pid) or 'gone'}"
                                            for name, p, _ in self.children.procs))
        return None


def _process_state(pid):
    """The state letter of a process (R, S, D, T, Z, ...), or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def _log_tail(path, n=1):
    """The last ``n`` non-empty lines of a log, joined (for one-line errors)."""
    try:
        with open(path, errors="replace") as fh:
            lines = [line.strip() for line in fh if line.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def resolve_domain(domain_id=None):
    """(domain id, where it came from): ``domain_id``, else ROS_DOMAIN_ID, else private."""
    if domain_id is not None:
        source = "--domain-id"
    elif os.environ.get("ROS_DOMAIN_ID", "").strip():
        domain_id, source = os.environ["ROS_DOMAIN_ID"].strip(), "ROS_DOMAIN_ID"
    else:
        return os.getpid() % 200 + 1, "private: ROS_DOMAIN_ID unset, pid % 200 + 1"
    try:
        domain = int(domain_id)
    except (TypeError, ValueError):
        raise ValueError(f"{source} must be an integer 0..232, got {domain_id!r}") from None
    if not 0 <= domain <= 232:
        raise ValueError(f"{source} must be an integer 0..232, got {domain}")
    return domain, source


def normalise_namespace(ns):
    """'' for none, else an absolute ROS namespace ('robot1' -> '/robot1'); raises ValueError."""
    if ns is None or ns.strip() in ("", "/"):
        return ""
    ns = "/" + ns.strip().strip("/")
    if len(ns) > MAX_NAMESPACE:
        raise ValueError(f"namespace of {len(ns)} characters is too long (at most "
                         f"{MAX_NAMESPACE}: it prefixes every topic and service name)")
    if not re.fullmatch(r"(/[A-Za-z_][A-Za-z0-9_]*)+", ns):
        raise ValueError(f"namespace {ns!r} is not a valid ROS namespace (tokens of letters, "
                         f"digits and _, not starting with a digit, separated by /)")
    return ns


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
#: A child stopped (SIGSTOP, a debugger: process state T) for this long, s, stops the glide.
STOPPED_CHILD_S = 2.0
#: Longest namespace glide accepts, characters: it prefixes every topic and service name, and
#: the middleware limits those to 255 characters with its own prefixes and suffixes.
MAX_NAMESPACE = 100


def _log_text(path):
    try:
        with open(path, errors="replace") as fh:
            return fh.read(1 << 16)
    except OSError:
        return ""


def _ros2_run_cmd(package, exe, params, namespace):
    cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", package, exe, "--ros-args"]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    return cmd


def _recorded(log_path):
    """The recorder's own count from its exit line, or None if it did not write one."""
    try:
        with open(log_path, errors="replace") as fh:
            found = re.findall(r"record: wrote (\d+) messages", fh.read())
    except OSError:
        return None
    return int(found[-1]) if found else None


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

    ``gusts``: the sim's gusts parameter (common.GUST_SYNTAX; '' none). ``goal_deg``,
    ``heading_law`` (controller "heading" only): the turn, deg, relative to the heading of
    the initial state (the controller's goal_frame "initial"), and the law.
    ``command_interface`` (controller "kinematic_gait" only): its parameter of that name
    (``joint_trajectory``, the default, or ``joint_command``).

    Raises ValueError (bad arguments, nothing started), RuntimeError (a process failed; all
    stopped) or, when ``signals`` (installed handlers) saw a stop signal, Interrupted with
    ``.summary`` set, after every child has been stopped."""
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
        from . import common
        from snake_glider_sim.model import ModelInputError

        try:  # (the numbers now, before anything starts; the sim resolves 'lateral')
            common.check_gusts(common.parse_gusts(gusts, "--gust"), 0.0, "--gust")
        except ModelInputError as exc:
            raise ValueError(str(exc)) from None
    signals = signals or _Signals()  # not installed: only the Python default handlers act
    domain, domain_source = resolve_domain(domain_id)
    namespace = normalise_namespace(namespace)
    bag, logdir = _bag_paths(output, controller, n_links, overwrite)
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", os.path.join(
        os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data",
        "fastdds_localhost.xml"))
    # The nodes' ROS log files go with the run's logs, not into the current directory.
    env.setdefault("ROS_LOG_DIR", os.path.join(os.path.abspath(logdir), "ros_log"))
    mode = "position" if controller == "kinematic_gait" else "effort"
    sim_params = {
        "n_links": n_links, "command_mode": mode, "real_time_factor": real_time_factor,
        # recorder, controller, this monitor (and the markers node): none misses a state
        "lockstep": str(lockstep).lower(), "end_time_s": duration,
        "min_subscribers": 4 if markers else 3,
        # by name too: an onlooker (a test's watcher, rerun_view) must not make up the count
        # while the recorder is still connecting (its bag would miss the first states)
        "wait_for_nodes": ",".join(["record", controller, "glide_monitor"]),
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
    summary = {"bag": bag, "logs": logdir, "domain_id": domain, "domain_source": domain_source,
               "namespace": namespace or "/", "phase": "start-up", "started": [],
               "final_time_s": None}
    children = _Children(signals)

    def phase(name):
        summary["phase"] = signals.phase = name
    last = {}
    ok = False
    failure = None
    ctx = node = None
    try:
        try:
            phase("starting the nodes")
            # (the markers node first, so it is stopped last: sim, controller, recorder and
            # then it; its arrays are recorded: 3D for RViz / Foxglove from the bag too)
            nodes = [("markers", "snake_glider_sim", "markers",
                      {"rate_hz": float(markers_rate_hz)})] if markers else []
            nodes += [("record", "snake_glider_sim", "record", rec_params),
                      (controller, "snake_glider_control", controller,
                       {"n_links": n_links, **(controller_params or {})}),
                      ("sim", "snake_glider_sim", "sim", sim_params)]
            for name, pkg, exe, params in nodes:
                children.spawn(name, _ros2_run_cmd(pkg, exe, params, namespace),
                               os.path.join(logdir, f"{name}.log"), env)
                summary["started"].append(name)

            # Watch the run from here: one more subscriber (the sim waits for all of them), in
            # a private context that leaves signal handling to glide.
            os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE",
                                  env["FASTDDS_DEFAULT_PROFILES_FILE"])
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
            os.environ.setdefault("ROS_LOG_DIR", env["ROS_LOG_DIR"])
            # (a signal during the import of a C extension would come out as its ImportError:
            # it is raised once the import is complete instead)
            with signals.deferred():
                import rclpy
                from rclpy.context import Context
                from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
                from rclpy.node import Node
                from rclpy.signals import SignalHandlerOptions
                from snake_glider_msgs.msg import ChainState

                from . import common

            ctx = Context()
            rclpy.init(args=[], context=ctx, domain_id=domain,
                       signal_handler_options=SignalHandlerOptions.NO)
            node = Node("glide_monitor", namespace=namespace or "/", context=ctx,
                        start_parameter_services=False)
            # Raw and not spun: the states wait in the reader's queue (KEEP_LAST, the
            # newest kept) and the loop below takes them ten times a second, reading only
            # the stamp and status from the bytes; the last one is deserialised at the end.
            # (One callback per state cost this process ~1 ms per period, a quarter of the
            # stack's CPU time in lockstep: benchmarks/bench_stack.py.)
            state_sub = node.create_subscription(
                ChainState, STATE_TOPIC, lambda m: None, QoSProfile(
                    history=HistoryPolicy.KEEP_LAST, depth=MONITOR_QOS_DEPTH,
                    reliability=ReliabilityPolicy.RELIABLE), raw=True)
            state_topic = node.resolve_topic_name(STATE_TOPIC)

            def take_states():
                """Drain the queue: (sec, nanosec, status) of the newest state, or None."""
                newest = None
                for _ in range(MONITOR_QOS_DEPTH):
                    with state_sub.handle:
                        got = state_sub.handle.take_message(state_sub.msg_type, True)
                    if got is None:
                        break
                    header = common.state_header(got[0])
                    if header is not None:
                        newest, last["raw"] = header, got[0]
                return newest
            next_graph_check, sim_up, ours = 0.0, False, False
            # (a diverged or failed sim freezes: its time will not reach the duration)
            ended = {ChainState.STATUS_DIVERGED, ChainState.STATUS_FAILED}
            phase("the glide")
            t0 = time.monotonic()
            progress = _Progress(children, stall_timeout_s)
            while True:
                time.sleep(0.1)
                header = take_states() or last.get("header")
                msg = last["header"] = header
                if msg is not None:
                    summary["final_time_s"] = msg[0] + msg[1] * 1e-9
                failure = progress.check(
                    summary["final_time_s"],
                    msg is not None and msg[2] == ChainState.STATUS_PAUSED)
                if failure:
                    break
                if msg is None and time.monotonic() - t0 > startup_timeout_s:
                    failure = (f"no state within {startup_timeout_s:g} s of the start "
                               f"(--startup-timeout-s; sim: "
                               f"{_log_tail(os.path.join(logdir, 'sim.log')) or 'no output'})")
                    break
                if time.monotonic() >= next_graph_check or (msg is not None and not ours):
                    # Another simulator on this topic (a second glide on the domain without
                    # its own namespace) would feed this monitor and the bag: refuse. Until
                    # our sim is up, a state on the topic is someone else's.
                    next_graph_check = time.monotonic() + 0.5
                    publishers = len(node.get_publishers_info_by_topic(state_topic))
                    sim_up = sim_up or _SIM_READY in _log_text(os.path.join(logdir, "sim.log"))
                    if publishers > 1 or (msg is not None and not sim_up):
                        failure = (f"another simulator publishes {state_topic} on ROS domain "
                                   f"{domain}; give this glide its own --namespace or "
                                   f"--domain-id")
                        break
                    ours = sim_up and publishers == 1
                gone = children.failed()
                if gone:
                    failure = (f"{gone[0]} exited with code {gone[1]} "
                               f"({_log_tail(os.path.join(logdir, gone[0] + '.log')) or 'no output'})")
                    break
                if msg is not None and ours and (summary["final_time_s"] >= duration - 1e-6
                                        or msg[2] in ended):
                    ok = True
                    break
            if ok:
                time.sleep(0.5)  # let the recorder take the last messages
        finally:
            for attempt in range(3):  # a signal in the first lines of the cleanup: again
                try:
                    with signals.deferred(raise_after=False):
                        phase("stopping the nodes")
                        # (the monitor may have been cut anywhere: its teardown must not
                        # keep the children from being stopped)
                        with contextlib.suppress(Exception):
                            if node is not None:
                                node.destroy_node()
                        with contextlib.suppress(Exception):
                            if ctx is not None:
                                ctx.try_shutdown()
                        node = ctx = None
                        children.stop_all()
                    break
                except Interrupted:
                    continue
            summary["exit_codes"] = children.codes()
            summary["recorded"] = _recorded(os.path.join(logdir, "record.log"))
        with signals.deferred():  # a signal received while stopping: now
            pass
        if not ok:
            raise RuntimeError(f"glide did not complete: {failure}; logs in {logdir}")
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(last["raw"], ChainState)
        summary.update({
            "status": {0: "running", 1: "diverged", 2: "paused", 3: "failed"}.get(
                msg.status, str(msg.status)),
            "roll_deg": math.degrees(msg.roll_pitch_yaw[0]),
            "pitch_deg": math.degrees(msg.roll_pitch_yaw[1]),
            "phi_deg": math.degrees(msg.euler[0]), "psi_deg": math.degrees(msg.euler[1]),
            # heading (model.heading): direction of the horizontal centre-of-mass velocity
            "heading_deg": math.degrees(math.atan2(msg.com_velocity.y, msg.com_velocity.x)),
            "wind_m_s": (msg.wind_velocity.x, msg.wind_velocity.y, msg.wind_velocity.z),
        })
        if rrd:
            phase("writing the .rrd")
            rrd_path = bag + ".rrd"
            try:
                with signals.deferred():  # (the import: as rclpy's above)
                    from .replay import ReplayError, mcap_to_rrd

                try:
                    mcap_to_rrd(bag, rrd_path)
                    summary["rrd"] = rrd_path
                except ReplayError as exc:
                    summary["rrd_error"] = str(exc)
            except Interrupted:
                with contextlib.suppress(OSError):
                    os.remove(rrd_path)  # half written
                raise
        phase("done")
        return summary
    except Interrupted as exc:
        summary["interrupted_during"] = signals.first_phase or summary["phase"]
        exc.summary = summary
        raise


def _split_ros_args(argv):
    """(glide's own arguments, the namespace of ``--ros-args -r __ns:=NS`` or None)."""
    own, ns, in_ros, i = [], None, False, 0
    while i < len(argv):
        a = argv[i]
        if a == "--ros-args":
            in_ros = True
        elif in_ros and a == "--":
            in_ros = False
        elif in_ros:
            rule = argv[i + 1] if a in ("-r", "--remap") and i + 1 < len(argv) else None
            m = re.fullmatch(r"__ns:=(.*)", rule or "")
            if not m:
                raise ValueError(f"--ros-args {a} {rule or ''}".rstrip() + ": glide understands "
                                 "only '-r __ns:=NAMESPACE' (it moves the whole stack)")
            if ns is not None and normalise_namespace(ns) != normalise_namespace(m.group(1)):
                raise ValueError(f"two namespaces given: {ns} and {m.group(1)}")
            ns = m.group(1)
            i += 1
        else:
            own.append(a)
        i += 1
    return own, ns


def _interrupted_line(exc):
    name = signal.Signals(exc.signum).name
    s = exc.summary or {}
    phase = s.get("interrupted_during", "start-up")
    where = f"during {phase}"
    if phase == "the glide" and s.get("final_time_s") is not None:
        where += f" (t = {s['final_time_s']:.2f} s)"
    started = s.get("started") or []
    if not started:
        return f"glide: interrupted by {name} {where}; nothing was started"
    codes = s.get("exit_codes") or {}
    done = ", ".join(f"{n} ({codes.get(n)})" for n in reversed(started))
    rec = s.get("recorded")
    bag = (f"bag {s['bag']} ({rec} messages)" if rec is not None
           else f"no finished bag at {s['bag']}")
    rrd = (f"; no .rrd (replay {s['bag']} writes it)" if phase == "writing the .rrd" else "")
    return (f"glide: interrupted by {name} {where}; stopped {done}; {bag}{rrd}; "
            f"logs in {s.get('logs')}")


def main(argv=None):
    signals = _Signals()
    signals.install()  # before anything is started
    try:
        return _main(argv if argv is not None else sys.argv[1:], signals)
    except Interrupted as exc:
        with signals.deferred(raise_after=False):
            print(_interrupted_line(exc), file=sys.stderr, flush=True)
        return 128 + exc.signum


def _main(argv, signals):
    ap = argparse.ArgumentParser(
        description="Glide: sim + controller + recorder as ROS 2 processes",
        epilog="Also: --ros-args -r __ns:=NS (the same as --namespace NS).")
    ap.add_argument("--controller", choices=CONTROLLERS, default="lqr")
    ap.add_argument("--n-links", type=int, default=3)
    ap.add_argument("--duration", type=float, default=15.0, help="sim seconds")
    ap.add_argument("--phi-deg", type=float, default=30.0)
    ap.add_argument("--psi-deg", type=float, default=40.0)
    ap.add_argument("--output", default=None,
                    help="bag folder to write (default bags/glide_<controller>_n<N>_<time>_<pid>)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing --output")
    ap.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    ap.add_argument("--real-time-factor", type=float, default=0.0)
    ap.add_argument("--no-lockstep", action="store_true")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain (default: ROS_DOMAIN_ID, else a private one)")
    ap.add_argument("--namespace", default=None,
                    help="namespace of sim, controller and recorder (/clock stays global)")
    ap.add_argument("--no-markers", action="store_true",
                    help="do not start the markers node (visualization_msgs/MarkerArray on "
                         "markers, for RViz and Foxglove)")
    ap.add_argument("--markers-rate-hz", type=float, default=30.0,
                    help="display rate of the markers, Hz of sim time (default 30)")
    ap.add_argument("--goal-deg", type=float, default=None,
                    help="--controller heading: turn by this many degrees from the heading of "
                         "the initial state (+ left, counter-clockwise seen from above); "
                         "default 0 (hold the initial heading). From the default perturbed "
                         "start the LQR's recovery alone turns the 3-chain by about 24 deg; "
                         "--phi-deg 0 --psi-deg 0 starts at the fixed point's attitude")
    ap.add_argument("--heading-law", choices=HEADING_LAWS, default=None,
                    help="--controller heading: 'undulation' (torque undulation switched by "
                         "the heading error, the paper's proposal; default) or 'yaw_feedback' "
                         "(LQR with a yaw term)")
    ap.add_argument("--gust", action="append", default=[], metavar="PEAK,LENGTH,DIRECTION,START",
                    help="a 1-cosine gust: peak speed m/s, full length m (duration = length / "
                         "9 m/s), direction lateral (horizontal, 90 deg left of the initial "
                         "heading), vertical (up), -lateral, -vertical, or X,Y,Z (inertial, Z "
                         "up; e.g. 3,10,0,1,0,4), start in s of sim time; repeat for more "
                         "(e.g. --gust 3,10,lateral,4)")
    ap.add_argument("--command-interface", choices=GAIT_INTERFACES, default=None,
                    help="--controller kinematic_gait: joint_trajectory (default: the shape "
                         "0.3 s ahead with each state, trajectory_msgs/JointTrajectory) or "
                         "joint_command (one command per state)")
    ap.add_argument("--stall-timeout-s", type=float, default=DEFAULT_STALL_TIMEOUT_S,
                    help="give up when the sim time has not moved for this many wall seconds "
                         f"(a paused sim excepted; default {DEFAULT_STALL_TIMEOUT_S:g}); there "
                         "is no limit on the glide's total wall time")
    ap.add_argument("--startup-timeout-s", type=float, default=DEFAULT_STARTUP_TIMEOUT_S,
                    help="give up when no state came within this many wall seconds of the "
                         f"start (default {DEFAULT_STARTUP_TIMEOUT_S:g}: a fresh install "
                         "compiles the model's kernels first)")
    ap.add_argument("--no-clock", action="store_true",
                    help="the sim does not publish /clock (another sim on the domain does); "
                         "the recorder then stamps with wall time")
    try:
        own, ros_ns = _split_ros_args(list(argv))
    except ValueError as exc:
        print(f"glide: error: {exc}", file=sys.stderr)
        return 2
    args = ap.parse_args(own)
    ns = args.namespace
    try:
        if ns is not None and ros_ns is not None and \
                normalise_namespace(ns) != normalise_namespace(ros_ns):
            raise ValueError(f"--namespace {ns} and --ros-args -r __ns:={ros_ns} disagree")
        s = run_glide(args.controller, args.n_links, args.duration, args.phi_deg, args.psi_deg,
                      args.output, not args.no_rrd, args.domain_id, args.real_time_factor,
                      not args.no_lockstep, namespace=ns if ns is not None else ros_ns,
                      publish_clock=not args.no_clock, overwrite=args.overwrite,
                      signals=signals, markers=not args.no_markers,
                      markers_rate_hz=args.markers_rate_hz, gusts=";".join(args.gust),
                      goal_deg=args.goal_deg, heading_law=args.heading_law,
                      command_interface=args.command_interface,
                      stall_timeout_s=args.stall_timeout_s,
                      startup_timeout_s=args.startup_timeout_s)
    except ValueError as exc:
        print(f"glide: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"glide: error: {exc}", file=sys.stderr)
        return 1
    print(f"glide ({args.controller}, n = {args.n_links}) from phi_i = {args.phi_deg:g}, "
          f"psi_i = {args.psi_deg:g} deg: {s['status']} at t = {s['final_time_s']:.2f} s")
    print(f"  final roll {s['roll_deg']:.2f} deg, pitch {s['pitch_deg']:.2f} deg "
          f"(link 1: phi {s['phi_deg']:.2f}, psi {s['psi_deg']:.2f} deg), heading "
          f"{s['heading_deg']:.1f} deg")
    print(f"  ROS domain {s['domain_id']} ({s['domain_source']}), namespace {s['namespace']}")
    rec = s.get("recorded")
    bag = _shown_path(s["bag"])
    print(f"  bag:   {bag}" + (f"  ({rec} messages)" if rec is not None else ""))
    print(f"  logs:  {_shown_path(s['logs'])}")
    if "rrd" in s:
        rrd = _shown_path(s["rrd"])
        print(f"  Rerun: {rrd}   view: {_command('rerun')} {rrd}")
    print(f"  replay: {_command('ros2')} run snake_glider_sim replay {bag} --output out.rrd")
    if "rrd_error" in s:
        print(f"glide: error: .rrd not written: {s['rrd_error']}", file=sys.stderr)
        return 1
    return 0 if s["status"] not in ("diverged", "failed") else 1


def _shown_path(path):
    """``path`` as the summary prints it: relative to the current directory when it lies
    under it, else absolute (so that every command printed works from here), shell-quoted."""
    import shlex

    full = os.path.abspath(path)
    rel = os.path.relpath(full)
    return shlex.quote(rel if not rel.startswith("..") else full)


def _command(name):
    """The command ``name`` (rerun, ros2) of this environment, the venv's next to this
    Python, as a path that works from here; else the bare name (found on PATH)."""
    here = os.path.join(os.path.dirname(sys.executable), name)
    return _shown_path(here) if os.access(here, os.X_OK) else name


if __name__ == "__main__":
    sys.exit(main())
