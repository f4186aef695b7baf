"""How a node process lives: start-up with one-line errors, the signals that stop it, spinning
until shutdown, callbacks that never kill the node, the guard on /clock, period timing."""
from __future__ import annotations

import signal
import sys
import threading

import numpy as np

from .environment import apply_defaults, environment_error, params_file_error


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
        loop = getattr(node, "hot_loop", None)
        if loop is None:
            rclpy.spin(node)
        else:
            # (the node's hot subscriptions outside the executor: ros/hot_loop.py)
            from rclpy.executors import SingleThreadedExecutor

            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
            loop.spin(executor)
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
    apply_defaults()  # (before rclpy.init reads them)
    problem = environment_error() or params_file_error(args)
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


def take_queued(sub, first, limit):
    """``first`` (what the executor gave a raw subscription's callback), then whatever else
    is queued on ``sub`` already, at most ``limit`` more, each taken when the one before it
    has been handled: one executor wake-up per message made a flood of junk cost a lockstep
    loop more than the junk itself."""
    yield first
    for _ in range(limit):
        with sub.handle:
            got = sub.handle.take_message(sub.msg_type, True)
        if got is None:
            return
        yield got[0]


def publishers_of(node, sub):
    """The nodes publishing on ``sub``'s topic, by name (e.g. who commands the joints)."""
    infos = node.get_publishers_info_by_topic(sub.topic_name)
    names = sorted({"/".join(filter(None, (i.node_namespace.strip("/"), i.node_name)))
                    for i in infos})
    return ", ".join("/" + n for n in names) or "(a publisher that is gone)"


def nodes_subscribed(node, topic, wanted):
    """Whether every node named in ``wanted`` (comma-separated; relative names are in
    ``node``'s namespace) subscribes to ``topic``, or, written ``name@other_topic``, to that
    topic (relative: resolved in ``node``'s namespace); True for none."""
    names = [n.strip() for n in wanted.split(",") if n.strip()]
    if not names:
        return True
    ns = node.get_namespace().rstrip("/")
    by_topic = {}
    for entry in names:
        name, _, where = entry.partition("@")
        where = node.resolve_topic_name(where) if where else topic
        by_topic.setdefault(where, set()).add(name if name.startswith("/") else f"{ns}/{name}")
    for where, want in by_topic.items():
        have = {f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in
                node.get_subscriptions_info_by_topic(where)}
        if not want <= have:
            return False
    return True
