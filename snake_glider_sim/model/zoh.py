"""Flying a controller the way the sim node does: zero-order hold at the control rate.

:func:`simulate_zoh` holds the torque of a ``(t, x) -> tau`` controller (a
:class:`~.heading_controller.HeadingController`, an LQR, any callable) over each control
period and integrates with the sim node's own core, :class:`~.stepper.ChainSimulator` (one
compiled classical-RK4 call per period, the wind at the stage times), so the library's
100 Hz loop and the node cannot drift apart. Its record carries the heading of
:mod:`.heading`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .blas import one_blas_thread
from .errors import ModelInputError, check_positive
from .heading import heading
from .limits import DIVERGENCE_ANGLE_DEG, MAX_T_FINAL_S, check_law, check_samples
from .stepper import ChainSimulator


@dataclass
class HeadingRun:
    """Result of :func:`simulate_zoh`: samples at the control rate (t = 0 first).

    t : (k,) s.  x : (k, state_size).  tau : (k, n-1) N m applied over [t_i, t_i + dt).
    heading_rad : (k,) unwrapped.  turning : (k,) bool.  diverged : bool.
    divergence_time : float or None, s.
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    heading_rad: np.ndarray
    turning: np.ndarray
    diverged: bool
    divergence_time: float | None


@one_blas_thread
def simulate_zoh(model, x0, t_final, controller, control_dt=0.01, n_sub=10,
                 divergence_deg=DIVERGENCE_ANGLE_DEG, feedback="air"):
    """Fly ``controller`` the way the sim node does: its torque held over each control period
    of ``control_dt`` s (zero-order hold), integrated by the sim node's own core
    (:class:`~.stepper.ChainSimulator`: ``n_sub`` classical RK4 steps of
    ``control_dt / n_sub``, one compiled call per period, the wind of
    ``model.wind`` at the period's time). Stops when |phi| or |psi| reaches ``divergence_deg``
    (checked at the control rate) or the state stops being finite. ``feedback``: "air" (the
    controller is given the state relative to the air, as simulate does by default) or
    "inertial"; the same in still air.
    """
    if not isinstance(feedback, str) or feedback not in ("air", "inertial"):
        raise ModelInputError(f"feedback must be 'air' or 'inertial', got {feedback!r}"[:160])
    if controller is None:
        raise ModelInputError("simulate_zoh: controller must be callable, got None")
    check_law(model, controller, None, "simulate_zoh")
    air = feedback == "air" and not model.wind.is_still
    t_final = check_positive(t_final, "t_final", "s")
    if t_final > MAX_T_FINAL_S:
        raise ModelInputError(f"t_final must be at most {MAX_T_FINAL_S:g} s, got {t_final!r}")
    control_dt = check_positive(control_dt, "control_dt", "s")
    check_samples(t_final, control_dt, model.state_size, "control_dt")
    if isinstance(n_sub, bool) or not (isinstance(n_sub, (int, np.integer)) and
                                       1 <= n_sub <= 100000):
        raise ModelInputError(f"n_sub must be an integer in 1..100000, got {n_sub!r}"[:160])
    x = model.check_state(x0, "x0").copy()
    divergence_deg = check_positive(divergence_deg, "divergence_deg", "deg")
    limit = math.radians(divergence_deg)
    steps = int(round(t_final / control_dt))
    S = model.state_size
    xs = np.empty((steps + 1, S))
    taus = np.zeros((steps + 1, model.n_joints))
    turning = np.zeros(steps + 1, bool)
    xs[0] = x
    diverged, t_div, k = False, None, 0
    if max(abs(x[3]), abs(x[4])) >= limit:
        diverged, t_div = True, 0.0
    # The sim node's core flies it: the same periods, time grid and divergence rule.
    core = ChainSimulator(model, x)
    dt = control_dt / n_sub
    while not diverged and k < steps:
        t, x = core.t, core.x  # (t = k control_dt)
        tau = np.asarray(controller(t, model.air_relative_state(t, x) if air else x),
                         dtype=float)
        taus[k] = tau
        st = getattr(controller, "status", None)
        turning[k] = bool(st().turning) if callable(st) else False
        outcome = core.advance(control_dt, dt, divergence_deg, tau=tau)
        k += 1
        xs[k] = core.failed_state if outcome == "failed" else core.x
        if outcome != "stepped":
            diverged, t_div = True, k * control_dt
    xs, taus, turning = xs[:k + 1], taus[:k + 1], turning[:k + 1]
    if k:
        taus[k] = taus[k - 1]
        turning[k] = turning[k - 1]
    return HeadingRun(t=np.arange(k + 1) * control_dt, x=xs, tau=taus,
                      heading_rad=np.unwrap(heading(model, xs)), turning=turning,
                      diverged=diverged, divergence_time=t_div)
