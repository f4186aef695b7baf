"""Reproducibility on more than one "CPU" (REPRODUCTION.md, "Reproducibility").

determinism_probe.py computes the results that depend on floating-point details (LQR gains,
the quick basin study's data file, divergence times of two integrators, the ROS simulator's
RK4 periods) in subprocesses under:

* ``OPENBLAS_NUM_THREADS=1`` and ``=2``: the same bytes (the promise: one machine, any BLAS
  threading; the library runs its solves on one BLAS thread, model/blas.py);
* OpenBLAS's Haswell kernels (``OPENBLAS_CORETYPE=Haswell``, the kernels of an AVX2/FMA CPU
  without AVX-512, such as the AMD EPYC where the bytes once differed with the thread count),
  again with 1 and 2 threads: the same bytes among themselves, and within the bounds below of
  the host's;
* Numba kernels compiled for a generic x86-64 (``NUMBA_CPU_NAME=generic``: no FMA, no AVX):
  within the bounds below of the host build.

The bounds (derivations in the comments where they are used):

* LQR gain: the first-order condition number of the Riccati equation times the unit
  round-off, computed here from the closed loop (``kappa_care``);
* divergence time: twice the integrator's global error of this trajectory, ``E ~ C rtol``
  (tolerances.py);
* peaks: the sampling error of a maximum taken over accepted steps.
"""
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from tolerances import divergence_time_bound

PROBE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "determinism_probe.py")
EPS = np.finfo(float).eps


def _avx2_fma():
    try:
        with open("/proc/cpuinfo") as fh:
            flags = next((line.split(":", 1)[1].split() for line in fh
                          if line.startswith("flags")), [])
    except OSError:
        return False
    return "avx2" in flags and "fma" in flags


def _configs():
    host = {}
    # Where the environment already picks OpenBLAS's kernels (some CPUs need it: older
    # OpenBLAS builds crash or compute wrong results on them), keep its choice and skip the
    # other core type.
    other_core = "OPENBLAS_CORETYPE" not in os.environ and _avx2_fma()
    configs = {"host-1": dict(host, OPENBLAS_NUM_THREADS="1"),
               "host-2": dict(host, OPENBLAS_NUM_THREADS="2")}
    if other_core:
        configs["haswell-1"] = {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "1"}
        configs["haswell-2"] = {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_NUM_THREADS": "2"}
    configs["numba-generic"] = {"NUMBA_CPU_NAME": "generic", "OPENBLAS_NUM_THREADS": "2"}
    return configs


@pytest.fixture(scope="module")
def probes(tmp_path_factory):
    results = {}
    for name, extra in _configs().items():
        out = tmp_path_factory.mktemp(name)
        env = {k: v for k, v in os.environ.items()
               if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "NUMBA_CPU_NAME",
                            "NUMBA_CPU_FEATURES")}
        env.update(extra)
        # (a generic Numba build compiles the kernels it needs once, into Numba's cache: a
        # minute on a fresh machine)
        proc = subprocess.run([sys.executable, PROBE, str(out)], env=env, text=True,
                              capture_output=True, timeout=900)
        assert proc.returncode == 0, f"{name}: {proc.stderr[-3000:]}"
        with open(out / "probe.json") as fh:
            results[name] = json.load(fh)
    return results


def _rows(csv_text):
    return np.genfromtxt(io.StringIO(csv_text), delimiter=",", names=True)


def kappa_care(A, B, Q, R, K):
    """First-order relative condition number of the stabilising CARE solution P (Kenney and
    Hewer's upper estimate): ||Omega^-1|| (||Q|| + 2 ||A|| ||P|| + ||P||^2 ||B R^-1 B^T||)
    / ||P||, Omega the Lyapunov operator of the closed loop. A backward-stable solver's
    relative forward error is about kappa times the unit round-off, and K = R^-1 B^T P
    inherits P's relative error."""
    from scipy.linalg import solve_continuous_are

    A, B, Q, R = (np.asarray(m) for m in (A, B, Q, R))
    P = solve_continuous_are(A, B, Q, R)
    Ac = A - B @ np.asarray(K)
    eye = np.eye(A.shape[0])
    omega = np.kron(eye, Ac.T) + np.kron(Ac.T, eye)
    norm = lambda m: np.linalg.norm(m, 2)  # noqa: E731
    return norm(np.linalg.inv(omega)) * (
        norm(Q) + 2 * norm(A) * norm(P) + norm(P) ** 2 * norm(B @ np.linalg.solve(R, B.T))
    ) / norm(P)


def test_the_environment_was_applied(probes):
    """Not vacuous: outside the library's solves each probe ran with the thread count asked."""
    for name, extra in _configs().items():
        want = int(extra["OPENBLAS_NUM_THREADS"])
        got = probes[name]["blas_threads_outside"]
        assert got and all(v == want for v in got.values()), (name, got)
        assert probes[name]["blas_threads_outside_after"] == got, name   # limits restored


@pytest.mark.parametrize("core", ["host", "haswell"])
def test_same_bytes_for_any_blas_thread_count(probes, core):
    one, two = probes.get(f"{core}-1"), probes.get(f"{core}-2")
    if one is None:
        pytest.skip("OPENBLAS_CORETYPE set by the environment, or no AVX2/FMA: no Haswell run")
    for n in ("3", "4"):
        assert one["lqr"][n]["K_digest"] == two["lqr"][n]["K_digest"], n
        assert one["lqr"][n]["fixed_point_digest"] == two["lqr"][n]["fixed_point_digest"]
    assert one["basin"]["csv"] == two["basin"]["csv"]     # the study's data file, byte for byte
    assert one["divergence"] == two["divergence"]
    for k in one["rk4"]:
        assert one["rk4"][k]["digest"] == two["rk4"][k]["digest"], k


def gain_bound(n):
    """Relative bound on the LQR gain's difference between two CPUs: kappa_care u."""
    from snake_glider_sim.model import ChainModel, lqr_controller

    ctrl = lqr_controller(ChainModel(n))
    return kappa_care(ctrl.A, ctrl.B, ctrl.Q, ctrl.R, ctrl.K) * EPS


@pytest.mark.parametrize("other", ["haswell-1", "numba-generic"])
def test_other_cpus_within_derived_bounds(probes, other):
    if other not in probes:
        pytest.skip("OPENBLAS_CORETYPE set by the environment, or no AVX2/FMA: no Haswell run")
    host, alt = probes["host-1"], probes[other]
    for n in ("3", "4"):
        h, a = host["lqr"][n], alt["lqr"][n]
        # The linearisation is finite differences of the compiled right-hand side: no BLAS
        # in it, and Numba does not contract a*b+c into FMA, so the same bits everywhere.
        assert np.array_equal(h["A"], a["A"]) and np.array_equal(h["B"], a["B"])
        Kh, Ka = np.array(h["K"]), np.array(a["K"])
        rel, bound = np.abs(Kh - Ka).max() / np.abs(Kh).max(), gain_bound(int(n))
        assert rel <= bound, (n, rel, bound)
    # The simulator's RK4 periods: the n = 20 gait uses no gain and the n = 3 run a gain
    # that differs by at most the bound above; the loop is contracting (closed-loop poles
    # <= -1 1/s), so over 1 s the state moves by no more than that relative amount.
    for k in host["rk4"]:
        xh, xa = np.array(host["rk4"][k]["x"]), np.array(alt["rk4"][k]["x"])
        assert np.abs(xh - xa).max() <= gain_bound(3) * np.abs(xh).max(), k
    # Divergence times: both integrators on both "CPUs" within 2 C rtol of each other.
    for tol, rtol in (("default", 1e-6), ("tight", 1e-10)):
        times = [p["divergence"][f"{tol}_{i}"]["time_s"] for p in (host, alt)
                 for i in ("compiled", "scipy")]
        assert max(times) - min(times) <= divergence_time_bound(rtol), (tol, times)
    # The quick basin (rtol 1e-6): the same outcomes; times within 2 C rtol; peaks (max
    # |phi|, |psi| over accepted steps) within the sampling error of a maximum on a grid of
    # step h, |phi''| h^2 / 8: h <= 0.1 s and |phi''| <= 10 rad/s^2 near a peak of these
    # runs give 0.0125 rad = 0.72 deg.
    rh, ra = _rows(host["basin"]["csv"]), _rows(alt["basin"]["csv"])
    for col in ("n", "phi_i_deg", "psi_i_deg", "amplitude", "frequency_hz", "diverged"):
        assert np.array_equal(rh[col], ra[col]), col
    div = rh["diverged"] == 1
    assert np.all(np.abs(rh["divergence_time_s"][div] - ra["divergence_time_s"][div])
                  <= divergence_time_bound(1e-6))
    for col in ("peak_phi_deg", "peak_psi_deg"):
        assert np.all(np.abs(rh[col] - ra[col]) <= 0.72), col
