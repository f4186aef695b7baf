"""Plumbing shared by the ROS 2 nodes: environment, clean spin/shutdown, message conversion.

This is the only place where the model's state vector meets ROS messages; the physics stays
in snake_glider_sim.model.
"""
from __future__ import annotations

import os
import signal
import sys
import threading

import numpy as np

# The wheels' ament index lives in the venv prefix; ament_index_python raises without it.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# Fast DDS transports on the loopback interface (and shared memory) only.
FASTDDS_PROFILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                               "data", "fastdds_localhost.xml")
os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", FASTDDS_PROFILE)

#: Topic and service names (relative, so a namespace or remapping moves them all), except
#: /clock and /diagnostics: absolute because use_sim_time nodes and ROS's
#: diagnostic_aggregator listen exactly there.
STATE_TOPIC = "state"
COMMAND_TOPIC = "joint_command"
#: Position mode's timed commands (trajectory_msgs/JointTrajectory, ros2_control's convention).
TRAJECTORY_TOPIC = "joint_trajectory"
JOINT_STATES_TOPIC = "joint_states"
DIAGNOSTICS_TOPIC = "/diagnostics"
CLOCK_TOPIC = "/clock"
#: The robot of ROS's conventions (model.robot_description): TF on the absolute topics every
#: TF tool listens to (frames prefixed per robot), the URDF and odometry relative, as
#: robot_state_publisher and the usual odometry publishers name them.
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
ROBOT_DESCRIPTION_TOPIC = "robot_description"
ODOM_TOPIC = "odom"

#: Largest chain the nodes accept (simulator start-up, parameters, reset service, state
#: messages to controllers): bounds memory and the time of one step (~2 ms of RK4 at 100).
MAX_LINKS = 100


def time_to_msg(t_s):
    from builtin_interfaces.msg import Time

    sec = int(np.floor(t_s))
    nanosec = int(round((t_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=sec, nanosec=nanosec)


def msg_to_time(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def state_header(cdr):
    """``(sec, nanosec, status, step)`` of a serialised snake_glider_msgs/ChainState, read
    straight from its CDR bytes (no deserialisation: what a node that only watches the time
    or forwards bytes needs), or None when the bytes cannot be a ChainState.

    Layout after the 4-byte encapsulation header (alignment counted from its end): Header
    (stamp: int32 sec, uint32 nanosec; frame_id: uint32 length + bytes), uint8 status, then
    uint64 step aligned to 8 bytes.
    """
    import struct

    if len(cdr) < 16 or cdr[0] != 0 or cdr[1] not in (0, 1):
        return None
    endian = "<" if cdr[1] == 1 else ">"
    sec, nanosec, length = struct.unpack_from(endian + "iII", cdr, 4)
    pos = 16 + length  # status
    step_at = 4 + ((pos + 1 - 4 + 7) // 8) * 8
    if step_at + 8 > len(cdr):
        return None
    return sec, nanosec, cdr[pos], struct.unpack_from(endian + "Q", cdr, step_at)[0]


#: Most gusts one simulator holds at a time (the gusts parameter and the start_gust service
#: together; ended gusts are dropped when a new one starts): bounds the cost of a period.
MAX_GUSTS = 100
#: Direction keywords of a gust specification (parse_gusts), resolved against the heading h
#: of the run's initial state (the direction of its horizontal centre-of-mass velocity):
#: lateral = horizontal, 90 deg left of h, (-sin h, cos h, 0); vertical = up, (0, 0, 1); a
#: leading '-' reverses either (-lateral: to the right, -vertical: a down-gust).
GUST_DIRECTIONS = ("lateral", "vertical")
GUST_SYNTAX = ("PEAK,LENGTH,DIRECTION,START (m/s, m, lateral|vertical|-lateral|-vertical|X:Y:Z, "
               "s of sim time), several separated by ';'; or PEAK,LENGTH,X,Y,Z,START")


def parse_gusts(text, what="gusts"):
    """The gusts of a specification string (the sim's ``gusts`` parameter, glide's --gust):
    a list of (peak_m_s, length_m, direction, start_s), ``direction`` a keyword of
    GUST_DIRECTIONS (with an optional leading '-') or an (x, y, z) tuple. The syntax only;
    the values are checked by model.wind.Gust (check_gusts). ModelInputError naming the
    problem otherwise."""
    from snake_glider_sim.model import ModelInputError

    if not isinstance(text, str):
        raise ModelInputError(f"{what} must be a string ({GUST_SYNTAX})")
    items = [item.strip() for item in text.split(";")]
    items = [item for item in items if item]
    if len(items) > MAX_GUSTS:
        raise ModelInputError(f"{what}: at most {MAX_GUSTS} gusts, got {len(items)}")
    out = []
    for k, item in enumerate(items):
        where = f"{what}: gust {k + 1} {item[:40]!r}"
        fields = [f.strip() for f in item.split(",")]
        if len(fields) == 6:
            fields = [fields[0], fields[1], ":".join(fields[2:5]), fields[5]]
        if len(fields) != 4:
            raise ModelInputError(f"{where} must be {GUST_SYNTAX}")
        numbers = []
        for name, f in zip(("PEAK", "LENGTH", "START"), (fields[0], fields[1], fields[3])):
            try:
                numbers.append(float(f))
            except ValueError:
                raise ModelInputError(f"{where}: {name} {f[:20]!r} is not a number") from None
        d = fields[2].lower()
        if d.lstrip("-") in GUST_DIRECTIONS and d.count("-") <= 1:
            direction = d
        else:
            parts = d.split(":")
            try:
                direction = tuple(float(v) for v in parts)
            except ValueError:
                direction = ()
            if len(direction) != 3:
                raise ModelInputError(f"{where}: DIRECTION {fields[2][:20]!r} must be lateral, "
                                      "vertical (either with a leading '-') or X:Y:Z")
        out.append((numbers[0], numbers[1], direction, numbers[2]))
    return out


def gust_direction(direction, heading_rad):
    """Inertial (x, y, z) of a parsed gust direction for a run whose initial heading is
    ``heading_rad`` (see GUST_DIRECTIONS)."""
    import math

    if not isinstance(direction, str):
        return tuple(direction)
    sign = -1.0 if direction.startswith("-") else 1.0
    if direction.lstrip("-") == "vertical":
        return (0.0, 0.0, sign)
    return (-sign * math.sin(heading_rad), sign * math.cos(heading_rad), 0.0)


def check_gusts(parsed, heading_rad=0.0, what="gusts"):
    """model.wind.Gust objects of parse_gusts' output (ModelInputError names the gust)."""
    from snake_glider_sim.model import ModelInputError
    from snake_glider_sim.model.wind import Gust

    gusts = []
    for k, (peak, length, direction, start) in enumerate(parsed):
        try:
            gusts.append(Gust(start, peak, length, gust_direction(direction, heading_rad)))
        except ModelInputError as exc:
            raise ModelInputError(f"{what}: gust {k + 1}: {exc}") from None
    return gusts


def state_from_msg(model, msg):
    """The model's state vector from a snake_glider_msgs/ChainState (raises on mismatch)."""
    from snake_glider_sim.model import ModelInputError

    if msg.n_links != model.n:
        raise ModelInputError(f"state message has n_links={msg.n_links}, controller was "
                              f"built for {model.n}")
    return model.make_state(
        position=(msg.head_position.x, msg.head_position.y, msg.head_position.z),
        euler=msg.euler,
        velocity=(msg.head_velocity.x, msg.head_velocity.y, msg.head_velocity.z),
        omega=(msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z),
        theta=msg.shape_angle, theta_dot=msg.shape_rate)


class Interrupted(Exception):
    """A stop signal (SIGINT or SIGTERM) during a node's start-up."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class SignalPolicy:
    """Python's SIGINT and SIGTERM handler of a node process (installed by run_node, which
    starts rclpy without its signal handlers; spin_until_shutdown installs them when the
    node spins, and then rclpy's handler, which shuts the context down, runs first and
    chains here).

    Before spinning (start-up, which may compile kernels for tens of seconds) either signal
    raises :class:`Interrupted`: the start-up stops at once, with one line. While spinning
    it does not: the shut-down context already ends the spin at a clean point between
    callbacks (ExternalShutdownException), whereas an exception raised as well lands
    wherever the main thread is, inside a callback or the executor's bookkeeping: a state
    published but neither logged nor counted (seen: a live Rerun log one row longer than the
    count), a bag message half written. A second signal while spinning raises, for a
    callback that does not return.

    The exception of a start-up signal can be lost on its way: raised inside a ctypes
    callback (llvmlite's object cache, while Numba compiles) it is printed and ignored, and
    the compilation then fails with an error of its own or goes on. ``startup_signal`` keeps
    the first signal, so run_node still stops with the one line."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.spinning = False
        self.received = 0
        self.startup_signal = None  # (an Interrupted: the first signal before spinning)

    def install(self):
        for s in self.SIGNALS:
            signal.signal(s, self)
        # (the lost exception is otherwise printed as "Exception ignored ..." with a
        # traceback: the one line is run_node's)
        default = sys.unraisablehook

        def hook(unraisable):
            if not isinstance(unraisable.exc_value, Interrupted):
                default(unraisable)
        sys.unraisablehook = hook

    def __call__(self, signum, frame):
        self.received += 1
        if not self.spinning and self.startup_signal is None:
            self.startup_signal = Interrupted(signum)
        if not self.spinning or self.received > 1:
            raise Interrupted(signum)


def _interrupted(exc):
    """The Interrupted behind ``exc`` (itself, or the cause of the SystemError Numba makes of
    an exception raised while compiled code runs), else None."""
    for e in (exc, exc.__cause__, exc.__context__):
        if isinstance(e, Interrupted):
            return e
    return None


def spin_until_shutdown(node, signals=None):
    """Spin; on Ctrl-C or SIGTERM destroy the node and shut down cleanly (exit code 0).
    ``signals``: the process's SignalPolicy, told when spinning starts."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation

    try:
        if signals is not None:
            # rclpy's handlers from now on (run_node started without them): they shut the
            # context down, which ends the spin, and chain to the SignalPolicy (installed
            # first: a signal in between raises, as during the start-up)
            from rclpy.signals import SignalHandlerOptions, install_signal_handlers

            install_signal_handlers(SignalHandlerOptions.ALL)
            signals.spinning = True
        rclpy.spin(node)
    except (KeyboardInterrupt, Interrupted, ExternalShutdownException):
        pass
    except SystemError as exc:
        # A signal's exception raised while a compiled (Numba) call runs comes out as
        # "returned a result with an exception set", the exception as its cause: the
        # requested shutdown too. Anything else is re-raised.
        if not (_interrupted(exc) or isinstance(exc.__cause__ or exc.__context__,
                                                KeyboardInterrupt)):
            raise
    except rclpy_implementation.RCLError:
        # A signal shuts the context down while a callback is running (a publish, a wait
        # set): that is the requested shutdown, not a failure. Anything else is re-raised.
        if node.context.ok():
            raise
    finally:
        closer = getattr(node, "close", None)
        if closer is not None:
            closer()
        node.destroy_node()
        rclpy.try_shutdown()


def guarded(node, callback, parameters=False):
    """``callback`` wrapped so that an unexpected exception is logged (throttled) and counted
    in ``node.callback_errors`` instead of ending the node: no message, service call or
    parameter change may kill it. A service answers success=False with the error; a
    parameter callback refuses the change. Errors during shutdown still propagate."""
    import functools

    @functools.wraps(callback)
    def wrapper(*args):
        try:
            return callback(*args)
        except Exception as exc:
            if not node.context.ok():
                raise  # the requested shutdown (spin_until_shutdown handles it)
            node.callback_errors = getattr(node, "callback_errors", 0) + 1
            text = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
            node.get_logger().error(f"{callback.__name__} failed ({text}); the node goes on",
                                    throttle_duration_sec=5.0)
            if parameters:
                from rcl_interfaces.msg import SetParametersResult

                return SetParametersResult(successful=False, reason=f"internal error: {text}")
            if len(args) == 2 and hasattr(args[1], "success"):  # a service's response
                args[1].success = False
                args[1].message = f"internal error: {text}"
                return args[1]
            return None

    return wrapper


_libc = []


def release_free_memory():
    """Give freed heap memory back to the OS (glibc malloc_trim). A flood of refused large
    messages leaves the heap grown by their buffers (glibc raises its mmap threshold after
    freeing big blocks, so later ones come from the heap); trimming returns it. No-op off
    glibc."""
    import ctypes

    if not _libc:
        try:
            _libc.append(ctypes.CDLL("libc.so.6").malloc_trim)
        except (OSError, AttributeError):
            _libc.append(None)
    if _libc[0] is not None:
        _libc[0](0)


def _params_file_error(argv):
    """A one-line reason if a ``--params-file`` argument names a missing or malformed YAML
    file (rcl's own error names neither the problem's line nor the file clearly), else None."""
    import yaml

    args = list(argv or [])
    for i, arg in enumerate(args):
        if arg != "--params-file" or i + 1 >= len(args):
            continue
        path = args[i + 1]
        if not os.path.isfile(path):
            return f"--params-file {path}: file not found (or not a regular file)"
        try:
            with open(path, encoding="utf-8") as fh:
                data = yaml.safe_load(fh)
        except (OSError, UnicodeDecodeError) as exc:
            return f"--params-file {path}: cannot be read ({type(exc).__name__})"
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            return f"--params-file {path}: not valid YAML{where}"
        if not isinstance(data, dict) or not all(
                isinstance(v, dict) and isinstance(v.get("ros__parameters", {}), dict)
                for v in data.values()):
            return (f"--params-file {path}: must map node names to "
                    "{ros__parameters: {name: value}}")
    return None


#: Largest ROS_DOMAIN_ID Fast DDS can map to ports with the default port base.
MAX_DOMAIN_ID = 232


def environment_error(env=None):
    """The problem with the environment variables a node reads before rcl does, or None:
    ROS_DOMAIN_ID outside 0..232 (Fast DDS prints multi-line errors and the node exits 1),
    FASTDDS_DEFAULT_PROFILES_FILE naming no readable file (Fast DDS would go on without the
    localhost-only profile, listening on every interface)."""
    env = os.environ if env is None else env
    domain = env.get("ROS_DOMAIN_ID", "").strip()
    if domain:
        try:
            ok = 0 <= int(domain) <= MAX_DOMAIN_ID
        except ValueError:
            ok = False
        if not ok:
            return (f"ROS_DOMAIN_ID must be an integer 0..{MAX_DOMAIN_ID}, got "
                    f"{_show_text(domain)}")
    profile = env.get("FASTDDS_DEFAULT_PROFILES_FILE", "")
    if profile and not (os.path.isfile(profile) and os.access(profile, os.R_OK)):
        return (f"FASTDDS_DEFAULT_PROFILES_FILE={_show_text(profile)} is not a readable file "
                f"(unset it to use snake_glider's localhost-only profile)")
    return None


def _show_text(value, limit=100):
    """``value`` quoted for an error line, cut to ``limit`` characters."""
    text = str(value)
    return repr(text if len(text) <= limit else text[:limit] + "...") + (
        f" ({len(text)} characters)" if len(text) > limit else "")


#: A /clock step forward larger than this (s of sim time) from the newest accepted clock is
#: not believed (a forged 2**31-1 s made a bag "68 years" long); a step back is taken (the
#: simulator restarts its clock at 0 on a reset).
MAX_CLOCK_JUMP_S = 3600.0


class ClockGuard:
    """Plausibility of the /clock a use_sim_time node lives by: a negative time is refused
    (rclpy's time source raised on it and the node died), and so is a forward jump of more
    than MAX_CLOCK_JUMP_S; a step back is taken and counted (a reset). Counts: ``refused``,
    ``went_back``."""

    def __init__(self):
        self.last_ns = None
        self.refused = 0
        self.went_back = 0

    def check(self, sec, nanosec):
        """None if the clock (sec, nanosec) may be taken, else why not."""
        if sec < 0:
            self.refused += 1
            return f"negative time {sec} s"
        ns = sec * 1_000_000_000 + nanosec
        if self.last_ns is not None and ns - self.last_ns > MAX_CLOCK_JUMP_S * 1e9:
            self.refused += 1
            return (f"a jump of {(ns - self.last_ns) * 1e-9:.0f} s ahead (more than "
                    f"{MAX_CLOCK_JUMP_S:g} s in one step)")
        if self.last_ns is not None and ns < self.last_ns:
            self.went_back += 1
        self.last_ns = ns
        return None


def guard_sim_time(node):
    """Put a ClockGuard in front of rclpy's time source of ``node`` (its /clock subscription,
    now or when use_sim_time is set later); refusals are logged once, then counted
    (``node.clock_guard``)."""
    source = getattr(node, "_time_source", None)
    if source is None:
        return None
    rule = ClockGuard()
    original = source.clock_callback
    logged = set()

    def clock_callback(msg):
        problem = rule.check(msg.clock.sec, msg.clock.nanosec)
        if problem is None:
            if rule.went_back and "back" not in logged:
                logged.add("back")
                node.get_logger().info("/clock went back (a reset of the simulator?): "
                                       "sim time taken from the new value")
            return original(msg)
        if "refused" not in logged:
            logged.add("refused")
            node.get_logger().warning(f"/clock refused: {problem}; the node's sim time stays "
                                      "at the last plausible value (further ones counted)")

    source.clock_callback = clock_callback  # (used when the subscription is made later)
    sub = getattr(source, "_clock_sub", None)
    if sub is not None:
        sub.callback = clock_callback
    node.clock_guard = rule
    return rule


def run_node(node_factory, argv=None):
    """Init rclpy, build the node (a one-line error and exit 2 on bad parameters), spin."""
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.impl.implementation_singleton import rclpy_implementation

    from snake_glider_sim.model import ModelInputError

    args = argv if argv is not None else sys.argv
    problem = environment_error() or _params_file_error(args)
    signals = None
    if problem is None and threading.current_thread() is threading.main_thread():
        signals = SignalPolicy()
        signals.install()
    if problem is None:
        try:
            # Without rclpy's signal handlers until the node spins: under load its handler
            # thread sometimes did not pass the first SIGINT of the start-up on (the node
            # went on compiling; fresh-clone CI, test_node_signals); the SignalPolicy
            # alone stops a start-up. spin_until_shutdown installs rclpy's.
            from rclpy.signals import SignalHandlerOptions

            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO
                       if signals is not None else None)
        except Interrupted as exc:
            print(f"interrupted by {exc} during start-up", file=sys.stderr)
            return 128 + exc.signum
        except rclpy_implementation.RCLError as exc:
            # (e.g. a params file that is YAML but not rcl's layout); rcl's own text carries
            # source locations of the wheel's build, cut off at the first " at /".
            problem = " ".join(str(exc).split(", at /")[0].split())
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    def startup_signal():
        return signals.startup_signal if signals is not None else None

    try:
        node = node_factory()
    except Exception as exc:  # noqa: BLE001  (sorted below: a signal's, the user's, a bug)
        # A stop signal during start-up (e.g. while the kernels compile): stop, one line,
        # whatever the exception it became on its way (SystemError out of compiled code;
        # an error of Numba's own when a ctypes callback swallowed it).
        stop = _interrupted(exc) or startup_signal()
        if stop is not None:
            print(f"interrupted by {stop} during start-up", file=sys.stderr)
            rclpy.try_shutdown()
            return 128 + stop.signum
        if isinstance(exc, (ModelInputError, ValueError, ParameterException, TypeError,
                            OSError)):
            # One line, no traceback: a bad parameter is the user's input, not our bug.
            print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
            rclpy.try_shutdown()
            return 2
        raise
    if startup_signal() is not None:  # (its exception swallowed, the start-up went on)
        print(f"interrupted by {startup_signal()} during start-up", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        return 128 + startup_signal().signum
    guard_sim_time(node)
    spin_until_shutdown(node, signals)
    return 0


# ---------------------------------------------------------------------------- serialised states
# The simulator publishes its messages as bytes built here (rclpy's publish of bytes sends
# them as they are): a template per chain (everything that does not change from one period to
# the next: frame id, joint names, array lengths) and, per period, one scatter of the numbers
# into it. The bytes are those rclpy.serialization.serialize_message gives for the same
# message (tested): XCDR1 little-endian (encapsulation 00 01 00 00), each primitive aligned to
# its size counted from the end of the 4-byte encapsulation header.
class _CdrWriter:
    def __init__(self):
        self.b = bytearray(b"\x00\x01\x00\x00")
        self.padding = []  # byte ranges of alignment padding (other writers leave garbage)

    def align(self, k):
        pad = (-(len(self.b) - 4)) % k
        if pad:
            self.padding.append((len(self.b), len(self.b) + pad))
        self.b += bytes(pad)

    def mask(self, *variable):
        """Boolean array over the bytes: True where a message of this template must have the
        template's byte (not padding, not the ``variable`` (start, stop) ranges)."""
        m = np.ones(len(self.b), bool)
        for a, b in self.padding + list(variable):
            m[a:b] = False
        return m

    def put(self, fmt, value):
        import struct

        size = struct.calcsize(fmt)
        self.align(size)
        at = len(self.b)
        self.b += struct.pack("<" + fmt, value)
        return at

    def string(self, s):
        data = s.encode("utf-8")
        self.put("I", len(data) + 1)
        self.b += data + b"\0"

    def f64(self, count, sequence):
        """``count`` float64 slots (a sequence gets its uint32 length first; an empty one has
        no alignment after it); the offset of the first slot."""
        if sequence:
            self.put("I", count)
        if count:
            self.align(8)
        at = len(self.b)
        self.b += bytes(8 * count)
        return at


def _stamp_parts(t_s):
    """(sec, nanosec) of a sim time, as time_to_msg."""
    sec = int(np.floor(t_s))
    nanosec = int(round((t_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return sec, nanosec


class StateEncoder:
    """Serialised snake_glider_msgs/ChainState, sensor_msgs/JointState and rosgraph_msgs/Clock
    of a chain of ``n_links`` links from a vector of ``size`` numbers: those of
    :meth:`model.stepper.ChainSimulator.outputs` (layout :func:`model.stepper.output_layout`) followed by the wind
    velocity (3, ``layout["wind_velocity"]``): no Python message object, no per-field loop."""

    FRAME_ID = "world"

    def __init__(self, n_links, joint_names):
        from snake_glider_sim.model.stepper import output_layout

        # fast.outputs' numbers, then the wind at the stamp (inertial, m/s: the simulator
        # fills it from model.wind, fast.outputs does not).
        self.layout = dict(output_layout(n_links))
        end = self.layout["aero_force"].stop
        self.layout["wind_velocity"] = slice(end, end + 3)
        self.size = end + 3
        nj = n_links - 1
        w = _CdrWriter()
        self._sec = w.put("i", 0)
        self._nsec = w.put("I", 0)
        w.string(self.FRAME_ID)
        self._status = w.put("B", 0)
        self._step = w.put("Q", 0)
        w.put("I", n_links)
        w.put("I", len(joint_names))
        for name in joint_names:
            w.string(name)
        # Every number after the names sits in an 8-byte slot (a sequence's uint32 length and
        # its padding take one slot): the numbers go in as one float64 view of the tail.
        fields = (("head_position", 3, False), ("orientation", 4, False), ("euler", 3, False),
                  ("roll_pitch_yaw", 3, False), ("head_velocity", 3, False),
                  ("angular_velocity", 3, False), ("com_velocity", 3, False),
                  ("shape_angle", nj, True), ("shape_rate", nj, True),
                  ("joint_position", nj, True), ("joint_velocity", nj, True),
                  ("joint_effort", nj, True), ("link_points", 3 * (n_links + 1), True),
                  ("angle_of_attack", n_links, True), ("sweep", n_links, True),
                  ("aero_force", 3 * n_links, True), ("wind_velocity", 3, False))
        slots = []
        tail = None
        for name, count, seq in fields:
            count_here = count // 3 if name in ("link_points", "aero_force") else count
            if seq:
                w.put("I", count_here)
            w.align(8)
            at = len(w.b)
            w.b += bytes(8 * count)
            tail = at if tail is None else tail
            slots.append(np.arange(count) + (at - tail) // 8)
        self._tail = tail
        self._slots = np.concatenate(slots)
        self._template = bytes(w.b)
        # What decode() compares: everything but padding, stamp, status, step and numbers.
        self._mask = w.mask((self._sec, self._nsec + 4), (self._status, self._status + 1),
                            (self._step, self._step + 8))
        self._mask[tail:] = False
        tail_slots = np.zeros((len(w.b) - tail) // 8, bool)
        tail_slots[self._slots] = True
        for k in np.flatnonzero(~tail_slots):  # sequence lengths: the 4 bytes of the count
            self._mask[tail + 8 * k:tail + 8 * k + 4] = True
        self._template_arr = np.frombuffer(self._template, np.uint8)
        # JointState: header, name[], position[], velocity[], effort[].
        j = _CdrWriter()
        self._js_sec = j.put("i", 0)
        self._js_nsec = j.put("I", 0)
        j.string(self.FRAME_ID)
        j.put("I", len(joint_names))
        for name in joint_names:
            j.string(name)
        js_slots = [j.f64(nj, True) for _ in range(3)]
        self._js_template = bytes(j.b)
        self._js_tail = js_slots[0]
        self._js_slots = np.concatenate([np.arange(nj) + (at - js_slots[0]) // 8
                                         for at in js_slots])
        lay = self.layout
        self._js_values = np.r_[np.arange(lay["joint_position"].start, lay["joint_position"].stop),
                                np.arange(lay["joint_velocity"].start, lay["joint_velocity"].stop),
                                np.arange(lay["joint_effort"].start, lay["joint_effort"].stop)]

    def decode(self, raw):
        """(sec, nanosec, status, values) of a serialised ChainState that has exactly this
        template's layout (this n_links, these joint names and frame id, these array lengths),
        else None (decode it the general way). ``values``: a fresh array, layout as encode's."""
        import struct

        if len(raw) != len(self._template):
            return None
        arr = np.frombuffer(raw, np.uint8)
        if not np.array_equal(arr[self._mask], self._template_arr[self._mask]):
            return None
        sec, nsec = struct.unpack_from("<iI", raw, self._sec)
        status = raw[self._status]
        values = np.frombuffer(raw, "<f8", offset=self._tail)[self._slots]
        return sec, nsec, status, values

    def encode(self, t_s, status, step, values):
        """(state bytes, joint_states bytes, clock bytes) for sim time ``t_s`` (s)."""
        import struct

        sec, nsec = _stamp_parts(t_s)
        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, self._sec, sec, nsec)
        struct.pack_into("<B", buf, self._status, status)
        struct.pack_into("<Q", buf, self._step, step)
        np.frombuffer(buf, "<f8", offset=self._tail)[self._slots] = values
        js = bytearray(self._js_template)
        struct.pack_into("<iI", js, self._js_sec, sec, nsec)
        np.frombuffer(js, "<f8", offset=self._js_tail)[self._js_slots] = values[self._js_values]
        clock = struct.pack("<4siI", b"\x00\x01\x00\x00", sec, nsec)
        return bytes(buf), bytes(js), clock


#: Sizes of the CDR primitive types (rosidl names), bytes.
_CDR_SIZES = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2,
              "uint16": 2, "wchar": 2, "int32": 4, "uint32": 4, "float": 4, "int64": 8,
              "uint64": 8, "double": 8}


def cdr_layout(msg):
    """(padding ranges, end) of ``msg``'s XCDR1 serialisation, as byte offsets in the
    serialised buffer (its 4-byte encapsulation header included): where alignment leaves
    bytes unwritten and where the last field ends. Walks the message's own rosidl type
    description (SLOT_TYPES), so any message type works; wide strings are not supported."""
    from rosidl_parser import definition as d

    pads = []

    def align(off, k):
        pad = (-(off - 4)) % k
        if pad:
            pads.append((off, off + pad))
        return off + pad

    def walk_type(t, value, off):
        if isinstance(t, d.BasicType):
            size = _CDR_SIZES[t.typename]
            return align(off, size) + size
        if isinstance(t, d.AbstractWString):
            raise ValueError("wide strings are not supported")
        if isinstance(t, d.AbstractString):
            return align(off, 4) + 4 + len(value.encode("utf-8")) + 1
        if isinstance(t, d.NamespacedType):
            return walk(value, off)
        items = list(value)
        if isinstance(t, d.AbstractSequence):
            off = align(off, 4) + 4
        if isinstance(t.value_type, d.BasicType):
            if items:
                size = _CDR_SIZES[t.value_type.typename]
                off = align(off, size) + size * len(items)
            return off
        for item in items:
            off = walk_type(t.value_type, item, off)
        return off

    def walk(m, off):
        for slot, t in zip(m.__slots__, m.SLOT_TYPES):
            off = walk_type(t, getattr(m, slot), off)
        return off

    end = walk(msg, 4)
    return pads, end


class _SentinelTemplate:
    """The serialised bytes of one message, from rclpy's own serialize_message, with the
    offsets of chosen float64 fields and header stamps found by sentinel values: per period
    only numbers are scattered in (the strings, sequence lengths and constants stay those
    rclpy wrote, so the bytes are rclpy's by construction)."""

    def __init__(self, msg, doubles, stamps):
        """``doubles``: (object, field) pairs of float64 fields, or (object, field, index)
        of float64 sequence elements, ``stamps``: builtin Time objects, all inside ``msg``;
        each gets a sentinel, then the message is serialised."""
        import struct

        from rclpy.serialization import serialize_message

        sentinels = [1.0e300 * (1.0 + (k + 1) * 2.0 ** -30) for k in range(len(doubles))]
        for value, slot in zip(sentinels, doubles):
            if len(slot) == 2:
                setattr(slot[0], slot[1], value)
            else:
                getattr(slot[0], slot[1])[slot[2]] = value
        for k, stamp in enumerate(stamps):
            stamp.sec, stamp.nanosec = 0x3A5C0000 + 2 * k, 0x3A5C0001 + 2 * k
        # rclpy's bytes with its padding zeroed and nothing after the last field: rclpy
        # leaves its buffer's leftovers in the padding (a bag's bytes would differ from run
        # to run) and may append bytes after the end (rosbags refuses more than 3)
        pads, end = cdr_layout(msg)
        raw = bytearray(serialize_message(msg)[:end])
        for lo, hi in pads:
            raw[lo:hi] = bytes(hi - lo)
        self.template = bytes(raw)
        self._f64 = np.array([self._find(struct.pack("<d", v)) for v in sentinels], np.int64)
        self._sec = np.array([self._find(struct.pack("<i", t.sec)) for t in stamps], np.int64)
        self._nsec = np.array([self._find(struct.pack("<I", t.nanosec)) for t in stamps],
                              np.int64)
        # XCDR1 aligns each primitive to its size counted from the end of the 4-byte header.
        assert np.all((self._f64 - 4) % 8 == 0) and np.all((self._sec - 4) % 4 == 0)
        self._f64 = (self._f64 - 4) // 8
        self._sec, self._nsec = (self._sec - 4) // 4, (self._nsec - 4) // 4

    def _find(self, pattern):
        at = self.template.find(pattern)
        if at < 0 or self.template.find(pattern, at + 1) >= 0:
            raise RuntimeError("a sentinel value is not unique in the serialised template")
        return at

    def encode(self, sec, nsec, doubles):
        buf = bytearray(self.template)
        np.frombuffer(buf, "<f8", offset=4, count=(len(buf) - 4) // 8)[self._f64] = doubles
        words = np.frombuffer(buf, "<u4", offset=4, count=(len(buf) - 4) // 4)
        words[self._sec] = np.uint32(sec & 0xFFFFFFFF)
        words[self._nsec] = nsec
        return bytes(buf)


class RobotEncoder:
    """Serialised tf2_msgs/TFMessage and nav_msgs/Odometry of a chain, per period, from the
    numbers of a :class:`StateEncoder` (frames of :mod:`snake_glider_sim.model.
    robot_description`): ``/tf`` holds ``world -> base_link`` (the head's position and the
    body's orientation) and one transform per joint (``link_k -> link_{k+1}``: a rotation
    about z by the joint angle at the joint's fixed origin); the odometry is the body's pose in
    ``world`` and its twist in ``base_link`` (REP 105: the child frame), with zero covariance
    (the simulator's exact state)."""

    def __init__(self, model, layout, frame_prefix=""):
        from geometry_msgs.msg import TransformStamped
        from nav_msgs.msg import Odometry
        from tf2_msgs.msg import TFMessage

        from snake_glider_sim.model import robot_description as rd

        names = rd.link_names(model.n)
        base = frame_prefix + rd.BASE_FRAME
        offset = rd.joint_translation(model)
        tf = TFMessage()
        doubles, stamps = [], []
        for k in range(model.n):  # world -> base_link, then the n-1 joints
            ts = TransformStamped()
            if k == 0:
                ts.header.frame_id, ts.child_frame_id = rd.WORLD_FRAME, base
                tr, rot = ts.transform.translation, ts.transform.rotation
                doubles += [(tr, "x"), (tr, "y"), (tr, "z"),
                            (rot, "x"), (rot, "y"), (rot, "z"), (rot, "w")]
            else:
                ts.header.frame_id = frame_prefix + names[k - 1]
                ts.child_frame_id = frame_prefix + names[k]
                ts.transform.translation.x, ts.transform.translation.y, \
                    ts.transform.translation.z = (float(v) for v in offset)
                doubles += [(ts.transform.rotation, "z"), (ts.transform.rotation, "w")]
            stamps.append(ts.header.stamp)
            tf.transforms.append(ts)
        self.tf = _SentinelTemplate(tf, doubles, stamps)
        odom = Odometry()
        odom.header.frame_id, odom.child_frame_id = rd.WORLD_FRAME, base
        pos, ori = odom.pose.pose.position, odom.pose.pose.orientation
        lin, ang = odom.twist.twist.linear, odom.twist.twist.angular
        self.odom = _SentinelTemplate(
            odom, [(v, a) for v in (pos,) for a in "xyz"] + [(ori, a) for a in "xyzw"]
            + [(v, a) for v in (lin, ang) for a in "xyz"], [odom.header.stamp])
        self._pose = np.r_[np.arange(layout["head_position"].start,
                                     layout["head_position"].stop),
                           np.arange(layout["orientation"].start, layout["orientation"].stop)]
        self._twist = np.r_[np.arange(layout["head_velocity"].start,
                                      layout["head_velocity"].stop),
                            np.arange(layout["angular_velocity"].start,
                                      layout["angular_velocity"].stop)]
        self._q = layout["joint_position"]
        self._tf_doubles = np.empty(7 + 2 * (model.n - 1))

    def encode(self, t_s, values):
        """(tf bytes, odometry bytes) at sim time ``t_s`` (s) for the StateEncoder numbers
        ``values``."""
        sec, nsec = _stamp_parts(t_s)
        d = self._tf_doubles
        d[:7] = values[self._pose]
        half = 0.5 * values[self._q]
        d[7::2] = np.sin(half)  # (quaternion z, w of a rotation about z: robot_description)
        d[8::2] = np.cos(half)
        return (self.tf.encode(sec, nsec, d),
                self.odom.encode(sec, nsec, np.r_[values[self._pose], values[self._twist]]))


def static_transforms_msg(t_s, frame_prefix=""):
    """tf2_msgs/TFMessage of the chain's fixed joint (``base_link -> link_1``, identity)."""
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from snake_glider_sim.model import robot_description as rd

    ts = TransformStamped()
    ts.header.stamp = time_to_msg(t_s)
    ts.header.frame_id = frame_prefix + rd.BASE_FRAME
    ts.child_frame_id = frame_prefix + rd.link_names(1)[0]
    ts.transform.rotation.w = 1.0
    return TFMessage(transforms=[ts])


class PeriodTiming:
    """Where the wall time of the simulator's periods goes: sums per phase (integrate: the
    RK4 call; build: message numbers and bytes; publish: the three publishes; command:
    deserialising and checking commands) and a histogram of the wall period between two
    consecutive steps (1 us bins up to 1 s), for its percentiles. Fixed memory."""

    PHASES = ("integrate", "build", "publish", "command")
    BIN_S = 1e-6
    BINS = 1_000_000

    def __init__(self):
        self.sums = dict.fromkeys(self.PHASES, 0.0)
        self.periods = 0
        self.total_s = 0.0
        self._last = None
        self._hist = None

    def add(self, phase, seconds):
        self.sums[phase] += seconds

    def period(self, now_s):
        """A step ended at perf_counter time ``now_s``."""
        if self._last is not None:
            dt = now_s - self._last
            if self._hist is None:
                self._hist = np.zeros(self.BINS + 1, np.int64)
            self._hist[min(int(dt / self.BIN_S), self.BINS)] += 1
            self.total_s += dt
            self.periods += 1
        self._last = now_s

    def percentile_us(self, q):
        if self._hist is None:
            return float("nan")
        c = np.cumsum(self._hist)
        return float(np.searchsorted(c, q / 100.0 * c[-1])) * self.BIN_S * 1e6

    def summary(self):
        """One line: mean microseconds per period of each phase, the rest (waiting for the
        command, the executor, other processes on the cores), and the period percentiles."""
        n = max(self.periods, 1)
        parts = {k: v / n * 1e6 for k, v in self.sums.items()}
        mean = self.total_s / n * 1e6
        rest = mean - sum(parts.values())
        return (f"timing over {self.periods} periods, mean us per period: "
                + ", ".join(f"{k} {v:.1f}" for k, v in parts.items())
                + f", rest {rest:.1f} (waiting, executor); period mean {mean:.1f} us, "
                  f"p50 {self.percentile_us(50):.0f} us, p99 {self.percentile_us(99):.0f} us, "
                  f"max {self.percentile_us(100):.0f} us")


class CommandEncoder:
    """Serialised snake_glider_msgs/JointCommand for fixed joint names and mode: effort mode
    carries ``effort`` (n_j values, the others empty), position mode ``position``,
    ``velocity`` and ``acceleration`` (effort empty). Empty frame id, as a fresh message."""

    def __init__(self, joint_names, position_mode):
        self.position_mode = bool(position_mode)
        nj = len(joint_names)
        w = _CdrWriter()
        self._sec = w.put("i", 0)
        w.put("I", 0)
        w.string("")
        w.put("B", 1 if position_mode else 0)
        w.put("I", nj)
        for name in joint_names:
            w.string(name)
        counts = (0, nj, nj, nj) if position_mode else (nj, 0, 0, 0)
        offsets = [w.f64(c, True) for c in counts]
        self._offsets = [o for o, c in zip(offsets, counts) if c]
        self._nj = nj
        self._template = bytes(w.b)

    def encode(self, sec, nanosec, *arrays):
        """Bytes for a stamp (sec, nanosec) and the value arrays (effort; or position,
        velocity, acceleration), each of n_j float64."""
        import struct

        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, self._sec, sec, nanosec)
        for at, values in zip(self._offsets, arrays):
            np.frombuffer(buf, "<f8", count=self._nj, offset=at)[:] = values
        return bytes(buf)


class TrajectoryEncoder:
    """Serialised trajectory_msgs/JointTrajectory for fixed joint names and point times:
    ``len(times_from_start_s)`` points, each with positions, velocities and accelerations of
    every joint (effort empty), at header.stamp + time_from_start. Empty frame id.

    Written field by field as CommandEncoder is (XCDR1 little-endian), padding zeroed and
    nothing after the last field: rclpy's own serialisation leaves its buffer's leftovers in
    the padding and appends 4 bytes to an 8-byte boundary, which rosbags refuses ("CDR message
    size mismatch") and which would make a lockstep bag's bytes differ from run to run."""

    def __init__(self, joint_names, times_from_start_s):
        nj = len(joint_names)
        w = _CdrWriter()
        self._sec = w.put("i", 0)
        w.put("I", 0)
        w.string("")  # frame_id
        w.put("I", nj)
        for name in joint_names:
            w.string(name)
        w.put("I", len(times_from_start_s))
        self._offsets = []  # (positions, velocities, accelerations) of each point
        for dt in times_from_start_s:
            self._offsets.append([w.f64(nj, True) for _ in range(3)])
            w.f64(0, True)  # effort
            sec, nsec = _stamp_parts(float(dt))
            w.put("i", sec)
            w.put("I", nsec)
        self._nj = nj
        self._template = bytes(w.b)
        self._writer = w

    def encode(self, sec, nanosec, positions, velocities, accelerations):
        """Bytes for a stamp (sec, nanosec) and the points' values, each (points, n_j)."""
        import struct

        buf = bytearray(self._template)
        struct.pack_into("<iI", buf, self._sec, sec, nanosec)
        view = np.frombuffer(buf, "<f8", count=(len(buf) - 4) // 8, offset=4)
        for k, offsets in enumerate(self._offsets):
            for at, values in zip(offsets, (positions[k], velocities[k], accelerations[k])):
                i = (at - 4) // 8  # (every float64 is 8-aligned from the header's end)
                view[i:i + self._nj] = values
        return bytes(buf)


# ---------------------------------------------------------------------------- parameter rules
# The controller nodes' parameters (snake_glider_control.controllers), by the same rules as
# the simulator's (nodes.sim.Spec / check_value): one table per node checks start-up values,
# params files and set_parameters alike.
from dataclasses import dataclass as _dataclass  # noqa: E402


@_dataclass(frozen=True)
class ParameterRule:
    """One node parameter: its default, meaning, allowed values and what a change at run
    time does.

    The type is the default's (bool, int or float: an int is not taken for a float, as
    rclpy does not either; str). Numbers must be finite and lie in lo..hi when given
    (``zero``: exactly 0 is allowed too, with this meaning, e.g. "from the state"); strings
    in ``choices`` when given. ``runtime``: None = a change through set_parameters is applied
    at once (the node rebuilds what depends on it); a string = the change is refused with
    this reason."""

    default: object
    description: str
    lo: float = None
    hi: float = None
    unit: str = ""
    zero: str = ""
    choices: tuple = ()
    runtime: str = None


#: Longest string parameter value of a rule (characters).
MAX_RULE_STRING = 4096


def _shown(value):
    """repr of a value for an error message, cut short (a parameter may be megabytes)."""
    r = repr(value)
    return r if len(r) <= 60 else r[:57] + "..."


def check_rule(rules, name, value, what="parameter"):
    """``value`` (as its rule's type) if ``rules[name]`` allows it, else ModelInputError
    naming ``what name``, the allowed range and the value (one line)."""
    import math

    from snake_glider_sim.model import ModelInputError

    rule = rules[name]
    d = rule.default
    unit = f" {rule.unit}" if rule.unit else ""
    if isinstance(d, bool):
        if not isinstance(value, bool):
            raise ModelInputError(f"{what} {name} must be true or false, got {_shown(value)}")
        return value
    if isinstance(d, (int, float)):
        integer = isinstance(d, int)
        kind = "an integer" if integer else "a number"
        if rule.lo is not None:
            rng = f"{rule.lo:g}..{rule.hi:g}{unit}"
            rng = f"0 ({rule.zero}) or {kind} in {rng}" if rule.zero else f"{kind} in {rng}"
        else:
            rng = kind + unit
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            raise ModelInputError(f"{what} {name} must be {rng}, got {_shown(value)}")
        if rule.lo is not None:
            ok = math.isfinite(value) and (rule.lo <= value <= rule.hi or
                                           (bool(rule.zero) and value == 0))
            if not ok:
                raise ModelInputError(f"{what} {name} must be {rng}, got {_shown(value)}")
        return value
    if not isinstance(value, str):
        raise ModelInputError(f"{what} {name} must be a string, got {_shown(value)}")
    if rule.choices and value not in rule.choices:
        raise ModelInputError(f"{what} {name} must be one of {rule.choices}, got "
                              f"{_shown(value)}")
    if len(value) > MAX_RULE_STRING or "\0" in value:
        raise ModelInputError(f"{what} {name} must be a string of at most {MAX_RULE_STRING} "
                              "characters without NUL")
    return value


def parameter_descriptor(default, description, lo=None, hi=None, zero=False, choices=(),
                         read_only=False, unit=""):
    """The rcl_interfaces/ParameterDescriptor that describes a node parameter to ROS tools
    (``ros2 param describe``, rqt): type (the default's), description (with the unit),
    range (FloatingPointRange / IntegerRange over lo..hi, widened to 0 when ``zero`` allows
    it; rclpy then refuses a value of the parameter's type outside it), the allowed strings
    as additional constraints, read_only for parameters read at start-up only. Dynamic
    typing stays on: an integer given for a number reaches the node's own rule."""
    from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                    ParameterType)

    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
             list: ParameterType.PARAMETER_STRING_ARRAY}
    d = ParameterDescriptor(type=types[type(default)],
                            description=description + (f" ({unit})" if unit else ""),
                            read_only=bool(read_only), dynamic_typing=True)
    if lo is not None and hi is not None and not isinstance(default, bool):
        low = min(lo, 0) if zero else lo
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                         to_value=float(hi), step=0.0)]
        if zero:
            d.additional_constraints = f"{lo:g}..{hi:g}, or exactly 0 ({zero})" \
                if isinstance(zero, str) else f"{lo:g}..{hi:g}, or exactly 0"
    if choices:
        d.additional_constraints = "one of: " + ", ".join(map(str, choices))
    if read_only:
        d.additional_constraints = (d.additional_constraints + "; " if
                                    d.additional_constraints else "") + \
            "read at start-up only (restart the node with the new value)"
    return d


def describe_parameters(node, descriptors):
    """Give the declared parameters their full descriptors (name -> ParameterDescriptor),
    once their start-up values have been checked by the node's own rules: declared first
    with a description only, so that a bad start-up value gets the rule's one-line message
    rather than rclpy's."""
    for name, descriptor in descriptors.items():
        node.set_descriptor(name, descriptor)


def declare_rules(node, rules):
    """Declare every parameter of ``rules`` on ``node`` (with its description) and return
    their start-up values, each checked by check_rule (ModelInputError: run_node prints it as
    one line and exits 2). Declared with dynamic typing: the type is the rule's to check
    (an integer where a number is expected is taken; any other type is refused by the rule,
    naming the parameter and its range), at start-up and at run time alike."""
    from rcl_interfaces.msg import ParameterDescriptor

    for name, rule in rules.items():
        if not node.has_parameter(name):
            node.declare_parameter(name, rule.default,
                                   ParameterDescriptor(description=rule.description,
                                                       dynamic_typing=True))
    values = {name: check_rule(rules, name, node.get_parameter(name).value) for name in rules}
    describe_parameters(node, {name: parameter_descriptor(
        rule.default, rule.description, rule.lo, rule.hi, rule.zero, rule.choices,
        read_only=rule.runtime is not None, unit=rule.unit) for name, rule in rules.items()})
    return values


def changes_by_rules(rules, current, params):
    """The changes a set_parameters request asks of a node with these rules: ``(changed,
    reason)``, ``changed`` a dict name -> checked new value (only those that differ from
    ``current``), ``reason`` None or why the whole request is refused (a value outside its
    rule, or a parameter that cannot change at run time). Parameters not in ``rules`` (those
    rclpy declares itself) are left to rclpy."""
    from snake_glider_sim.model import ModelInputError

    changed = {}
    for p in params:
        if p.name not in rules:
            continue
        try:
            value = check_rule(rules, p.name, p.value)
        except ModelInputError as exc:
            return {}, str(exc)
        if value == current[p.name] and type(value) is type(current[p.name]):
            continue
        if rules[p.name].runtime is not None:
            return {}, rules[p.name].runtime
        changed[p.name] = value
    return changed, None
