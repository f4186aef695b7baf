"""Starting and watching a stack of ROS 2 processes from one launcher (what ``glide`` does):
the stop-signal handlers that defer a signal while a child is spawned or stopped, the children
each in its own process group (stopped sim first, recorder last), the watch for a stalled or
stopped child, the domain and namespace rules. Standard library only: a launcher installs its
signal handlers first thing, and what it imports before that must load fast."""
from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time

# (a child gets STOP_TIMEOUTS seconds to exit after SIGINT, then after SIGTERM)
from .processes import STOP_TIMEOUTS, die_with_parent, stop_group

#: Signals that stop glide (and everything it started).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: A child stopped (SIGSTOP, a debugger: process state T) for this long, s, stops the glide.
STOPPED_CHILD_S = 2.0
#: Longest namespace glide accepts, characters: it prefixes every topic and service name, and
#: the middleware limits those to 255 characters with its own prefixes and suffixes.
MAX_NAMESPACE = 100


class Interrupted(BaseException):
    """glide got a stop signal. ``signum``; ``summary`` (what was done) once cleaned up."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum
        self.summary = None


class Signals:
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


class Children:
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


class Progress:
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
                if process_state(p.pid) in ("T", "t"):
                    first = self.stopped_since.setdefault(name, now)
                    if now - first >= STOPPED_CHILD_S:
                        return (f"{name} (pid {p.pid}) is stopped (SIGSTOP or a debugger) "
                                f"for {now - first:.1f} s")
                else:
                    self.stopped_since.pop(name, None)
        if self.sim_time is not None and now - self.since > self.stall_timeout_s:
            return (f"the sim time stood still at t = {self.sim_time:.3f} s for "
                    f"{self.stall_timeout_s:g} s (--stall-timeout-s): no child answers; "
                    f"states: " + ", ".join(f"{name} {process_state(p.pid) or 'gone'}"
                                            for name, p, _ in self.children.procs))
        return None


def process_state(pid):
    """The state letter of a process (R, S, D, T, Z, ...), or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def log_tail(path, n=1):
    """The last ``n`` non-empty lines of a log, joined (for one-line errors)."""
    try:
        with open(path, errors="replace") as fh:
            lines = [line.strip() for line in fh if line.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def log_text(path):
    try:
        with open(path, errors="replace") as fh:
            return fh.read(1 << 16)
    except OSError:
        return ""


def ros2_run_cmd(package, exe, params, namespace, remaps=None):
    """The command line of ``ros2 run package exe`` with parameters, namespace and topic
    remappings (``{from: to}``, as ``-r from:=to``)."""
    cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", package, exe, "--ros-args"]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}"]
    for k, v in (remaps or {}).items():
        cmd += ["-r", f"{k}:={v}"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    return cmd


def recorded_count(log_path):
    """The recorder's own count from its exit line, or None if it did not write one."""
    try:
        with open(log_path, errors="replace") as fh:
            found = re.findall(r"record: wrote (\d+) messages", fh.read())
    except OSError:
        return None
    return int(found[-1]) if found else None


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
