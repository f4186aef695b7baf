"""The compiled kernels (the fast path): the n-chain's right-hand side and its integrators,
compiled with Numba.

Same equations as the reference implementation (:meth:`ChainModel._terms`, NumPy, kept as the
readable statement of the physics and as the oracle of the tests), written as loops over
links and strips so that Numba compiles them to machine code. The tests hold the two equal to
round-off (about 1e-12 relative) on random states, with and without aerodynamics, in torque
and prescribed-shape mode.

The integrator is Dormand-Prince 5(4) with the step-size control, initial step, dense output
and event location of :func:`scipy.integrate.solve_ivp` (``method="RK45"``), so a trajectory
agrees with the scipy one to round-off growth along the trajectory, not to a looser integrator
tolerance. Each trajectory of a batch has its own step size and stops at its own divergence
event (|phi| or |psi| reaches the limit, section 3); a batch is spread over all cores
(``numba.prange``, one trajectory per work item).

Controllers inside the compiled loop are the paper's: the affine LQR law with torque
undulation, ``tau = tau_e - K (x_r - x_r,e) + a sin(Omega_u t)`` (equations 5 and 6; zero K
and a give the passive chain), and the travelling-wave gait of equation (7) in
prescribed-shape mode. Anything else goes through :func:`~snake_glider_sim.model.simulate`
with a Python controller (still using the compiled right-hand side).

The constants come from :mod:`~snake_glider_sim.model.plant` (the one description both
statements of the equations use); this package imports nothing else of the model, so the
reference never needs the compiled path to build itself.

Wind (:mod:`.wind`): every kernel of the right-hand side takes the time ``t`` and the wind as
a flat float64 array (:meth:`~snake_glider_sim.model.wind.Wind.to_array`) or ``None`` for
still air; the aerodynamics use the strip velocity minus ``C w(t)``. ``None`` compiles a
specialisation of its own in which the wind code is pruned away (Numba drops ``if wind is
not None`` branches at typing), so still air runs the windless arithmetic (an all-zero array
gives the same numbers, with the wind code run). The compiled torque law sees the body velocity
relative to the air (``Control.air_feedback``, the default; see simulate's ``feedback``).

Also here: the fixed-step classical RK4 of the ROS simulator, one whole publish period (any
number of substeps) per call (:func:`rk4_period_torque`, :func:`rk4_period_prescribed`).

The kernels live in one module per part: :mod:`.aero` (coefficient table, wind, the strips of
a link), :mod:`.dynamics` (the equations of motion), :mod:`.telemetry` (what a state
message carries), :mod:`.control` (the compiled control laws), :mod:`.dopri` (the Dormand-Prince batch
integrator) and :mod:`.rk4` (the simulator's fixed-step periods); :mod:`.jit` says how they are
compiled (the right-hand side's inner kernels without Numba's reference counting: the same
arithmetic, a third less time per RK4 period). This package's namespace is the API the rest
of the model library uses.

Compiled code is cached on disk (``cache=True``, next to the kernels' files); ``python -m
snake_glider_sim.model.kernels`` compiles everything once (``make setup`` runs it). Numba
checks only the file of a cached function, not the files of the kernels it calls, so a change
in one kernel file could leave stale machine code in the others' caches:
:func:`_drop_stale_caches` empties every kernel's cache when any kernel source differs from
the one the caches were made from (a fingerprint kept beside them).
"""
from __future__ import annotations

import hashlib
import os

import numba
import numpy as np

from ..plant import Plant, describe, reduced_indices  # noqa: F401  (Plant: the kernels' input)
from . import aero, control, dopri, dynamics, jit, rk4, telemetry
from .aero import wind_velocity
from .control import Control
from .dopri import integrate_batch
from .dynamics import (prescribed_torque, prescribed_torque_wind, rhs_prescribed, rhs_torque,
                       rhs_torque_batch, rhs_torque_batch_wind)
from .telemetry import output_layout, outputs, outputs_wind
from .rk4 import rk4_period_prescribed, rk4_period_torque

__all__ = ["Control", "Plant", "describe", "kernels_cached", "output_layout", "outputs",
           "outputs_wind", "passive_control", "prescribed_torque", "prescribed_torque_wind",
           "reduced_indices", "rhs_prescribed", "rhs_torque", "rhs_torque_batch",
           "rhs_torque_batch_wind", "rk4_period_prescribed", "rk4_period_torque", "run_batch",
           "warm_up", "wind_velocity"]

_MODULES = (aero, control, dopri, dynamics, jit, rk4, telemetry)
_PLANT_FILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           "plant.py")


def _dispatchers():
    """Every compiled function of the package (Numba dispatchers with an on-disk cache)."""
    for module in _MODULES:
        for value in vars(module).values():
            if getattr(value, "_cache", None) is not None and \
                    getattr(value, "__module__", None) == module.__name__:
                yield value


def _fingerprint():
    """SHA-256 of the kernels' sources and of plant.py (whose constants they read)."""
    h = hashlib.sha256()
    for path in sorted(m.__file__ for m in _MODULES) + [_PLANT_FILE]:
        with open(path, "rb") as fh:
            h.update(os.path.basename(path).encode() + fh.read())
    return h.hexdigest()


def _drop_stale_caches():
    """Empty every kernel's on-disk cache if the sources changed since they were written
    (Numba itself would miss a change in a callee's file); then record the fingerprint."""
    try:
        first = next(_dispatchers())
        folder = first._cache._cache_path
    except (StopIteration, AttributeError):
        return  # (no cache, or Numba's cache layout changed: nothing to check)
    stamp = os.path.join(folder, "snake_glider_kernels.sha256")
    now = _fingerprint()
    try:
        with open(stamp) as fh:
            if fh.read().strip() == now:
                return
    except OSError:
        pass
    try:
        for d in _dispatchers():
            # (the index file removed, not emptied: an empty one would read as "cached" to
            # kernels_cached, and the sim would not say that it compiles)
            try:
                os.remove(d._cache._cache_file._index_path)
            except FileNotFoundError:
                pass
        os.makedirs(folder, exist_ok=True)
        tmp = f"{stamp}.{os.getpid()}"
        with open(tmp, "w") as fh:
            fh.write(now + "\n")
        os.replace(tmp, stamp)  # (atomic: processes starting together read one or the other)
    except (OSError, AttributeError):
        pass  # a read-only installation: its caches were made with it


_drop_stale_caches()


def warm_up():
    """Compile (or load from the on-disk cache) every kernel, for n = 3 (still air and a
    wind with a gust: the same compiled code, the wind is an array argument)."""
    p = describe(3)
    x = np.zeros(12 + 2 * 2)
    x[6] = 1.0
    z = np.zeros(2)
    gusty = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 0.0, 1.0, 0.0, 9.0, 9.0])
    for wind in (None, gusty):
        rhs_torque(p, x, z, 0.5, wind)
        rhs_prescribed(p, x, z, 0.5, wind)
        rhs_torque_batch_wind(p, x[None, :], np.zeros((1, 2)), 0.5, wind)
        rk4_period_torque(p, x, z, 1e-3, 1, 0.5, wind)
        prescribed_torque_wind(p, x, z, 0.5, wind)
        rk4_period_prescribed(p, x, z, z.copy(), z.copy(), 1e-3, 1, 0.5, wind)
    outputs_wind(p, x, z, np.zeros(22 + 5 * 2 + 3 * 4 + 2 * 3 + 3 * 3), 0.5, gusty)
    wind_velocity(gusty, 0.5)
    rhs_torque_batch(p, x[None, :], np.zeros((1, 2)))
    prescribed_torque(p, x, z)
    outputs(p, x, z, np.zeros(22 + 5 * 2 + 3 * 4 + 2 * 3 + 3 * 3))
    for mode in (0, 1):
        for winds in (None, gusty[None, :]):
            ctl = passive_control(3, 1, mode=mode)._replace(wind=winds)
            run_batch(p, ctl, x[None, :], 0.01, 1e-6, 1e-8, np.radians(80.0), True,
                      np.array([0.0]))


def kernels_cached():
    """Whether Numba's on-disk cache holds the simulator's kernels already (True), or they
    will be compiled on first use (False: ~1 min on 2 cores, e.g. the first start of a fresh
    installation); None if it cannot tell (Numba's cache layout is not public API)."""
    try:
        return all(os.path.exists(k._cache._cache_file._index_path)
                   for k in (rk4_period_torque, rk4_period_prescribed, outputs_wind))
    except AttributeError:
        return None


def passive_control(n_links, batch_size, mode=0):
    """A Control with zero gains (mode 0) or a zero-amplitude wave (mode 1), in still air
    (``wind`` None), the law fed the air-relative velocity."""
    nj = n_links - 1
    idx = reduced_indices(n_links)
    nr = idx.size
    return Control(
        mode=int(mode), K=np.zeros((nj, nr)), reduced_indices=idx,
        xr_e=np.zeros(nr), tau_e=np.zeros(nj), amplitude=np.zeros((batch_size, nj)),
        omega=np.zeros(batch_size), wave_A=0.0,
        wave_phase=2.0 * np.pi * np.arange(1, n_links + 1) / n_links, wave_link1=False,
        wind=None, air_feedback=True)


def run_batch(p, ctl, X0, t_final, rtol, atol, limit, stop_on_divergence, t_samples):
    """Run the compiled batch integrator; returns a dict of per-trajectory arrays."""
    B, S = X0.shape
    samples = np.zeros((B, t_samples.size, S))
    out = dict(x_final=np.zeros((B, S)), t_end=np.zeros(B), diverged=np.zeros(B, np.bool_),
               t_div=np.zeros(B), nfev=np.zeros(B, np.int64), n_written=np.zeros(B, np.int64),
               ok=np.zeros(B, np.bool_), peaks=np.zeros((B, 2)))
    # One trajectory per work item: diverging ones end early, so static halves would idle.
    with numba.parallel_chunksize(1):
        integrate_batch(p, ctl, np.ascontiguousarray(X0, dtype=np.float64), float(t_final),
                        float(rtol), float(atol), float(limit), bool(stop_on_divergence),
                        np.ascontiguousarray(t_samples, dtype=np.float64), samples,
                        out["x_final"], out["t_end"], out["diverged"], out["t_div"],
                        out["nfev"], out["n_written"], out["ok"], out["peaks"])
    out["samples"] = samples
    return out
