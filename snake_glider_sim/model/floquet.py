"""Floquet multipliers of the periodic orbits of :mod:`.periodic_orbit`, the checks of the
monodromy, and the decay of a perturbation measured by simulating the full model (issue #21).

Checks (``test/test_floquet.py``):

* **the trivial multiplier of the yaw symmetry**: the monodromy is also taken with chi as a
  coordinate (``Monodromy.with_yaw``); the dynamics do not depend on chi, so its column must
  be (1, 0, ..., 0) and its multiplier 1, to YAW_TOL (the FD noise: measured 1e-8..1e-6);
  translations need no check (no right-hand side reads the position);
* **periodicity without restart** (:func:`two_period_residual`): a fixed point of a map
  timed to a period of the input is a fixed point of the flow over 2T in one continuous run;
  a mis-timed map's is not (the input's phase at T is not its phase at 0);
* **the decay rate** (:func:`measured_decay`): the orbit plus a small perturbation along an
  eigenvector, flown by the full model over K periods in one run (the compiled integrator,
  or with ``method="DOP853"`` scipy's eighth-order one), must shrink (or grow) at
  ln|mu| per period. For a real mu the measure is the norm of the deviation at t = kT; for
  a complex pair (the perturbation along Re v stays in the invariant plane of v, v-bar and
  rotates in it) the area spanned by the deviations at kT and (k+1)T, which scales by
  |mu|^2 per period whatever the rotation. Deviations are measured in the scaled
  coordinates z_i / max(1, |z*_i|). The slope of the logarithm is a least-squares fit over
  k. The method's errors: the nonlinear terms (bias proportional to the amplitude, estimated
  by halving it: :func:`decay_tolerance`), the FD error of mu (``step_error``), integration
  noise (about 1e-10 / amplitude, small at amplitude 1e-4).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ModelInputError, check_number
from .periodic_orbit import CHI, monodromy, scaled_residual

#: Allowed |mu_yaw - 1| and max |d z / d chi| of the yaw symmetry's trivial multiplier.
YAW_TOL = 1e-5
#: Default amplitude of the perturbation of :func:`measured_decay` (scaled coordinates).
DECAY_AMPLITUDE = 1e-4
#: Floor of :func:`decay_tolerance`, in ln|mu| per period (integration noise and the fit).
DECAY_FLOOR = 1e-4


@dataclass
class FloquetResult:
    """Floquet multipliers of a periodic orbit (:func:`floquet`).

    Attributes
    ----------
    multipliers : (m,) ndarray
        Eigenvalues of the reduced monodromy, largest |mu| first.
    eigenvectors : (m, m) ndarray
        Columns, in the order of ``multipliers``.
    max_abs : float
        Largest |mu| (the trivial yaw multiplier is not among them).
    rate_1_s : float
        ln(max_abs) / T, 1/s: decay (< 0) or growth (> 0) rate of perturbations.
    decay_time_s : float
        -T / ln(max_abs), s: e-folding time (inf at |mu| = 1; negative: growth time).
    yaw_multiplier : float
        The trivial multiplier of the yaw symmetry (should be 1).
    yaw_coupling : float
        max |d z' / d chi| (should be 0).
    step_error : float
        |max_abs(step) - max_abs(check_step)| (NaN if not checked).
    """

    multipliers: np.ndarray
    eigenvectors: np.ndarray
    max_abs: float
    rate_1_s: float
    decay_time_s: float
    yaw_multiplier: float
    yaw_coupling: float
    step_error: float = np.nan


def floquet(pmap, mono, check_step=None):
    """Floquet multipliers, decay rate and the yaw check from a monodromy.

    Parameters
    ----------
    pmap : PeriodMap
    mono : Monodromy
        At the orbit (``PeriodicOrbit.monodromy``).
    check_step : float, optional
        A second relative FD step: the monodromy is recomputed with it and the change of
        max |mu| is ``step_error``.

    Returns
    -------
    FloquetResult

    Raises
    ------
    ModelInputError
        As :func:`monodromy` (with ``check_step``).
    """
    mu, vec = np.linalg.eig(mono.reduced)
    order = np.argsort(-np.abs(mu), kind="stable")
    mu, vec = mu[order], vec[:, order]
    top = float(np.abs(mu[0]))
    log = np.log(top)
    full_mu, full_vec = np.linalg.eig(mono.with_yaw)
    k = int(np.argmax(np.abs(full_vec[0]) / np.linalg.norm(full_vec, axis=0)))
    err = np.nan
    if check_step is not None:
        other = monodromy(pmap, mono.z, check_step)
        err = abs(float(np.abs(np.linalg.eigvals(other.reduced)).max()) - top)
    return FloquetResult(multipliers=mu, eigenvectors=vec, max_abs=top,
                         rate_1_s=log / pmap.period_s,
                         decay_time_s=(-pmap.period_s / log) if log != 0 else np.inf,
                         yaw_multiplier=float(np.real(full_mu[k])),
                         yaw_coupling=float(np.abs(mono.with_yaw[1:, 0]).max()),
                         step_error=err)


def two_period_residual(pmap, orbit):
    """Periodicity over two periods in one continuous run from the orbit's state.

    Newton makes P(z*) = z* for the map as timed; only if the map's time is a period of the
    input is z* also a fixed point of the flow over 2T flown without restart (a mis-timed
    map's fixed point is not: the input's phase at T is not its phase at 0).

    Parameters
    ----------
    pmap : PeriodMap
    orbit : PeriodicOrbit

    Returns
    -------
    float
        max_i |x(2T)_i - z*_i| / max(1, |z*_i|) (inf if the run diverged).

    Raises
    ------
    ModelInputError
        An integration failure.
    """
    r = pmap.run(orbit.state[None, :], 2.0)
    if r.diverged[0]:
        return np.inf
    return scaled_residual(pmap, orbit.reduced, r.x_final[0, pmap.indices])


@dataclass
class DecayMeasurement:
    """The decay (growth) of a perturbation measured by simulation (:func:`measured_decay`).

    Attributes
    ----------
    log_multiplier : float
        Measured ln|mu| per period (fitted slope).
    rate_1_s : float
        log_multiplier / T, 1/s.
    predicted_log_multiplier : float
        ln|mu| of the multiplier perturbed along.
    amplitude : float
        Size of the perturbation (scaled coordinates).
    periods : int
        K, periods flown.
    measure : (k,) ndarray
        The logarithms fitted (of norms, or of areas for a complex pair), per period.
    complex_pair : bool
        The multiplier is one of a complex pair (areas measured).
    """

    log_multiplier: float
    rate_1_s: float
    predicted_log_multiplier: float
    amplitude: float
    periods: int
    measure: np.ndarray
    complex_pair: bool


def measured_decay(pmap, orbit, result, index=0, amplitude=DECAY_AMPLITUDE, periods=None,
                   method=None):
    """Fly the orbit plus a perturbation along eigenvector ``index``; fit its decay.

    Parameters
    ----------
    pmap : PeriodMap
    orbit : PeriodicOrbit
        Converged.
    result : FloquetResult
        Its multipliers and eigenvectors.
    index : int
        Which multiplier (0: the largest |mu|).
    amplitude : float
        Norm of the perturbation in scaled coordinates, 1e-8..1e-1.
    periods : int, optional
        K (default: enough for a factor e^3 of change, 4..40).
    method : str, optional
        None: the compiled Dormand-Prince of the map (one continuous run); a method of
        ``scipy.integrate.solve_ivp`` (e.g. "DOP853"): that integrator instead
        (:func:`~.simulate.simulate`, ``integrator="scipy"``), at the map's tolerances, an
        integrator independent of the one the monodromy was made with.

    Returns
    -------
    DecayMeasurement

    Raises
    ------
    ModelInputError
        A bad index, amplitude or periods, a diverged run or an integration failure.
    """
    m = pmap.size
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) \
            or not 0 <= index < m:
        raise ModelInputError(f"index must be an integer in 0..{m - 1}, got {index!r}"[:160])
    check_number(amplitude, "amplitude", 1e-8, 1e-1, "(scaled)")
    mu = complex(result.multipliers[index])
    log_mu = float(np.log(abs(mu)))
    if periods is None:
        periods = int(np.clip(np.ceil(3.0 / max(abs(log_mu), 1e-3)), 4, 40))
    if isinstance(periods, bool) or not isinstance(periods, (int, np.integer)) \
            or not 2 <= periods <= 1000:
        raise ModelInputError(f"periods must be an integer in 2..1000, got {periods!r}")
    scale = pmap.scale(orbit.reduced)
    v = result.eigenvectors[:, index]
    pair = abs(mu.imag) > 1e-12 * abs(mu)
    d = np.real(v) if np.linalg.norm(np.real(v)) >= np.linalg.norm(np.imag(v)) else np.imag(v)
    d = d / np.linalg.norm(d / scale)
    x0 = orbit.state.copy()
    x0[pmap.indices] += amplitude * d
    T = pmap.period_s
    if method is None:
        r = pmap.run(x0[None, :], periods, output_dt=T)
        t, x, diverged = r.t, r.x[0], bool(r.diverged[0])
    else:
        from .simulate import simulate

        tr = simulate(pmap.model, x0, periods * T, controller=pmap.controller,
                      gait=pmap.gait, method=method, rtol=pmap.rtol, atol=pmap.atol,
                      output_dt=T, integrator="scipy")
        t, x, diverged = tr.t, tr.x, tr.diverged
    if diverged:
        raise ModelInputError("measured_decay: the perturbed orbit reached the 80 deg limit")
    k = np.rint(t / T).astype(int)
    keep = np.flatnonzero(np.abs(t - k * T) < 1e-9 * max(1.0, T))
    _, first = np.unique(k[keep], return_index=True)
    samples = x[keep[first]][:, pmap.indices]               # at t = 0, T, ..., KT
    dev = (samples - orbit.reduced) / scale
    if pair:
        g11 = np.einsum("ij,ij->i", dev[:-1], dev[:-1])
        g22 = np.einsum("ij,ij->i", dev[1:], dev[1:])
        g12 = np.einsum("ij,ij->i", dev[:-1], dev[1:])
        measure = 0.5 * np.log(np.maximum(g11 * g22 - g12 * g12, 1e-300))
        slope = np.polyfit(np.arange(measure.size), measure, 1)[0] / 2.0
    else:
        measure = np.log(np.linalg.norm(dev, axis=1))
        slope = np.polyfit(np.arange(measure.size), measure, 1)[0]
    return DecayMeasurement(log_multiplier=float(slope), rate_1_s=float(slope) / T,
                            predicted_log_multiplier=log_mu, amplitude=float(amplitude),
                            periods=int(periods), measure=measure, complex_pair=bool(pair))


def decay_tolerance(full, half, result):
    """The tolerance of |measured - predicted| ln|mu| from the method's errors.

    Parameters
    ----------
    full, half : DecayMeasurement
        At an amplitude and at half of it (the nonlinear bias is linear in the amplitude:
        that of ``half`` is about ``full - half``; counted twice).
    result : FloquetResult
        With ``step_error`` (the FD error of max |mu|; 0 if not checked).

    Returns
    -------
    float
        2 |full - half| + step_error / |mu| + DECAY_FLOOR, in ln|mu| per period.
    """
    fd = 0.0 if not np.isfinite(result.step_error) else result.step_error / result.max_abs
    return 2.0 * abs(full.log_multiplier - half.log_multiplier) + fd + DECAY_FLOOR


@dataclass
class GlideOfOrbit:
    """The glide along a periodic orbit, averaged over one period (:func:`orbit_glide`).

    Attributes
    ----------
    forward_speed_m_s : float
        Mean horizontal speed of the centre of mass, m/s.
    sink_speed_m_s : float
        Mean sinking speed of the centre of mass (> 0 down), m/s.
    glide_angle_deg : float
        atan(sink / forward), deg (smaller: farther per height).
    heading_drift_deg_s : float
        Yaw change per period / T, deg/s (positive: left, counter-clockwise from above).
    """

    forward_speed_m_s: float
    sink_speed_m_s: float
    glide_angle_deg: float
    heading_drift_deg_s: float


def orbit_glide(pmap, orbit, samples=48):
    """Mean forward and sinking speed, glide angle and heading drift of a periodic orbit.

    Parameters
    ----------
    pmap : PeriodMap
    orbit : PeriodicOrbit
    samples : int
        Samples per period of the centre-of-mass velocity (4..10000).

    Returns
    -------
    GlideOfOrbit

    Raises
    ------
    ModelInputError
        Bad samples, a diverged run or an integration failure.
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) \
            or not 4 <= samples <= 10000:
        raise ModelInputError(f"samples must be an integer in 4..10000, got {samples!r}")
    T = pmap.period_s
    r = pmap.run(orbit.state[None, :], 1.0, output_dt=T / samples)
    if r.diverged[0]:
        raise ModelInputError("orbit_glide: the orbit reached the 80 deg limit")
    x = r.x[0][np.isfinite(r.x[0, :, 0])]
    t = r.t[:x.shape[0]]
    v = np.array([pmap.model.telemetry(xi).com_velocity for xi in x])
    # Means over the period of the centre-of-mass velocity (trapezoid rule on the samples).
    w = np.diff(t) / (t[-1] - t[0])

    def mean(y):
        return float(np.sum(0.5 * (y[1:] + y[:-1]) * w))

    forward, sink = mean(np.hypot(v[:, 0], v[:, 1])), -mean(v[:, 2])
    drift = (r.x_final[0, CHI] - orbit.state[CHI]) / T
    return GlideOfOrbit(forward_speed_m_s=float(forward), sink_speed_m_s=float(sink),
                        glide_angle_deg=float(np.degrees(np.arctan2(sink, forward))),
                        heading_drift_deg_s=float(np.degrees(drift)))


def analyse(pmap, z0=None, check_step=None, **newton):
    """Settle (unless ``z0``), shoot for the periodic orbit and take its multipliers.

    Parameters
    ----------
    pmap : PeriodMap
    z0 : (m,) array_like, optional
        Newton's start (default: :func:`~.periodic_orbit.settled_start`'s state, when the
        settling run does not diverge).
    check_step : float, optional
        As :func:`floquet`.
    **newton
        tol, max_iter, step of :func:`~.periodic_orbit.find_periodic_orbit`.

    Returns
    -------
    orbit : PeriodicOrbit or None
        None when the settling run diverged (no start).
    result : FloquetResult or None
        None unless the orbit converged.

    Raises
    ------
    ModelInputError
        As :func:`~.periodic_orbit.find_periodic_orbit` and :func:`floquet`.
    """
    from .periodic_orbit import find_periodic_orbit, settled_start

    if z0 is None:
        z0, diverged = settled_start(pmap)
        if diverged:
            return None, None
    orbit = find_periodic_orbit(pmap, z0, **newton)
    if not orbit.converged:
        return orbit, None
    return orbit, floquet(pmap, orbit.monodromy, check_step)
