"""The control laws inside the compiled loops: the affine LQR law with torque undulation
(equations 5 and 6) and the travelling-wave gait (equation 7), one row per trajectory.
"""
from __future__ import annotations

import math
from collections import namedtuple

from numba import njit

from .aero import wind_body
from .dynamics import rhs_prescribed_into, rhs_torque_into


# ---------------------------------------------------------------------------- controllers
# Parameters of the compiled controllers, one row per trajectory where they differ.
Control = namedtuple("Control", [
    "mode",          # 0: affine torque law (LQR + undulation, eq. 5/6); 1: travelling wave (eq. 7)
    "K", "reduced_indices", "xr_e", "tau_e",   # eq. (5): tau_e - K (x_r - x_r,e)
    "amplitude",     # (B, n-1): alpha_u h, N m, of eq. (6)
    "omega",         # (B,): Omega_u, rad/s (torque undulation or gait)
    "wave_A", "wave_phase", "wave_link1",      # eq. (7): A, 2 pi j / n (j = 1..n), link 1 too
    "wind",          # (B, L): each trajectory's wind, flat encoding (Wind.to_array, zero-
                     # padded), or None: still air for all (the pruned specialisation)
    "air_feedback",  # bool: the torque law sees the body velocity relative to the air
])


@njit(cache=True)
def _torque(ctl, b, t, x, tau):
    nj = tau.size
    idx = ctl.reduced_indices
    st = 0.0
    if ctl.omega[b] != 0.0:
        st = math.sin(ctl.omega[b] * t)
    for k in range(nj):
        s = 0.0
        for q in range(idx.size):
            s += ctl.K[k, q] * (x[idx[q]] - ctl.xr_e[q])
        tau[k] = ctl.tau_e[k] - s + ctl.amplitude[b, k] * st


@njit(cache=True)
def wave_shape(ctl, b, t, nj, th, thd, thdd):
    """Travelling wave of equation (7) and its derivatives (theta_j for j = 2..n)."""
    A = ctl.wave_A
    w = ctl.omega[b]
    ph = ctl.wave_phase
    p0, v0, a0 = 0.0, 0.0, 0.0
    if ctl.wave_link1:
        arg = ph[0] - w * t
        p0, v0, a0 = A * math.cos(arg), A * w * math.sin(arg), -A * w * w * math.cos(arg)
    for k in range(nj):
        arg = ph[k + 1] - w * t
        th[k] = A * math.cos(arg) - p0
        thd[k] = A * w * math.sin(arg) - v0
        thdd[k] = -A * w * w * math.cos(arg) - a0


@njit(cache=True)
def _wind_row(winds, b):
    """Row b of the per-trajectory winds, or None (still air for the whole batch)."""
    if winds is None:
        return None
    return winds[b]


@njit(cache=True)
def _air_feedback_state(y, t, wind, ybuf):
    """ybuf = y with v - C w(t); False (ybuf untouched) when no air moves at t."""
    if wind is None:
        return False
    wbx, wby, wbz = wind_body(y, t, wind)
    if wbx == 0.0 and wby == 0.0 and wbz == 0.0:
        return False
    for i in range(y.size):
        ybuf[i] = y[i]
    ybuf[6] -= wbx
    ybuf[7] -= wby
    ybuf[8] -= wbz
    return True


@njit(cache=True)
def closed_loop_rhs(p, ctl, b, t, y, dy, ws, tau, ybuf, th, thd):
    wind = _wind_row(ctl.wind, b)
    if ctl.mode == 0:
        # What the law sees: v - C w(t), the velocity relative to the air (air_feedback).
        if ctl.air_feedback and _air_feedback_state(y, t, wind, ybuf):
            _torque(ctl, b, t, ybuf, tau)
        else:
            _torque(ctl, b, t, y, tau)
        rhs_torque_into(p, y, tau, dy, ws, t, wind)
    else:
        nj = p.n - 1
        for i in range(y.size):
            ybuf[i] = y[i]
        wave_shape(ctl, b, t, nj, th, thd, tau)  # tau holds theta_ddot here
        for k in range(nj):
            ybuf[12 + k] = th[k]
            ybuf[12 + nj + k] = thd[k]
        rhs_prescribed_into(p, ybuf, tau, dy, ws, t, wind)
