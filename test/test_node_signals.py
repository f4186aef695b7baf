"""How a node process (runtime.run_node) ends on Ctrl-C, over real rclpy processes.

A SIGINT while spinning ends the spin between callbacks: a callback that is running when it
arrives finishes (before: Python's KeyboardInterrupt landed inside it; in fresh-clone CI a
simulator published a state and logged it to its live Rerun recording, but was stopped
before counting it: 911 rows against 910 published); SIGTERM likewise. A second SIGINT
interrupts a callback that does not return; SIGINT or SIGTERM during start-up (e.g. while the
kernels compile) stops the process at once with one line, exit 128 + the signal."""
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from ros_helpers import REPO, new_domain, ros_env

pytestmark = pytest.mark.ros

# A node whose timer callback takes CALLBACK_S of pure Python (where a KeyboardInterrupt can
# land between any two bytecodes), printing when it begins and ends.
NODE = textwrap.dedent("""
    import faulthandler, signal, sys, time
    from rclpy.node import Node
    from snake_glider_sim.ros import runtime

    faulthandler.register(signal.SIGUSR1, all_threads=True)  # (the test's view of a hang)

    CALLBACK_S = float(sys.argv[1])   # < 0: a callback that never returns
    START_S = float(sys.argv[2])      # time spent building the node
    # how: "python" (a loop), "ctypes" (in a Python callback called from C, as llvmlite's
    # object cache is while Numba compiles: ctypes swallows an exception raised there), or
    # "ctypes-fail" (then fail, as Numba did: "no compiled object yet")
    HOW = sys.argv[3]

    def busy_for(seconds):
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            pass

    class Busy(Node):
        def __init__(self):
            print("building", flush=True)
            if HOW == "python":
                busy_for(START_S)
            else:
                import ctypes

                done = []

                @ctypes.CFUNCTYPE(None)
                def from_c():
                    if not done:  # (once: qsort may compare again after the lost exception)
                        done.append(1)
                        busy_for(START_S)
                # (a C function that calls back: qsort of two elements, one comparison)
                libc = ctypes.CDLL(None)
                compare = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)(
                    lambda a, b: (from_c(), 0)[1])
                pair = (ctypes.c_int * 2)(2, 1)
                libc.qsort(pair, 2, ctypes.sizeof(ctypes.c_int), compare)
                if HOW == "ctypes-fail":
                    raise RuntimeError("no compiled object yet")
            super().__init__("busy")
            self.create_timer(0.01, self.tick)
            print("spinning", flush=True)

        def tick(self):
            print("begin", flush=True)
            t0 = time.monotonic()
            while CALLBACK_S < 0 or time.monotonic() - t0 < CALLBACK_S:
                pass
            print("end", flush=True)

        def close(self):
            print("closed", flush=True)

    raise SystemExit(runtime.run_node(Busy, sys.argv[:1]))
""")


def _start(callback_s, start_s=0.0, how="python"):
    return subprocess.Popen([sys.executable, "-c", NODE, str(callback_s), str(start_s), how],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ros_env(new_domain()), cwd=REPO)


def _wait_for_line(proc, text, timeout=120):
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line.strip())
        if line.strip() == text:
            return seen
    proc.kill()
    raise AssertionError(f"no {text!r} from the node: {seen[-5:]}, {proc.stderr.read()[-800:]}")


def _finish(proc, timeout=60):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGUSR1)  # (faulthandler: every thread's stack to stderr)
        time.sleep(2.0)
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"node still running {timeout} s after the signal: {err[-3000:]}")
    return proc.returncode, out.split(), err


def test_sigint_lets_the_running_callback_finish():
    for _ in range(3):  # (a KeyboardInterrupt would land inside the 0.5 s callback each time)
        proc = _start(0.5)
        _wait_for_line(proc, "begin")
        time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        rc, lines, err = _finish(proc)
        assert rc == 0, err[-2000:]
        assert "Traceback" not in err, err[-2000:]
        assert lines[0] == "end" and lines[-1] == "closed", lines  # finished, then closed
        assert lines.count("begin") == lines.count("end") - 1, lines  # (the first is read)


def test_a_second_sigint_interrupts_a_callback_that_does_not_return():
    proc = _start(-1.0)
    _wait_for_line(proc, "begin")
    proc.send_signal(signal.SIGINT)
    time.sleep(1.0)
    assert proc.poll() is None  # the first waits for the callback
    proc.send_signal(signal.SIGINT)
    rc, lines, err = _finish(proc, timeout=30)
    assert rc == 0 and lines[-1] == "closed", (rc, lines, err[-2000:])
    assert "Traceback" not in err, err[-2000:]


@pytest.mark.parametrize("how", ["python", "ctypes", "ctypes-fail"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_start_up_stops_with_one_line(sig, how):
    """Also when the signal's exception is lost in a ctypes callback (fresh-clone CI: SIGTERM
    while Numba compiled, inside llvmlite's object-cache callback; ctypes printed and dropped
    it, Numba then failed with its own error: a traceback and exit 1)."""
    proc = _start(0.0, start_s=60.0, how=how)
    _wait_for_line(proc, "building")  # (rclpy initialised, the node being built)
    proc.send_signal(sig)
    rc, lines, err = _finish(proc, timeout=30)
    assert rc == 128 + sig, (rc, err[-2000:])
    assert err.strip().splitlines() == [f"interrupted by {sig.name} during start-up"], \
        err[-2000:]
    # (in a ctypes callback the signal's exception is lost and the start-up goes on to its
    # end: the node is built, then stopped before it spins)
    assert "begin" not in lines and ("spinning" not in lines or how != "python"), lines


def test_sigterm_while_spinning_lets_the_callback_finish():
    proc = _start(0.5)
    _wait_for_line(proc, "begin")
    time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    rc, lines, err = _finish(proc)
    assert rc == 0 and lines[0] == "end" and lines[-1] == "closed", (rc, lines, err[-2000:])
