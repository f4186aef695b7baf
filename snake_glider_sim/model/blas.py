"""One BLAS thread for the library's dense linear algebra: results that do not depend on the
environment's BLAS threading.

OpenBLAS gives different bits for the same solve with one thread and with two on some cores
(measured: the n = 4 LQR gain with the Haswell/Zen kernels, ``OPENBLAS_NUM_THREADS=1`` against
``=2``), and Dask's nanny, a process pool and a user's shell each start processes with a
different default. The matrices here are tiny (at most a few dozen rows), so one thread
costs nothing and makes the bits a property of the machine alone (REPRODUCTION.md,
"Reproducibility").

:func:`one_blas_thread` wraps the public entry points that solve, decompose or integrate
(LQR design, fixed points, linearisation, simulation); nesting is counted, so concurrent
callers in threads keep the limit until the last one leaves. The limit is set through
threadpoolctl, on every BLAS library loaded in the process (NumPy's and SciPy's OpenBLAS, the
LAPACK that Numba's kernels call).
"""
from __future__ import annotations

import functools
import os
import threading

_lock = threading.Lock()
_depth = 0
_limiter = None
_controller = None


def _threadpool_controller():
    global _controller
    if _controller is None:
        # SciPy's OpenBLAS (the one Numba's np.linalg and scipy.linalg use) is loaded with
        # scipy.linalg: load it before the controller lists the libraries.
        import scipy.linalg  # noqa: F401
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller


def _enter():
    global _depth, _limiter
    with _lock:
        if _depth == 0:
            _limiter = _threadpool_controller().limit(limits=1, user_api="blas")
        _depth += 1


def _leave():
    global _depth, _limiter
    with _lock:
        _depth -= 1
        if _depth == 0:
            _limiter.restore_original_limits()
            _limiter = None


def one_blas_thread(func):
    """Decorator: run ``func`` with every BLAS library of the process limited to one thread.

    The previous limits are restored when the outermost wrapped call returns or raises.
    """
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        _enter()
        try:
            return func(*args, **kwargs)
        finally:
            _leave()

    return wrapper


def blas_threads():
    """{library file name: number of threads} of the BLAS libraries loaded now."""
    return {os.path.basename(i["filepath"]): i["num_threads"]
            for i in _threadpool_controller().info() if i["user_api"] == "blas"}
