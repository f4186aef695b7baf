"""The ROS simulator's fixed-step classical RK4, one whole publish period per call."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import leaf
from .aero import workspace
from .dynamics import rhs_prescribed_into, rhs_torque_into


# ---------------------------------------------------------------------------- fixed-step RK4
# The ROS simulator's integrator: classical RK4 with the input held over each step (zero-order
# hold), ``n_sub`` steps of ``dt`` s per call, so a whole publish period costs one call from
# Python. Same arithmetic, operation for operation, as simulate.rk4_step (tested equal).
@leaf
def _rk4_combine(x, k1, k2, k3, k4, dt, out):
    """out = x + (dt / 6) (k1 + 2 k2 + 2 k3 + k4)."""
    c = dt / 6.0
    for i in range(x.size):
        out[i] = x[i] + c * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i])


@leaf
def _axpy(x, a, k, out):
    """out = x + a k."""
    for i in range(x.size):
        out[i] = x[i] + a * k[i]


@leaf
def _all_finite(x):
    for i in range(x.size):
        if not math.isfinite(x[i]):
            return False
    return True


@leaf
def _rhs_either(p, y, prescribed, u, out, ws, t, wind):
    """The right-hand side of one of the two modes: ``u`` is the joint torque (N m) or, with
    ``prescribed``, the held shape acceleration (rad/s^2); at time t in the wind."""
    if prescribed:
        rhs_prescribed_into(p, y, u, out, ws, t, wind)
    else:
        rhs_torque_into(p, y, u, out, ws, t, wind)


@njit(cache=True)
def _rk4_period(p, y, prescribed, u, dt, n_sub, t0, wind):
    """``n_sub`` classical RK4 steps of ``dt`` s from ``y`` at time ``t0`` (changed in place)
    with ``u`` held (the wind is not held: it is part of the plant, evaluated at the stage
    times); the substeps done (fewer than n_sub if a step gave a non-finite state: ``y`` is
    then the last finite one)."""
    ws = workspace(p.n)
    S = y.size
    k1, k2, k3, k4 = np.empty(S), np.empty(S), np.empty(S), np.empty(S)
    ys, y_new = np.empty(S), np.empty(S)
    half = 0.5 * dt
    for step in range(n_sub):
        t = t0 + step * dt
        _rhs_either(p, y, prescribed, u, k1, ws, t, wind)
        _axpy(y, half, k1, ys)
        _rhs_either(p, ys, prescribed, u, k2, ws, t + half, wind)
        _axpy(y, half, k2, ys)
        _rhs_either(p, ys, prescribed, u, k3, ws, t + half, wind)
        _axpy(y, dt, k3, ys)
        _rhs_either(p, ys, prescribed, u, k4, ws, t + dt, wind)
        _rk4_combine(y, k1, k2, k3, k4, dt, y_new)
        if not _all_finite(y_new):
            return step
        y[:] = y_new
    return n_sub


@njit(cache=True)
def rk4_period_torque(p, x, tau, dt, n_sub, t0, wind):
    """``n_sub`` RK4 steps of ``dt`` s from state ``x`` at time ``t0`` (s) with joint torques
    ``tau`` (N m) held (eq. 2 and 3), in the wind ``wind`` (flat encoding). Returns (new
    state, substeps done): fewer than n_sub if a step gave a non-finite state (the returned
    state is then the last finite one)."""
    y = x.copy()
    return y, _rk4_period(p, y, False, tau, dt, n_sub, t0, wind)


@njit(cache=True)
def rk4_period_prescribed(p, x, theta, theta_dot, theta_ddot, dt, n_sub, t0, wind):
    """``n_sub`` RK4 steps of ``dt`` s from time ``t0`` with the shape prescribed (eq. 8 to
    10): the shape entries of ``x`` start at (theta, theta_dot) and follow the held shape
    acceleration ``theta_ddot`` (rad/s^2). Returns (new state, substeps done), as
    rk4_period_torque."""
    nj = p.n - 1
    y = x.copy()
    for k in range(nj):
        y[12 + k] = theta[k]
        y[12 + nj + k] = theta_dot[k]
    return y, _rk4_period(p, y, True, theta_ddot, dt, n_sub, t0, wind)
