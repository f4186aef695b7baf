"""The cells of the Floquet study (analysis floquet, issue #21, in progress): one task's
periodic orbits and multipliers (evaluate_floquet), run by the studies' one
:class:`~.runner.SweepRunner` (local pool, Dask, resume) like every other kind.

Along each task's cells (frequency descending for the gait, amplitude ascending for torque
undulation) a cell whose settling run diverges or whose settled state is far from periodic
(residual above START_RESIDUAL: Newton is not tried from there) or whose Newton fails is
shot again from the previous cell's orbit (continuation), so unstable orbits are found too
where they continue from stable ones.
"""
from __future__ import annotations

import numpy as np

from ..model import (ChainModel, LQRController, ModelInputError, TravellingWaveGait,
                     torque_undulation_controller)
from ..model.floquet import floquet, orbit_glide, two_period_residual
from ..model.lqr import default_weights
from ..model.periodic_orbit import (PeriodMap, find_periodic_orbit, scaled_residual,
                                    settled_start)


#: Relative FD step of the accuracy estimate of each cell's max |mu|.
CHECK_STEP = 1e-3
#: What the outcome of a cell holds (after the cell's coordinates).
OUTCOME = ("status", "start", "settle_diverged", "start_residual", "iterations", "residual",
           "two_period_residual", "max_abs_mu", "mu_angle_deg", "rate_1_s", "decay_time_s",
           "yaw_multiplier_error", "yaw_coupling", "step_error", "forward_speed_m_s",
           "sink_speed_m_s", "glide_angle_deg", "heading_drift_deg_s")
#: status: 0 converged, 1 no start (settling diverged, no neighbour), 2 Newton failed,
#: 3 not settled (the settled state's residual above START_RESIDUAL, no neighbour).
STATUS = ("converged", "no start", "Newton failed", "not settled")
#: Largest residual of the settled state from which Newton is tried (one trajectory decides).
#: A heuristic cut: the passive glides that wander change by 0.3..13 per period after 20-30 s,
#: and Newton failed from there (n = 16 at 2 Hz: > 6 min); n = 3 at 2 Hz starts at 0.12 and
#: converges.
START_RESIDUAL = 0.2


def _cell(pmap, previous):
    """One cell: (outcome row, orbit or None)."""
    row = dict.fromkeys(OUTCOME, np.nan)
    z0, settle_div = settled_start(pmap)
    row["settle_diverged"] = float(settle_div)
    orbit, how, status = None, 0, 1
    if not settle_div:
        img, _, div = pmap(z0[None, :])
        row["start_residual"] = np.inf if div[0] else scaled_residual(pmap, z0, img[0])
        status = 3
        if row["start_residual"] < START_RESIDUAL:
            orbit = find_periodic_orbit(pmap, z0)
    if (orbit is None or not orbit.converged) and previous is not None:
        orbit, how = find_periodic_orbit(pmap, previous), 1
    row["start"] = how
    if orbit is None:
        row["status"] = status
        return row, None
    row["iterations"] = len(orbit.residuals) - 1
    row["residual"] = orbit.residual
    if not orbit.converged:
        row["status"] = 2
        return row, None
    row["status"] = 0
    res = floquet(pmap, orbit.monodromy, check_step=CHECK_STEP)
    mu = res.multipliers[0]
    row.update(two_period_residual=two_period_residual(pmap, orbit), max_abs_mu=res.max_abs,
               mu_angle_deg=float(np.degrees(np.angle(mu))), rate_1_s=res.rate_1_s,
               decay_time_s=res.decay_time_s,
               yaw_multiplier_error=abs(res.yaw_multiplier - 1.0),
               yaw_coupling=res.yaw_coupling, step_error=res.step_error)
    try:
        g = orbit_glide(pmap, orbit)
        row.update(forward_speed_m_s=g.forward_speed_m_s, sink_speed_m_s=g.sink_speed_m_s,
                   glide_angle_deg=g.glide_angle_deg, heading_drift_deg_s=g.heading_drift_deg_s)
    except ModelInputError:
        pass
    return row, orbit.reduced


def evaluate_floquet(task, single_thread=True):
    """Outcome rows (k, len(OUTCOME)) of one task: a gait n with its frequencies, or a
    torque (n, f) with its amplitudes."""
    if single_thread:
        import numba

        numba.set_num_threads(1)
    n = int(task["n"])
    model = ChainModel(n)
    rows, previous = [], None
    if task["kind"] == "floquet_gait":
        for f in task["frequencies_hz"]:
            pmap = PeriodMap(model, gait=TravellingWaveGait(n, f))
            row, previous = _cell(pmap, previous)
            rows.append([row[k] for k in OUTCOME])
    else:
        Q, R = default_weights(model, max_torque=float(task["lqr_max_torque"]))
        base = torque_undulation_controller(model, amplitude=0.0, Q=Q, R=R,
                                            max_effort=float(task["max_effort"]))
        for a in task["amplitudes"]:   # the same LQR design for every amplitude
            ctrl = LQRController(model, base.fixed_point, base.K, base.A, base.B, Q, R,
                                 amplitude=a, frequency_hz=task["frequency_hz"],
                                 max_effort=base.max_effort)
            row, previous = _cell(PeriodMap(model, controller=ctrl), previous)
            rows.append([row[k] for k in OUTCOME])
    return np.array(rows, dtype=float)
