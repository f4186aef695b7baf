"""The right-hand side of :class:`ChainModel` for a batch of states.

:func:`batch_derivatives` validates once at the boundary and evaluates with the model's
backend: the compiled kernel (:mod:`.fast`) or, for ``backend="reference"``, :func:`_rhs`,
the NumPy reference vectorised over a leading batch axis (same equations and numbers as
:meth:`ChainModel.derivatives` to round-off; the tests compare them).
"""
from __future__ import annotations

import numpy as np

from .chain import _Z, _cross, _skew_batch, blade_element_forces
from .errors import ModelInputError


def _rhs(model, X, T):
    """dX/dt for states X (B, S) and joint torques T (B, n-1); no checks."""
    n, nj, B = model.n, model.n_joints, X.shape[0]
    m, l = model.link_mass, model.link_length
    W = model._W
    phi, psi, chi = X[:, 3], X[:, 4], X[:, 5]
    v, omega = X[:, 6:9], X[:, 9:12]
    theta, theta_dot = X[:, 12:12 + nj], X[:, 12 + nj:12 + 2 * nj]

    th = np.concatenate([np.zeros((B, 1)), theta], axis=1)            # (B, n)
    ct, st = np.cos(th), np.sin(th)
    zeros = np.zeros_like(th)
    e = np.stack([ct, st, zeros], axis=-1)                            # (B, n, 3)
    c = np.stack([-st, ct, zeros], axis=-1)
    joints = np.zeros((B, n + 1, 3))
    joints[:, 1:] = -l * np.cumsum(e, axis=1)
    G = joints[:, :-1] - 0.5 * l * e
    thd = np.concatenate([np.zeros((B, 1)), theta_dot], axis=1)

    N = model.n_speeds
    Jv = np.zeros((B, n, 3, N))
    Jv[:, :, :, 0:3] = np.eye(3)
    Jv[:, :, :, 3:6] = -_skew_batch(G)
    Jv[:, :, :, 6:] = W[None, :, None, :] * np.swapaxes(c[:, 1:], 1, 2)[:, None, :, :]
    Ie, Ic, Ib = model.link_inertia
    I_links = Ie * e[..., :, None] * e[..., None, :] + Ic * c[..., :, None] * c[..., None, :]
    I_links[..., 2, 2] += Ib
    # Jw has identity on omega and a single 1 (z row) per link on its shape rate: write
    # Jw^T I Jw out by blocks instead of multiplying zeros.
    M = m * np.einsum("bjai,bjak->bik", Jv, Jv)
    I_sum = I_links.sum(axis=1)
    M[:, 3:6, 3:6] += I_sum
    Iz = I_links[:, 1:, :, 2]                                          # (B, n-1, 3)
    M[:, 3:6, 6:] += np.swapaxes(Iz, 1, 2)
    M[:, 6:, 3:6] += Iz
    idx = np.arange(nj)
    M[:, 6 + idx, 6 + idx] += I_links[:, 1:, 2, 2]

    Gdot = np.einsum("jk,bk,bka->bja", W, theta_dot, c[:, 1:])
    vG = v[:, None, :] + _cross(omega[:, None, :], G) + Gdot
    wj = omega[:, None, :] + thd[:, :, None] * _Z
    centripetal = -np.einsum("jk,bk,bka->bja", W, theta_dot ** 2, e[:, 1:])
    acc_vp = _cross(omega[:, None, :], Gdot) + centripetal + _cross(omega[:, None, :], vG)
    alpha_vp = _cross(omega[:, None, :], thd[:, :, None] * _Z)
    Iw = np.einsum("zjac,zjc->zja", I_links, wj)
    gyro = _cross(wj, Iw)
    g = model.params.gravity
    cp = np.cos(psi)
    g_body = g * np.stack([np.sin(psi), -np.sin(phi) * cp, -np.cos(phi) * cp], axis=-1)
    force = m * (g_body[:, None, :] - acc_vp)
    moment = -np.einsum("zjac,zjc->zja", I_links, alpha_vp) - gyro
    if model.aerodynamics:
        p = model.params
        eta = model.strip_offsets
        U = vG[:, :, None, :] + eta[None, None, :, None] * _cross(wj, e)[:, :, None, :]
        u_c = np.einsum("bjka,bja->bjk", U, c)
        u_b = U[..., 2]
        F_c, F_b = blade_element_forces(p, model.strip_width, u_c, u_b)
        F = F_c[..., None] * c[:, :, None, :]
        F[..., 2] += F_b
        force = force + F.sum(axis=2)
        moment = moment + _cross(e, np.einsum("k,bjka->bja", eta, F))
    f = np.einsum("bjai,bja->bi", Jv, force)
    f[:, 3:6] += moment.sum(axis=1)
    f[:, 6:] += moment[:, 1:, 2]
    f[:, 6:] += T @ model.torque_map.T
    udot = np.linalg.solve(M, f[..., None])[..., 0]

    dX = np.empty_like(X)
    cf, sf = np.cos(phi), np.sin(phi)
    cc, sc = np.cos(chi), np.sin(chi)
    sp = np.sin(psi)
    # dr/dt = C^T v with C = Rx(phi) Ry(psi) Rz(chi) (rows of C^T = columns of C).
    C = np.stack([
        np.stack([cp * cc, cp * sc, -sp], axis=-1),
        np.stack([sf * sp * cc - cf * sc, sf * sp * sc + cf * cc, sf * cp], axis=-1),
        np.stack([cf * sp * cc + sf * sc, cf * sp * sc - sf * cc, cf * cp], axis=-1),
    ], axis=1)                                                         # (B, 3, 3)
    dX[:, 0:3] = np.einsum("bij,bi->bj", C, v)
    pq, qq, rq = omega[:, 0], omega[:, 1], omega[:, 2]
    qr = qq * sf + rq * cf
    dX[:, 3] = pq + qr * np.tan(psi)                                   # eq. (3)
    dX[:, 4] = qq * cf - rq * sf
    dX[:, 5] = qr / cp
    dX[:, 6:12] = udot[:, :6]
    dX[:, 12:12 + nj] = theta_dot
    dX[:, 12 + nj:] = udot[:, 6:]
    return dX


def batch_derivatives(model, X, T=None):
    """dX/dt for a batch of states X (B, state_size) and torques T (B, n-1) (None: zero)."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != model.state_size:
        raise ModelInputError(f"batch of states must have shape (B, {model.state_size}), "
                              f"got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ModelInputError("batch of states contains NaN or infinite values")
    if T is None:
        T = np.zeros((X.shape[0], model.n_joints))
    T = np.asarray(T, dtype=float)
    if T.shape != (X.shape[0], model.n_joints):
        raise ModelInputError(f"batch of torques must have shape ({X.shape[0]}, "
                              f"{model.n_joints}), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ModelInputError("batch of torques contains NaN or infinite values")
    if model.backend == "fast":
        from .fast import rhs_torque_batch

        return rhs_torque_batch(model._plant, np.ascontiguousarray(X),
                                np.ascontiguousarray(T))
    return _rhs(model, X, T)
