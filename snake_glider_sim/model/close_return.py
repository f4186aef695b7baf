"""Newton's start for the periodic-orbit search: the closest return of a glide (issue #21).

A glide under a periodic input is sampled at whole periods (phase 0 of the input) for
``duration_s``; the sample whose one-period image (the next sample) is nearest to itself,
after a transient, is the start. For a glide that settles onto a stable orbit this is the
last sample (the residual falls along the run), as before; for a glide that wanders near an
orbit without settling on it (the passive gait, STUDIES.md) it is the moment it passes
closest -- the close-return method of the chaotic-dynamics literature for unstable periodic
orbits -- at no extra cost: the residuals are differences of samples of one run.

The run is integrated at a looser tolerance (SETTLE_RTOL) than the one-period map (its
error only moves Newton's start); it also gives the glide over the run (path glide angle,
peak tilt), the figure of merit of a glide that has no periodic orbit to report.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ModelInputError, check_number

#: Tolerances of the sampling run (rtol, atol): the start only, not the map (MAP_RTOL).
SETTLE_RTOL, SETTLE_ATOL = 1e-9, 1e-11
#: Default sampling run and the transient not searched, s.
DURATION_S, TRANSIENT_S = 20.0, 5.0


@dataclass
class CloseReturn:
    """The closest return of a sampled glide.

    Attributes
    ----------
    z : (m,) ndarray or None
        Reduced state at the closest return (None: no sample after the transient).
    residual : float
        Its one-period residual, as :func:`~.periodic_orbit.scaled_residual` but of the
        sampling run (inf without a start).
    time_s : float
        When it was passed, s.
    diverged : bool
        The run reached the 80 deg limit (then only the samples before it are searched).
    end_s : float
        End of the run, s.
    peak_tilt_deg : float
        Largest |phi| or |psi| after the transient, deg.
    path_glide_angle_deg : float
        atan(height lost / horizontal path length) of the centre of mass, from its positions
        at the whole periods after the transient, deg (NaN with fewer than two of them).
    """

    z: np.ndarray
    residual: float
    time_s: float
    diverged: bool
    end_s: float
    peak_tilt_deg: float
    path_glide_angle_deg: float


def close_return_start(pmap, x0=None, duration_s=DURATION_S, transient_s=TRANSIENT_S):
    """Fly ``x0`` for ``duration_s``, sampled at whole periods, and find its closest return.

    Parameters
    ----------
    pmap : PeriodMap
    x0 : (state_size,) array_like, optional
        Default: the fixed point with 2 % more velocity (torque, figure 3) or figure 8D's
        upright start (gait, :func:`~.simulate.passive_initial_state`).
    duration_s : float
        Sampling run, s (at least two periods after the transient, at most 600 s).
    transient_s : float
        Samples before this time are not searched, s (>= 0).

    Returns
    -------
    CloseReturn

    Raises
    ------
    ModelInputError
        Bad state or times, or an integration failure.
    """
    from .periodic_orbit import PeriodMap, scaled_residual
    from .simulate import initial_state, passive_initial_state

    T = pmap.period_s
    transient_s = check_number(transient_s, "transient_s", 0.0, 600.0, "s")
    duration_s = check_number(duration_s, "duration_s", transient_s + 2.0 * T, 600.0, "s")
    if x0 is None:
        x0 = passive_initial_state(pmap.model, pmap.gait) if pmap.gait is not None else \
            initial_state(pmap.model, pmap.controller.fixed_point, 0.0, 0.0, 0.02)
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (pmap.model.state_size,) or not np.all(np.isfinite(x0)):
        raise ModelInputError(f"x0 must be a finite state of {pmap.model.state_size} numbers")
    loose = PeriodMap(pmap.model, gait=pmap.gait, controller=pmap.controller,
                      period_scale=pmap.period_s * pmap.frequency_hz, rtol=SETTLE_RTOL,
                      atol=SETTLE_ATOL)
    periods = int(np.floor(duration_s / T + 1e-9))
    r = loose.run(x0[None, :], periods, output_dt=T)
    X = r.x[0][np.isfinite(r.x[0, :, 0])]
    t = r.t[:X.shape[0]]
    late = t >= transient_s - 1e-9
    Z, Xl = X[late][:, pmap.indices], X[late]
    peak = float(np.degrees(np.max(np.abs(Xl[:, 3:5])))) if Xl.size else np.nan
    path = np.nan
    if Xl.shape[0] >= 2:
        com = np.array([pmap.model.telemetry(x).com_position for x in Xl])
        drop = com[0, 2] - com[-1, 2]
        horizontal = np.sum(np.hypot(np.diff(com[:, 0]), np.diff(com[:, 1])))
        path = float(np.degrees(np.arctan2(drop, horizontal)))
    common = dict(diverged=bool(r.diverged[0]), end_s=float(r.t_end[0]), peak_tilt_deg=peak,
                  path_glide_angle_deg=path)
    if Z.shape[0] < 2:
        return CloseReturn(z=None, residual=np.inf, time_s=np.nan, **common)
    res = np.array([scaled_residual(pmap, Z[k], Z[k + 1]) for k in range(Z.shape[0] - 1)])
    k = int(np.argmin(res))
    return CloseReturn(z=Z[k].copy(), residual=float(res[k]), time_s=float(t[late][k]),
                       **common)
