"""Owning child processes: each child leads its own process group, dies with its parent
(even a SIGKILLed one), and is stopped with everything it started. Used by the launchers
(glide, replay --serve, rerun_view --serve); standard library only.
"""
from __future__ import annotations

import contextlib
import os
import signal
import time

#: Seconds to wait after SIGINT and after SIGTERM before the next signal.
STOP_TIMEOUTS = (10.0, 5.0)


def proc_stat():
    """{pid: the fields of /proc/<pid>/stat after the command name} of every process
    (fields[0] state, [1] ppid, [2] pgid, [19] start time in clock ticks since boot)."""
    table = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as fh:
                table[int(name)] = fh.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
    return table


def proc_table():
    """{pid: (state, ppid, pgid)} of the live processes."""
    return {pid: (f[0], int(f[1]), int(f[2])) for pid, f in proc_stat().items()}


def group_members(pgid):
    """Live (not zombie) processes of process group ``pgid``."""
    return [pid for pid, (state, _, group) in proc_table().items()
            if group == pgid and state not in "ZX"]


def stop_group(p, timeouts=STOP_TIMEOUTS, signal_count=lambda: 0):
    """Stop ``p`` (a Popen that leads its own process group) and everything in its group:
    SIGINT, then SIGTERM, then SIGKILL, waiting ``timeouts`` seconds after the first two (and
    5 s after SIGKILL). When ``signal_count()`` grows (another Ctrl-C) the wait is cut short.
    Returns p's exit code."""
    for sig, timeout in zip((signal.SIGINT, signal.SIGTERM, signal.SIGKILL),
                            tuple(timeouts) + (5.0,)):
        if p.poll() is not None:
            break
        seen = signal_count()
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, sig)
            # (a stopped child, SIGSTOP or a debugger, acts on the signal only once it runs)
            os.killpg(p.pid, signal.SIGCONT)
        deadline = time.monotonic() + timeout
        while p.poll() is None and time.monotonic() < deadline and signal_count() <= seen:
            time.sleep(0.02)
    if p.poll() is None:  # SIGKILLed and still not gone (uninterruptible sleep): wait
        p.wait()
    # Anything the child left in its group (a grandchild) goes too.
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if not group_members(p.pid):
            break
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, sig)
        deadline = time.monotonic() + 2.0
        while group_members(p.pid) and time.monotonic() < deadline:
            time.sleep(0.02)
    return p.returncode


def die_with_parent():
    """A preexec function: the child gets SIGTERM when the thread that spawned it dies
    (prctl PR_SET_PDEATHSIG), so even a SIGKILLed launcher leaves no child behind."""
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def preexec():
        prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        if os.getppid() != parent:  # the parent died before the prctl
            os._exit(1)
    return preexec
