"""The equations of motion of :class:`~.chain.ChainModel` in NumPy: the reference statement.

Dynamics: generalised speeds ``u = (v, omega, dtheta/dt)``; Newton-Euler summed over links
for the six whole-body equations and the moment about each joint axis for the shape
equations, assembled with Kane's method (paper: "identical to using Kane's method") for any n:

    M(theta) du/dt = f(phi, psi, v, omega, theta, dtheta/dt) + [0; 0; D tau]      (eq. 2)

with ``D = L^T`` mapping joint torques to the generalised forces of theta (``q = L theta``).
Equation (3) (Euler-angle rates) and ``dr/dt = C^T v`` complete it.

The readable statement and the tests' oracle (``backend="reference"``); the compiled one is
:mod:`.kernels.dynamics` (they agree to round-off, tested).
"""
from __future__ import annotations

import numpy as np

from .blade_elements import link_aerodynamics
from .frames import BODY_Z, body_from_inertial, cross, euler_rates, skew


def mass_matrix_and_drift(model, phi, psi, v, omega, theta, theta_dot, wind_body=None):
    """Mass matrix M (N x N) and drift f (N) of equation (2), torques excluded.

    ``wind_body``: the wind velocity in body components, C w(t), m/s (None: still air);
    the aerodynamics use the velocities relative to the air, the inertia terms the
    inertial ones."""
    n = model.n
    m = model.link_mass
    th, e, c, _, G = model.shape_geometry(theta)
    thd = np.concatenate(([0.0], theta_dot))
    W = model._W
    N = model.n_speeds

    # Partial velocities (Jacobians of link-centre velocity and link angular velocity).
    Jv = np.zeros((n, 3, N))
    Jv[:, :, 0:3] = np.eye(3)
    Jv[:, :, 3:6] = -skew(G)
    Jv[:, :, 6:] = W[:, None, :] * c[1:].T[None, :, :]
    Jw = np.zeros((n, 3, N))
    Jw[:, :, 3:6] = np.eye(3)
    Jw[np.arange(1, n), 2, 6 + np.arange(n - 1)] = 1.0

    Ie, Ic, Ib = model.link_inertia
    I_links = (Ie * e[:, :, None] * e[:, None, :] + Ic * c[:, :, None] * c[:, None, :])
    I_links[:, 2, 2] += Ib

    M = m * np.einsum("jai,jak->ik", Jv, Jv) + np.einsum("jai,jab,jbk->ik", Jw, I_links, Jw)

    # Velocities.
    Gdot = (W * theta_dot[None, :]) @ c[1:]          # body-frame rate of link centres
    vG = v[None, :] + cross(omega, G) + Gdot       # link-centre velocity (body comps)
    wj = omega[None, :] + thd[:, None] * BODY_Z[None, :]  # link angular velocities

    # Velocity-product (quadratic) parts of the accelerations.
    centripetal = -(W * (theta_dot ** 2)[None, :]) @ e[1:]
    acc_vp = cross(omega, Gdot) + centripetal + cross(omega, vG)
    alpha_vp = cross(omega[None, :], thd[:, None] * BODY_Z[None, :])
    Iw = np.einsum("jab,jb->ja", I_links, wj)
    gyro = cross(wj, Iw)

    # Gravity in body components: C @ (0, 0, -g).
    g = model.params.gravity
    cp = np.cos(psi)
    g_body = g * np.array([np.sin(psi), -np.sin(phi) * cp, -np.cos(phi) * cp])

    force = m * (g_body[None, :] - acc_vp)
    moment = -np.einsum("jab,jb->ja", I_links, alpha_vp) - gyro
    if model.aerodynamics:
        vG_air = vG if wind_body is None else vG - wind_body[None, :]
        F_aero, T_aero = link_aerodynamics(model, e, c, vG_air, wj)
        force = force + F_aero
        moment = moment + T_aero
    f = np.einsum("jai,ja->i", Jv, force) + np.einsum("jai,ja->i", Jw, moment)
    return M, f


def terms_at(model, x, t=0.0, wind=None):
    """M and f of equation (2) at state x, time t in ``wind`` (NumPy reference; None:
    still air)."""
    s = model.slices
    phi, psi, _ = x[s["euler"]]
    return mass_matrix_and_drift(model, phi, psi, x[s["velocity"]], x[s["omega"]],
                                 x[s["theta"]], x[s["theta_dot"]],
                                 model._wind_body(x, t, wind))


def body_accelerations(M, f, theta_ddot):
    """d(v, omega)/dt for a prescribed shape: M11 a = f1 - M12 theta_ddot (eq. 8/10)."""
    return np.linalg.solve(M[:6, :6], f[:6] - M[:6, 6:] @ theta_ddot)


def kinematic_rates(model, x):
    """dr/dt = C^T v (inertial, m/s) and equation (3), d(phi, psi, chi)/dt (rad/s)."""
    s = model.slices
    phi, psi, chi = x[s["euler"]]
    C = body_from_inertial(phi, psi, chi)
    return C.T @ x[s["velocity"]], euler_rates(phi, psi, x[s["omega"]])


def reference_derivatives(model, x, tau, t=0.0, wind=None):
    """dx/dt in torque mode, equations (2) and (3) (no checks; ``wind`` a Wind or None)."""
    s = model.slices
    M, f = terms_at(model, x, t, wind)
    f[6:] += model.torque_map @ tau
    udot = np.linalg.solve(M, f)
    dx = np.empty_like(x)
    dx[s["position"]], dx[s["euler"]] = kinematic_rates(model, x)
    dx[s["theta"]] = x[s["theta_dot"]]
    dx[6:12] = udot[:6]
    dx[s["theta_dot"]] = udot[6:]
    return dx


def reference_derivatives_prescribed(model, x, theta_ddot, t=0.0, wind=None):
    """dx/dt with the shape prescribed, equations (8) to (10) (no checks)."""
    s = model.slices
    M, f = terms_at(model, x, t, wind)
    body = body_accelerations(M, f, theta_ddot)
    dx = np.empty_like(x)
    dx[s["position"]], dx[s["euler"]] = kinematic_rates(model, x)
    dx[6:12] = body
    dx[s["theta"]] = x[s["theta_dot"]]
    dx[s["theta_dot"]] = theta_ddot
    return dx
