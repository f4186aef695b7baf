"""Linearisation of the n-chain about a fixed point (section 2.5), for the LQR of :mod:`.lqr`.

The reduced state drops the head position and chi (they appear in no equation of motion,
section 2.3): ``x_r = (phi, psi, v, omega, theta, dtheta/dt)``, of size ``8 + 2 (n - 1)``.
A and B come from a fourth-order central-difference stencil of the full right-hand side (the
tests compare them with plain central differences and with the nonlinear response);
:func:`state_space` gives them as a python-control system.
"""
from __future__ import annotations

import numpy as np

from .blas import one_blas_thread
from .limits import check_fixed_point, check_model


def reduced_state_names(model):
    """Names of the reduced state entries, in order (rad, m/s, rad/s, rad, rad/s)."""
    names = ["phi", "psi", "v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z"]
    names += [f"theta_{j}" for j in range(2, model.n + 1)]
    names += [f"theta_dot_{j}" for j in range(2, model.n + 1)]
    return names


@one_blas_thread
def linearize(model, fixed_point, rel_step=1e-6):
    """A, B of the reduced state about a fixed point (fourth-order central differences).

    Parameters
    ----------
    model : ChainModel
    fixed_point : FixedPoint
        The equilibrium (still air).
    rel_step : float
        Step of the differences relative to max(|x_e|, 1) for the state (1e-2 N m for the
        torques).

    Returns
    -------
    A : (nr, nr) ndarray
        d(dx_r/dt)/dx_r, 1/s (reduced state of :func:`reduced_state_names`).
    B : (nr, n-1) ndarray
        d(dx_r/dt)/dtau, per N m.
    """
    x_e = np.asarray(fixed_point.state, dtype=float)
    tau_e = np.asarray(fixed_point.torque, dtype=float)
    idx = model.reduced_indices

    def rhs_x(dxr):
        x = x_e.copy()
        x[idx] += dxr
        return model._derivatives(x, tau_e)[idx]

    def rhs_u(du):
        return model._derivatives(x_e, tau_e + du)[idx]

    def jac(fun, n_in, scale):
        J = np.empty((idx.size, n_in))
        for k in range(n_in):
            h = rel_step * scale[k]
            d = np.zeros(n_in)
            d[k] = h
            J[:, k] = (-fun(2 * d) + 8 * fun(d) - 8 * fun(-d) + fun(-2 * d)) / (12 * h)
        return J

    xscale = np.maximum(np.abs(x_e[idx]), 1.0)
    uscale = np.full(model.n_joints, 1e-2)
    return jac(rhs_x, idx.size, xscale), jac(rhs_u, model.n_joints, uscale)


def state_space(model, fixed_point=None):
    """The linearisation as a python-control system, for analysis with the field's tools
    (``control.lqr``, ``control.step_response``, ``control.poles``, ...).

    Parameters
    ----------
    model : ChainModel
    fixed_point : FixedPoint, optional
        The equilibrium linearised about (default ``model.fixed_point()``).

    Returns
    -------
    control.StateSpace
        ``dx_r/dt = A x_r + B u`` with A, B of :func:`linearize` (reduced state x_r, in the
        units of :func:`reduced_state_names`: rad, m/s, rad/s; inputs the joint torque
        deviations tau_2..tau_n from the fixed point's, N m), the whole reduced state as
        output (C = I, D = 0); states, inputs and outputs named.

    Raises
    ------
    ModelInputError
        ``model`` is not a ChainModel or ``fixed_point`` not one of its fixed points.
    """
    import control  # (here, not at the top: the nodes and the studies never need it)

    check_model(model)
    if fixed_point is None:
        fixed_point = model.fixed_point()
    check_fixed_point(model, fixed_point)
    A, B = linearize(model, fixed_point)
    names = reduced_state_names(model)
    return control.ss(A, B, np.eye(A.shape[0]), np.zeros(B.shape), states=names,
                      inputs=[f"tau_{j}" for j in range(2, model.n + 1)], outputs=names,
                      name=f"n_chain_{model.n}_linearised")
