"""Shared test set-up, and the session-end check that the tests leave no process behind.

Every process a test starts inherits ``SNAKE_GLIDER_TEST_SESSION=<pytest pid>`` from the
environment (the helpers copy os.environ), also when it runs in its own session or process
group or has been re-parented to init; and every process still below the pytest process is
one of ours too. At the end of the run any such process that is still alive is reported (with
the test during which it was started), killed (SIGTERM, then SIGKILL), and fails the run.
"""
import os
import signal
import sys
import time

import pytest

sys.path.insert(0, os.path.dirname(__file__))

SESSION_VAR = "SNAKE_GLIDER_TEST_SESSION"
_PID = os.getpid()
_MARK = f"{SESSION_VAR}={_PID}".encode()
os.environ[SESSION_VAR] = str(_PID)
#: Helpers that multiprocessing starts for the pytest process itself (a test's process pool
#: leaves its resource tracker running until the interpreter exits): not a test's leftover.
_OWN_HELPERS = ("from multiprocessing.resource_tracker import main",
                "from multiprocessing.forkserver import main")
_windows = []  # (start tick, end tick, test id): when each test ran, in clock ticks since boot


def _ticks_now():
    with open("/proc/uptime") as fh:
        return float(fh.read().split()[0]) * os.sysconf("SC_CLK_TCK")


def _processes():
    """{pid: (state, ppid, start tick)} of every process."""
    from snake_glider_sim.ros.processes import proc_stat

    return {pid: (f[0], int(f[1]), int(f[19])) for pid, f in proc_stat().items()}


def _ours(pid, table):
    """Whether ``pid`` was started by this test session: below the pytest process, or
    carrying this session's mark in its environment."""
    p, seen = pid, set()
    while p in table and p not in seen and p > 1:
        seen.add(p)
        p = table[p][1]
        if p == _PID:
            return True
    try:
        with open(f"/proc/{pid}/environ", "rb") as fh:
            return _MARK in fh.read().split(b"\0")
    except OSError:
        return False


def leftover_processes():
    """[(pid, start tick, command line)] of this session's live (non-zombie) processes."""
    table = _processes()
    found = []
    for pid, (state, _, start) in table.items():
        if pid == _PID or state in "ZX" or not _ours(pid, table):
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                cmd = fh.read().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        if table[pid][1] == _PID and any(h in cmd for h in _OWN_HELPERS):
            continue  # the pytest process's own helper: it ends when pytest does
        found.append((pid, start, cmd))
    return found


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    start = _ticks_now()
    yield
    _windows.append((start - 1, _ticks_now() + 1, item.nodeid))


def _started_during(tick):
    for start, end, nodeid in _windows:
        if start <= tick <= end:
            return nodeid
    return "outside any test"


def _kill(pids):
    for sig, wait in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        alive = [p for p in pids if os.path.exists(f"/proc/{p}")]
        for p in alive:
            try:
                os.kill(p, sig)
            except (ProcessLookupError, PermissionError):
                pass
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(
                p in (t := _processes()) and t[p][0] not in "ZX" for p in alive):
            time.sleep(0.05)


def pytest_sessionfinish(session, exitstatus):
    if os.getpid() != _PID:  # (a forked child running pytest hooks: not the session)
        return
    # A process signalled by a test's last line may still be on its way out: a short grace.
    deadline = time.monotonic() + 2.0
    left = leftover_processes()
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = leftover_processes()
    if not left:
        return
    lines = [f"  pid {pid} (started during {_started_during(start)}): {cmd[:200]}"
             for pid, start, cmd in left]
    _kill([pid for pid, _, _ in left])
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    text = (f"{len(left)} process(es) started by the tests were still running at the end "
            f"(now killed):\n" + "\n".join(lines))
    if reporter is not None:
        reporter.write_sep("=", "leftover processes", red=True)
        reporter.write_line(text)
    else:
        print(text, file=sys.stderr)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(scope="session")
def package_import_graph():
    """grimp's import graph of snake_glider_sim and snake_glider_control, external packages
    included (every import statement, in functions too): for test_import_graph and
    test_packaging."""
    grimp = pytest.importorskip("grimp")
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, repo)
    try:
        return grimp.build_graph("snake_glider_sim", "snake_glider_control",
                                 include_external_packages=True, cache_dir=None)
    finally:
        sys.path.remove(repo)
