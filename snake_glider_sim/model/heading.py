"""Heading of the glider (issue 13; beyond the paper): its definition and its measures.

Heading (the one definition used everywhere in the library, the analysis tool and the nodes)
-----------------------------------------------------------------------------------------
``heading = atan2(V_Y, V_X)`` with ``V`` the inertial velocity of the centre of mass (the
direction of the horizontal CoM velocity: where the glider is going, the course over the
ground in still air), rad, counter-clockwise seen from above (Z up, chain.py's frames). At a
fixed point the shape is frozen and the glide straight, so ``heading = chi + offset`` with a
constant ``offset`` (:func:`heading_offset`); the mean yaw rate of a periodic motion (the
slope of the unwrapped heading) equals the mean rate of chi. Torque undulation makes the
heading ripple by a few degrees within a cycle; the measures below (:func:`mean_yaw_rate`)
fit a line through it.

Contents
--------
com_velocity(model, X), heading(model, X)
    Vectorised over any leading axes of a stack of states.
heading_offset(model, fixed_point), wrap_angle(a)
    heading - chi along a fixed point's glide; angles wrapped to [-pi, pi).
mean_yaw_rate(t, heading_rad, fit_from_s)
    Slope of a least-squares line through the unwrapped heading, rad/s.
mirror_state(model, x), mirror_fixed_point(model, fixed_point)
    The left-right mirror image (the glide of the other chirality).

The heading laws are :mod:`.heading_controller`, the turn inputs they use
:mod:`.turn_calibration`, and :func:`~.zoh.simulate_zoh` flies a law at the control rate.
"""
from __future__ import annotations

import numpy as np

from .blas import one_blas_thread
from .errors import ModelInputError
from .frames import body_from_inertial


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi) (rad)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def _states(model, X):
    try:
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError):
        raise ModelInputError("states must be numeric") from None
    if X.ndim == 0 or X.shape[-1] != model.state_size:
        raise ModelInputError(f"states must have last dimension {model.state_size} for "
                              f"n_links={model.n}, got shape {X.shape}")
    return X


# ---------------------------------------------------------------------------- heading
def com_velocity(model, X):
    """Inertial centre-of-mass velocity (m/s), shape ``X.shape[:-1] + (3,)``.

    The same quantity as ``model.telemetry(x).com_velocity`` (tested equal), vectorised:
    ``v_G,j = v + omega x G_j + dG_j/dt`` per link centre G_j (body frame, equal links), mean
    over the links, rotated to the inertial frame with C^T
    (:func:`~.frames.body_from_inertial`).
    """
    X = _states(model, X)
    nj, ell = model.n_joints, model.link_length
    lead = X.shape[:-1] + (1,)
    th = np.concatenate([np.zeros(lead), X[..., 12:12 + nj]], axis=-1)
    thd = np.concatenate([np.zeros(lead), X[..., 12 + nj:12 + 2 * nj]], axis=-1)
    ex, ey = np.cos(th), np.sin(th)
    cx, cy = -ey, ex          # chord direction c_j = z x e_j; de_j/dt = thd_j c_j

    def before(a):            # sum over the links ahead of j (exclusive prefix sum)
        return np.cumsum(a, axis=-1) - a

    # Link j runs from joint j along -e_j: G_j = -l sum_{i<j} e_i - l/2 e_j.
    gx = -ell * before(ex) - 0.5 * ell * ex
    gy = -ell * before(ey) - 0.5 * ell * ey
    gdx = -ell * before(thd * cx) - 0.5 * ell * thd * cx
    gdy = -ell * before(thd * cy) - 0.5 * ell * thd * cy
    wx, wy, wz = X[..., 9:10], X[..., 10:11], X[..., 11:12]
    vb = (X[..., 6] + (-wz * gy + gdx).mean(-1),
          X[..., 7] + (wz * gx + gdy).mean(-1),
          X[..., 8] + (wx * gy - wy * gx).mean(-1))
    C = body_from_inertial(X[..., 3], X[..., 4], X[..., 5])    # C[i][j] of every state
    return np.stack([C[0][i] * vb[0] + C[1][i] * vb[1] + C[2][i] * vb[2] for i in range(3)],
                    axis=-1)


def heading(model, X):
    """Heading (rad, in [-pi, pi]): direction of the horizontal CoM velocity, atan2(V_Y, V_X).

    ``X`` is one state or a stack of states (any leading axes).
    """
    V = com_velocity(model, X)
    return np.arctan2(V[..., 1], V[..., 0])


def heading_offset(model, fixed_point):
    """heading - chi at a fixed point (rad): constant along its straight glide, any chi."""
    x = np.asarray(fixed_point.state, dtype=float)
    return float(wrap_angle(heading(model, x) - x[5]))


@one_blas_thread
def mean_yaw_rate(t, heading_rad, fit_from_s, frequency_hz=None, harmonics=3):
    """Mean yaw rate (rad/s): slope of the least-squares line through the unwrapped heading
    over ``t >= fit_from_s`` (after the transient).

    With ``frequency_hz`` (of the undulation) the fit also has sines and cosines of the first
    ``harmonics`` multiples of it, so that the ripple within a cycle does not bias the slope
    (a plain line through a few cycles of a large ripple is off by up to a few tenths of a
    deg/s). ``heading_rad`` may have leading axes (one row per trajectory, the last axis along
    ``t``; then ``frequency_hz`` is a number or one per row); rows with a NaN in the window give
    NaN.
    """
    t = np.asarray(t, dtype=float)
    h = np.asarray(heading_rad, dtype=float)
    sel = t >= fit_from_s
    if sel.sum() < 3 + 2 * harmonics:
        raise ModelInputError(f"mean_yaw_rate: too few samples at t >= {fit_from_s} s")
    ts = t[sel] - t[sel].mean()
    hs = h[..., sel]
    lead = hs.shape[:-1]
    hs = hs.reshape(-1, ts.size)
    bad = ~np.all(np.isfinite(hs), axis=-1)
    hs = np.unwrap(np.where(np.isfinite(hs), hs, 0.0), axis=-1)
    if frequency_hz is None:
        slope = (hs * ts).sum(-1) / (ts * ts).sum()
    else:
        f = np.broadcast_to(np.asarray(frequency_hz, dtype=float).ravel()
                            if np.ndim(frequency_hz) else float(frequency_hz), (hs.shape[0],))
        slope = np.empty(hs.shape[0])
        for b in range(hs.shape[0]):
            cols = [np.ones_like(ts), ts]
            for k in range(1, harmonics + 1):
                if f[b] > 0:
                    w = 2 * np.pi * k * f[b]
                    cols += [np.sin(w * t[sel]), np.cos(w * t[sel])]
            coef = np.linalg.lstsq(np.column_stack(cols), hs[b], rcond=None)[0]
            slope[b] = coef[1]
    return np.where(bad, np.nan, slope).reshape(lead)


def mirror_state(model, x):
    """The left-right mirror image of a state (reflection Y -> -Y, body y -> -y): position
    (X, -Y, Z), Euler angles (-phi, psi, -chi), v (v_x, -v_y, v_z), omega (-p, q, -r), shape
    -theta, -dtheta/dt. With the joint torques negated the equations of motion map onto
    themselves (tested), so a glide and its mirror image turn opposite ways."""
    x = _states(model, x)
    sign = np.ones(model.state_size)
    sign[[1, 3, 5, 7, 9, 11]] = -1.0
    sign[12:] = -1.0
    return x * sign


def mirror_fixed_point(model, fixed_point):
    """The mirror-image fixed point (:func:`mirror_state`; torques negated): the same glide
    reflected left to right (fixed_point.py lists only the members with v_y > 0)."""
    from .fixed_point import FixedPoint

    return FixedPoint(state=mirror_state(model, fixed_point.state),
                      torque=-np.asarray(fixed_point.torque, dtype=float),
                      angle_of_attack_deg=np.array(fixed_point.angle_of_attack_deg),
                      sweep_deg=-np.asarray(fixed_point.sweep_deg, dtype=float),
                      residual=fixed_point.residual, family=None)
