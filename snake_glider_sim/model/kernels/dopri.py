"""Dormand-Prince 5(4) with scipy RK45's step-size control, initial step, dense output and
event location; a batch of trajectories over all cores, each with its own step and its own
divergence event (section 3).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .aero import workspace
from .control import closed_loop_rhs, wave_shape


# ---------------------------------------------------------------------------- Dormand-Prince
# Dormand & Prince (1980) 5(4) tableau with Shampine's dense output, as scipy's RK45 uses it
# (the tests check these against scipy.integrate.RK45).
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
])
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933,
     87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408,
     701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
])
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERROR_EXPONENT = -1.0 / 5.0   # error estimator of order 4


@njit(cache=True)
def _rms(v):
    s = 0.0
    for i in range(v.size):
        s += v[i] * v[i]
    return math.sqrt(s) / math.sqrt(v.size)


@njit(cache=True)
def _dense(y_old, K, h, theta, out):
    """Shampine's interpolant at t_old + theta h (scipy's RkDenseOutput)."""
    x1 = theta
    x2 = x1 * theta
    x3 = x2 * theta
    x4 = x3 * theta
    for i in range(y_old.size):
        q0 = 0.0
        q1 = 0.0
        q2 = 0.0
        q3 = 0.0
        for s in range(7):
            q0 += K[s, i] * _P[s, 0]
            q1 += K[s, i] * _P[s, 1]
            q2 += K[s, i] * _P[s, 2]
            q3 += K[s, i] * _P[s, 3]
        out[i] = y_old[i] + h * (q0 * x1 + q1 * x2 + q2 * x3 + q3 * x4)


@njit(cache=True)
def _event_root(y_old, K, h, t_old, index, limit, ybuf):
    """Time in the step where |y[index]| reaches ``limit`` (it is below at the start and not
    below at the end), by Brent-like bisection-secant (Illinois) on the dense output."""
    a, b = 0.0, 1.0
    _dense(y_old, K, h, a, ybuf)
    fa = limit - abs(ybuf[index])
    _dense(y_old, K, h, b, ybuf)
    fb = limit - abs(ybuf[index])
    if fa == 0.0:
        return 0.0
    side = 0
    for _ in range(200):
        if fb == fa:
            m = 0.5 * (a + b)
        else:
            m = (a * fb - b * fa) / (fb - fa)
        if not (a < m < b) or (b - a) < 1e-14:
            m = 0.5 * (a + b)
        _dense(y_old, K, h, m, ybuf)
        fm = limit - abs(ybuf[index])
        if fm == 0.0 or (b - a) * abs(h) < 4.0 * 2.220446049250313e-16 * (1.0 + abs(t_old)):
            return m
        if (fm > 0.0) == (fa > 0.0):
            a, fa = m, fm
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = m, fm
            if side == 1:
                fa *= 0.5
            side = 1
    return 0.5 * (a + b)


@njit(cache=True)
def _dopri_workspace(p):
    """Buffers of one trajectory: (rhs workspace, tau, th, thd, ybuf, K, y_new, ystage, f0,
    scale, err) for a state of 12 + 2 (n - 1) numbers."""
    S = 12 + 2 * (p.n - 1)
    nj = p.n - 1
    return (workspace(p.n), np.zeros(nj), np.zeros(nj), np.zeros(nj), np.zeros(S),
            np.zeros((7, S)), np.zeros(S), np.zeros(S), np.zeros(S), np.zeros(S), np.zeros(S))


@njit(cache=True)
def _initial_step(p, ctl, b, t, y, f0, interval, rtol, atol, dw):
    """First step size (Hairer, Norsett & Wanner, II.4, as scipy's select_initial_step);
    ``f0`` holds f(t, y). Costs one evaluation of f."""
    ws, tau, th, thd, ybuf, K, _, ystage, _, scale, err = dw
    S = y.size
    for i in range(S):
        scale[i] = atol + abs(y[i]) * rtol
        err[i] = y[i] / scale[i]
    d0 = _rms(err)
    for i in range(S):
        err[i] = f0[i] / scale[i]
    d1 = _rms(err)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, interval)
    for i in range(S):
        ystage[i] = y[i] + h0 * f0[i]
    closed_loop_rhs(p, ctl, b, t + h0, ystage, K[1], ws, tau, ybuf, th, thd)
    for i in range(S):
        err[i] = (K[1, i] - f0[i]) / scale[i]
    d2 = _rms(err) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 5.0)
    return min(100 * h0, h1, interval)


@njit(cache=True)
def _rk_stages(p, ctl, b, t, h, y, dw):
    """One Dormand-Prince step of length h from (t, y) (scipy's rk_step): the stages K[0..6]
    (K[0] = f0 on entry) and y_new; six evaluations of f."""
    ws, tau, th, thd, ybuf, K, y_new, ystage, f0, _, _ = dw
    S = y.size
    for i in range(S):
        K[0, i] = f0[i]
    for s in range(1, 6):
        for i in range(S):
            acc = 0.0
            for q in range(s):
                acc += K[q, i] * _A[s, q]
            ystage[i] = y[i] + acc * h
        closed_loop_rhs(p, ctl, b, t + _C[s] * h, ystage, K[s], ws, tau, ybuf, th, thd)
    for i in range(S):
        acc = 0.0
        for q in range(6):
            acc += K[q, i] * _B[q]
        y_new[i] = y[i] + h * acc
    closed_loop_rhs(p, ctl, b, t + h, y_new, K[6], ws, tau, ybuf, th, thd)


@njit(cache=True)
def _error_norm(y, h, rtol, atol, dw):
    """RMS of the embedded 4th-order error estimate, scaled by atol + rtol max(|y|, |y_new|)."""
    K, y_new, err = dw[5], dw[6], dw[10]
    for i in range(y.size):
        sc = atol + max(abs(y[i]), abs(y_new[i])) * rtol
        acc = 0.0
        for q in range(7):
            acc += K[q, i] * _E[q]
        err[i] = acc * h / sc
    return _rms(err)


@njit(cache=True)
def _accepted_step(p, ctl, b, t, y, t_final, h_abs, rtol, atol, dw):
    """Try steps from (t, y) until one is accepted (scipy's step-size control).

    Returns (ok, t_new, h, next h_abs, evaluations of f); ok is False when the step size fell
    below 10 ulp of t (scipy's "step size too small")."""
    min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
    if h_abs < min_step:
        h_abs = min_step
    rejected = False
    nfev = 0
    while True:
        if h_abs < min_step:
            return False, t, 0.0, h_abs, nfev
        t_new = t + h_abs
        if t_new - t_final > 0:
            t_new = t_final
        h = t_new - t
        h_abs = abs(h)
        _rk_stages(p, ctl, b, t, h, y, dw)
        nfev += 6
        error_norm = _error_norm(y, h, rtol, atol, dw)
        if error_norm < 1.0:
            if error_norm == 0.0:
                factor = _MAX_FACTOR
            else:
                factor = min(_MAX_FACTOR, _SAFETY * error_norm ** _ERROR_EXPONENT)
            if rejected:
                factor = min(1.0, factor)
            return True, t_new, h, h_abs * factor, nfev
        h_abs *= max(_MIN_FACTOR, _SAFETY * error_norm ** _ERROR_EXPONENT)
        rejected = True


@njit(cache=True)
def _divergence_root(y, y_new, h, t, g_old_phi, g_old_psi, limit, dw):
    """Where in the step |phi| or |psi| first reaches ``limit`` (fraction 0..1 of h), or 2.0
    if neither crosses (direction -1, from >= 0 to <= 0, as solve_ivp detects events)."""
    K, ybuf = dw[5], dw[4]
    root = 2.0
    if g_old_phi >= 0.0 and limit - abs(y_new[3]) <= 0.0:
        root = min(root, _event_root(y, K, h, t, 3, limit, ybuf))
    if g_old_psi >= 0.0 and limit - abs(y_new[4]) <= 0.0:
        root = min(root, _event_root(y, K, h, t, 4, limit, ybuf))
    return root


@njit(cache=True)
def _write_samples(y, h, t, t_end, t_samples, samples, n_written, dw):
    """Dense-output samples at the sample times in (t, t_end]; returns the new count."""
    K, ybuf = dw[5], dw[4]
    while n_written < t_samples.size and t_samples[n_written] <= t_end:
        _dense(y, K, h, (t_samples[n_written] - t) / h, ybuf)
        for i in range(y.size):
            samples[n_written, i] = ybuf[i]
        n_written += 1
    return n_written


@njit(cache=True)
def _integrate_one(p, ctl, b, x0, t_final, rtol, atol, limit, stop_on_divergence,
                   t_samples, samples, x_final, peaks):
    """One trajectory: scipy-RK45-equivalent steps; returns (t_end, diverged, t_div, nfev,
    n_samples_written, ok). ``peaks`` gets max |phi| and max |psi| over the accepted steps."""
    S = x0.size
    nj = p.n - 1
    dw = _dopri_workspace(p)
    ws, tau, th, thd, ybuf, K, y_new, _, f0, _, _ = dw
    y = x0.copy()
    if ctl.mode == 1:  # prescribed shape: the gait's shape at t = 0 (eq. 7)
        wave_shape(ctl, b, 0.0, nj, th, thd, tau)
        for k in range(nj):
            y[12 + k] = th[k]
            y[12 + nj + k] = thd[k]
    t = 0.0
    closed_loop_rhs(p, ctl, b, t, y, f0, ws, tau, ybuf, th, thd)
    h_abs = _initial_step(p, ctl, b, t, y, f0, t_final, rtol, atol, dw)
    nfev = 2

    # Sample at t = 0 (as solve_ivp's t_eval does).
    n_written = 0
    while n_written < t_samples.size and t_samples[n_written] <= t:
        for i in range(S):
            samples[n_written, i] = y[i]
        n_written += 1
    diverged = False
    t_div = -1.0
    g_old_phi = limit - abs(y[3])
    g_old_psi = limit - abs(y[4])
    peaks[0] = abs(y[3])
    peaks[1] = abs(y[4])
    if g_old_phi <= 0.0 or g_old_psi <= 0.0:
        # Already at or past the limit: it has reached it, at t = 0 (no crossing to find).
        diverged = True
        t_div = 0.0
        if stop_on_divergence:
            x_final[:] = y
            return 0.0, True, 0.0, nfev, n_written, True
    while t < t_final:
        ok, t_new, h, h_abs, used = _accepted_step(p, ctl, b, t, y, t_final, h_abs, rtol,
                                                   atol, dw)
        nfev += used
        if not ok or not np.all(np.isfinite(y_new)):
            x_final[:] = y
            return t, diverged, t_div, nfev, n_written, False
        root = _divergence_root(y, y_new, h, t, g_old_phi, g_old_psi, limit, dw)
        t_end = t_new
        if root <= 1.0:
            if not diverged:
                diverged = True
                t_div = t + root * h
            if stop_on_divergence:
                t_end = t + root * h
        n_written = _write_samples(y, h, t, t_end, t_samples, samples, n_written, dw)
        if diverged and stop_on_divergence:
            _dense(y, K, h, root, x_final)
            peaks[0] = max(peaks[0], abs(x_final[3]))
            peaks[1] = max(peaks[1], abs(x_final[4]))
            return t_end, True, t_div, nfev, n_written, True
        peaks[0] = max(peaks[0], abs(y_new[3]))
        peaks[1] = max(peaks[1], abs(y_new[4]))
        # Advance: the last stage is f at the new point (first-same-as-last).
        for i in range(S):
            y[i] = y_new[i]
            f0[i] = K[6, i]
        t = t_new
        g_old_phi = limit - abs(y[3])
        g_old_psi = limit - abs(y[4])
    x_final[:] = y
    return t, diverged, t_div, nfev, n_written, True


@njit(cache=True, parallel=True)
def integrate_batch(p, ctl, X0, t_final, rtol, atol, limit, stop_on_divergence, t_samples,
                     samples, x_final, t_end, diverged, t_div, nfev, n_written, ok, peaks):
    for b in prange(X0.shape[0]):
        te, dv, td, nf, nw, good = _integrate_one(p, ctl, b, X0[b], t_final, rtol, atol, limit,
                                                  stop_on_divergence, t_samples, samples[b],
                                                  x_final[b], peaks[b])
        t_end[b] = te
        diverged[b] = dv
        t_div[b] = td
        nfev[b] = nf
        n_written[b] = nw
        ok[b] = good
