"""Integration of the n-chain over time (section 2.5): Dormand-Prince with a divergence event.

A trajectory is "diverged" when |phi| or |psi| of link 1 reaches 80 deg (section 3); the
integration stops there. Tolerances: scipy's RK45 (Dormand-Prince 5(4)) with rtol = 1e-6,
atol = 1e-8 by default (the LQR closed loop's fastest poles are a few hundred 1/s with the
default weights, so an explicit method is efficient).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .errors import ModelInputError

#: Stability criterion of the paper: diverged if |phi| or |psi| reaches this (deg).
DIVERGENCE_ANGLE_DEG = 80.0
#: Default horizon of the paper's simulations, s.
DEFAULT_HORIZON_S = 15.0


@dataclass
class Trajectory:
    """Result of :func:`simulate`.

    Attributes
    ----------
    t : (k,) s.  x : (k, state_size) one row per time.  tau : (k, n-1) joint torques applied
    (from the controller; zeros without one; for a gait, the torques that realise it).
    diverged : bool.  divergence_time : float or None, s.  message : str.  nfev : int.
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    diverged: bool
    divergence_time: float | None
    message: str
    nfev: int


def initial_state(model, fixed_point, phi_i_deg=0.0, psi_i_deg=0.0, velocity_deviation=0.02):
    """The paper's initial condition: the fixed point with phi = phi_i, psi = psi_i and the
    velocity scaled by (1 + velocity_deviation) (figure 3: 30 deg, 40 deg and 2%)."""
    x = np.array(fixed_point.state, dtype=float)
    s = model.slices
    x[s["euler"]][:2] = np.radians([phi_i_deg, psi_i_deg])
    x[s["velocity"]] *= 1.0 + velocity_deviation
    return model.check_state(x, "initial state")


def simulate(model, x0, t_final=DEFAULT_HORIZON_S, controller=None, gait=None, *,
             method="RK45", rtol=1e-6, atol=1e-8, max_step=np.inf, output_dt=0.01,
             divergence_deg=DIVERGENCE_ANGLE_DEG, stop_on_divergence=True):
    """Integrate the chain from ``x0`` for ``t_final`` seconds.

    Parameters
    ----------
    model : ChainModel
    x0 : array_like, the initial state.
    controller : callable ``controller(t, x) -> tau`` (N m), optional. None: zero torque.
    gait : callable ``gait(t) -> (theta, theta_dot, theta_ddot)``, optional: prescribed shape
        (equations 8 to 10). Exclusive with ``controller``.
    method, rtol, atol, max_step : passed to ``scipy.integrate.solve_ivp``.
    output_dt : float, s. Spacing of the returned samples (plus the final time).
    divergence_deg : float. Event threshold on |phi| and |psi|.
    """
    if controller is not None and gait is not None:
        raise ModelInputError("simulate: give either a controller (torque mode) or a gait "
                              "(prescribed shape), not both")
    if not np.isfinite(t_final) or t_final <= 0:
        raise ModelInputError(f"t_final must be a positive number of seconds, got {t_final}")
    if not np.isfinite(output_dt) or output_dt <= 0:
        raise ModelInputError(f"output_dt must be positive, got {output_dt}")
    x0 = model.check_state(x0, "initial state").copy()
    s = model.slices
    if gait is not None:
        th, thd, _ = gait(0.0)
        x0[s["theta"]], x0[s["theta_dot"]] = th, thd

        def rhs(t, x):
            th, thd, thdd = gait(t)
            x = x.copy()
            x[s["theta"]], x[s["theta_dot"]] = th, thd
            return model._derivatives_prescribed(x, np.asarray(thdd, dtype=float))
    elif controller is not None:
        def rhs(t, x):
            return model._derivatives(x, model.check_torque(controller(t, x)))
    else:
        zero = np.zeros(model.n_joints)

        def rhs(t, x):
            return model._derivatives(x, zero)

    limit = np.radians(divergence_deg)

    def roll_event(t, x):
        return limit - abs(x[3])

    def pitch_event(t, x):
        return limit - abs(x[4])

    for ev in (roll_event, pitch_event):
        ev.terminal = stop_on_divergence
        ev.direction = -1

    t_eval = np.arange(0.0, t_final, output_dt)
    t_eval = np.append(t_eval, t_final) if t_eval[-1] < t_final else t_eval
    sol = solve_ivp(rhs, (0.0, t_final), x0, method=method, rtol=rtol, atol=atol,
                    max_step=max_step, t_eval=t_eval, events=(roll_event, pitch_event),
                    dense_output=False)
    t, x = sol.t, sol.y.T
    hits = [te[0] for te in sol.t_events if te.size]
    diverged = bool(hits)
    t_div = float(min(hits)) if diverged else None
    if diverged and stop_on_divergence:
        # End the record at the event, where the chain toppled.
        k = int(np.argmin([te[0] if te.size else np.inf for te in sol.t_events]))
        t = np.append(t, t_div)
        x = np.vstack([x, sol.y_events[k][0]])
    if gait is not None:
        tau = np.empty((t.size, model.n_joints))
        for i, ti in enumerate(t):
            th, thd, thdd = gait(ti)
            x[i, s["theta"]], x[i, s["theta_dot"]] = th, thd
            tau[i] = model.prescribed_torque(x[i], thdd)
    elif controller is not None:
        tau = np.array([controller(ti, xi) for ti, xi in zip(t, x)])
    else:
        tau = np.zeros((t.size, model.n_joints))
    if sol.status == -1:
        raise ModelInputError(f"integration failed: {sol.message}")
    return Trajectory(t=t, x=x, tau=tau, diverged=diverged, divergence_time=t_div,
                      message=sol.message, nfev=int(sol.nfev))


#: Choices of the "forward" direction of figure 8D's initial velocity (MODEL_NOTES.md).
FORWARD_DIRECTIONS = ("principal_axis", "link1", "head_tail_chord")


def passive_initial_state(model, gait, forward_speed=8.0, sinking_speed=3.0,
                          forward="principal_axis"):
    """Figure 8D's start: upright (phi = psi = chi = 0, omega = 0), the gait's shape at t = 0,
    and a centre-of-mass velocity of ``forward_speed`` forward and ``sinking_speed`` down (m/s).

    ``forward`` picks the in-plane direction called forward, which the paper leaves open:
    'principal_axis' (long principal axis of the initial shape, oriented head-wards; matches
    the paper's first 5 s best), 'link1' (the body x axis) or 'head_tail_chord' (from the
    tail end to the head).
    """
    if forward not in FORWARD_DIRECTIONS:
        raise ModelInputError(f"forward must be one of {FORWARD_DIRECTIONS}, got {forward!r}")
    for name, value in (("forward_speed", forward_speed), ("sinking_speed", sinking_speed)):
        if not np.isfinite(value):
            raise ModelInputError(f"{name} must be finite, got {value}")
    theta, theta_dot, _ = gait(0.0)
    theta = model._check_shape_vector(theta, "gait theta")
    theta_dot = model._check_shape_vector(theta_dot, "gait theta_dot")
    _, e, c, joints, G = model.shape_geometry(theta)
    head_tail = -joints[-1] / np.linalg.norm(joints[-1])
    if forward == "link1":
        f = np.array([1.0, 0.0, 0.0])
    elif forward == "head_tail_chord":
        f = head_tail
    else:
        d = G[:, :2] - G[:, :2].mean(axis=0)
        w, vecs = np.linalg.eigh(d.T @ d)
        f = np.array([vecs[0, -1], vecs[1, -1], 0.0])
        if f @ head_tail < 0:
            f = -f
    v_com = forward_speed * f + np.array([0.0, 0.0, -sinking_speed])
    # Head velocity so that the CoM moves at v_com while the shape changes (omega = 0).
    Gdot = (model._W * theta_dot[None, :]) @ c[1:]
    v_head = v_com - Gdot.mean(axis=0)
    return model.make_state(velocity=v_head, theta=theta, theta_dot=theta_dot)


def rk4_step(model, x, dt, tau=None, shape=None):
    """One classical Runge-Kutta step of length ``dt`` (s), for fixed-rate simulators.

    Torque mode: ``tau`` (held constant over the step, zero-order hold). Prescribed-shape
    mode: ``shape = (theta, theta_dot, theta_ddot)`` at the start of the step, held as a
    constant shape acceleration over the step (the shape entries of the result follow it).
    Returns the new state; raises ModelInputError on bad input.
    """
    x = model.check_state(x)
    if shape is None:
        tau = model.check_torque(tau)

        def f(y):
            return model._derivatives(y, tau)
    else:
        th, thd, thdd = (model._check_shape_vector(v, name) for v, name in
                         zip(shape, ("theta", "theta_dot", "theta_ddot")))
        x = x.copy()
        s = model.slices
        x[s["theta"]], x[s["theta_dot"]] = th, thd

        def f(y):
            return model._derivatives_prescribed(y, thdd)
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
