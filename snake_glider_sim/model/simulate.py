"""Integration of the n-chain over time (section 2.5): Dormand-Prince with a divergence event.

A trajectory is "diverged" when |phi| or |psi| of link 1 reaches 80 deg (section 3); the
integration stops there (at t = 0 for an initial state already at or past the limit, such as
phi_i = 90 deg on figure 4's grid). Tolerances: scipy's RK45 (Dormand-Prince 5(4)) with
rtol = 1e-6, atol = 1e-8 by default (the LQR closed loop's fastest poles are a few hundred
1/s with the default weights, so an explicit method is efficient).

Wind: every integrator here flies the model in ``model.wind`` (:mod:`.wind`), evaluated at
the integrator's time (which starts at 0, or ``t0`` for the fixed-step RK4);
:func:`simulate_batch` also takes one wind per trajectory (``winds=``). Controllers see the
state with the body velocity relative to the air, ``v - C w(t)`` (``feedback="air"``, the
default: an LQR about a fixed point, which is an equilibrium relative to the air, then does
not fight a steady wind) or the inertial one (``feedback="inertial"``); identical in still
air. The adaptive integrators do not stop at a gust's edges (the 1-cosine profile is
continuous with its slope, so the step control sees it coming); a gust much shorter than the
step size in calm flight (tens of ms) may be under-resolved.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .batch import compiled_control, simulate_batch
from .blas import one_blas_thread
from .errors import ModelInputError
from .limits import (DEFAULT_HORIZON_S, DIVERGENCE_ANGLE_DEG, check_feedback, check_law,
                     check_method, check_run, check_samples, sample_times)


@dataclass
class Trajectory:
    """Result of :func:`simulate`.

    Attributes
    ----------
    t : (k,) ndarray
        Sample times, s.
    x : (k, state_size) ndarray
        The states, one row per time (inertial velocity).
    tau : (k, n-1) ndarray
        Joint torques applied, N m (from the controller; zeros without one; for a gait, the
        torques that realise it).
    diverged : bool
        |phi| or |psi| reached the divergence angle.
    divergence_time : float or None
        When, s.
    message : str
        The integrator's.
    nfev : int
        Right-hand side evaluations.
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    diverged: bool
    divergence_time: float | None
    message: str
    nfev: int


def initial_state(model, fixed_point, phi_i_deg=0.0, psi_i_deg=0.0, velocity_deviation=0.02):
    """The paper's initial condition (figure 3: 30 deg, 40 deg and 2 %).

    Parameters
    ----------
    model : ChainModel
    fixed_point : FixedPoint
        The glide started from.
    phi_i_deg, psi_i_deg : float
        Initial roll and pitch of link 1, deg.
    velocity_deviation : float
        The fixed point's velocity scaled by (1 + this) (dimensionless).

    Returns
    -------
    ndarray, (state_size,)
        The initial state.

    Raises
    ------
    ModelInputError
        The state is not finite (e.g. a fixed point of another model).
    """
    x = np.array(fixed_point.state, dtype=float)
    s = model.slices
    x[s["euler"]][:2] = np.radians([phi_i_deg, psi_i_deg])
    x[s["velocity"]] *= 1.0 + velocity_deviation
    return model.check_state(x, "initial state")


#: Choices of :func:`simulate`'s ``integrator``.
INTEGRATORS = ("auto", "compiled", "scipy")


@one_blas_thread
def simulate(model, x0, t_final=DEFAULT_HORIZON_S, controller=None, gait=None, *,
             method="RK45", rtol=1e-6, atol=1e-8, max_step=np.inf, output_dt=0.01,
             divergence_deg=DIVERGENCE_ANGLE_DEG, stop_on_divergence=True, integrator="auto",
             feedback="air"):
    """Integrate the chain from ``x0`` for ``t_final`` seconds.

    Parameters
    ----------
    model : ChainModel
    x0 : (state_size,) array_like
        The initial state.
    t_final : float
        Horizon, s, at most :data:`~.limits.MAX_T_FINAL_S`.
    controller : callable, optional
        ``controller(t, x) -> tau`` (N m); None: zero torque.
    gait : callable, optional
        ``gait(t) -> (theta, theta_dot, theta_ddot)`` (rad, rad/s, rad/s^2): prescribed shape
        (equations 8 to 10). Exclusive with ``controller``.
    method, rtol, atol, max_step
        Passed to ``scipy.integrate.solve_ivp`` (max_step in s).
    output_dt : float
        Spacing of the returned samples (plus the final time), s.
    divergence_deg : float
        Event threshold on |phi| and |psi|, deg.
    stop_on_divergence : bool
        End the run at the event (else only record it).
    integrator : {"auto", "compiled", "scipy"}
        "compiled" runs scipy's RK45 algorithm in compiled code (:func:`simulate_batch` with
        one trajectory; for an LQRController, a TravellingWaveGait or no controller, with
        ``method="RK45"`` and no ``max_step``); "scipy" calls ``solve_ivp`` with the model's
        right-hand side; "auto" picks "compiled" where it applies and the model's backend is
        "fast".
    feedback : {"air", "inertial"}
        The state a controller is given: with the body velocity relative to the air
        (``model.air_relative_state``, default) or the inertial one. The trajectory's x is
        always inertial. The wind is ``model.wind``.

    Returns
    -------
    Trajectory

    Raises
    ------
    ModelInputError
        Both a controller and a gait, a law built for another n, a bad state, horizon,
        tolerance, method or choice, too many samples, or a failed integration.
    """
    if controller is not None and gait is not None:
        raise ModelInputError("simulate: give either a controller (torque mode) or a gait "
                              "(prescribed shape), not both")
    if not isinstance(integrator, str) or integrator not in INTEGRATORS:
        raise ModelInputError(f"integrator must be one of {INTEGRATORS}, got "
                              f"{integrator!r}"[:160])
    check_law(model, controller, gait, "simulate")
    check_run(t_final, output_dt, rtol, atol, divergence_deg)
    check_samples(t_final, output_dt, model.state_size)
    check_feedback(feedback)
    check_method(method, max_step)
    x0 = model.check_state(x0, "initial state").copy()
    s = model.slices
    wind = None if model.wind.is_still else model.wind
    compiled_ok = (method == "RK45" and not np.isfinite(max_step)
                   and compiled_control(model, controller, gait) is not None)
    if integrator == "compiled" and not compiled_ok:
        raise ModelInputError("simulate: the compiled integrator runs RK45 without max_step, "
                              "for an LQRController, a TravellingWaveGait or no controller")
    if integrator == "compiled" or (integrator == "auto" and compiled_ok
                                    and model.backend == "fast"):
        return _simulate_compiled(model, x0, t_final, controller, gait, rtol, atol, output_dt,
                                  divergence_deg, stop_on_divergence, feedback)
    if gait is not None:
        th, thd, _ = gait(0.0)
        x0[s["theta"]], x0[s["theta_dot"]] = th, thd

        def rhs(t, x):
            th, thd, thdd = gait(t)
            x = x.copy()
            x[s["theta"]], x[s["theta_dot"]] = th, thd
            return model._derivatives_prescribed(x, np.asarray(thdd, dtype=float), t, wind)
    elif controller is not None:
        seen = _controller_view(model, feedback)

        def rhs(t, x):
            return model._derivatives(x, model.check_torque(controller(t, seen(t, x))), t,
                                      wind)
    else:
        zero = np.zeros(model.n_joints)

        def rhs(t, x):
            return model._derivatives(x, zero, t, wind)

    limit = np.radians(divergence_deg)
    if stop_on_divergence and max(abs(x0[3]), abs(x0[4])) >= limit:
        # Starts at or past the limit: it has reached it at t = 0 (no crossing to find).
        return Trajectory(t=np.zeros(1), x=x0[None, :],
                          tau=_applied_torque(model, np.zeros(1), x0[None, :].copy(),
                                              controller, gait, feedback),
                          diverged=True, divergence_time=0.0,
                          message="The initial state is past the divergence limit.", nfev=0)

    def roll_event(t, x):
        return limit - abs(x[3])

    def pitch_event(t, x):
        return limit - abs(x[4])

    for ev in (roll_event, pitch_event):
        ev.terminal = stop_on_divergence
        ev.direction = -1

    t_eval = sample_times(t_final, output_dt)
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
    if sol.status == -1:
        raise ModelInputError(f"integration failed: {sol.message}")
    return Trajectory(t=t, x=x, tau=_applied_torque(model, t, x, controller, gait, feedback),
                      diverged=diverged, divergence_time=t_div, message=sol.message,
                      nfev=int(sol.nfev))


def _controller_view(model, feedback):
    """(t, x) -> the state a controller is given (see the module docstring)."""
    if feedback == "inertial" or model.wind.is_still:
        return lambda t, x: x
    return model.air_relative_state


def _applied_torque(model, t, x, controller, gait, feedback="air"):
    """Joint torques along a trajectory (for a gait: those that realise it; x is updated to
    the gait's exact shape)."""
    s = model.slices
    if gait is not None:
        tau = np.empty((t.size, model.n_joints))
        for i, ti in enumerate(t):
            th, thd, thdd = gait(ti)
            x[i, s["theta"]], x[i, s["theta_dot"]] = th, thd
            tau[i] = model.prescribed_torque(x[i], thdd, t=ti)
        return tau
    if controller is not None:
        seen = _controller_view(model, feedback)
        return np.array([controller(ti, seen(ti, xi)) for ti, xi in zip(t, x)])
    return np.zeros((t.size, model.n_joints))


def _simulate_compiled(model, x0, t_final, controller, gait, rtol, atol, output_dt,
                       divergence_deg, stop_on_divergence, feedback="air"):
    r = simulate_batch(model, x0[None, :], t_final, controller, gait, rtol=rtol, atol=atol,
                       output_dt=output_dt, divergence_deg=divergence_deg,
                       stop_on_divergence=stop_on_divergence, feedback=feedback)
    keep = np.isfinite(r.x[0, :, 0])
    t, x = r.t[keep], r.x[0, keep]
    diverged = bool(r.diverged[0])
    t_div = float(r.divergence_time[0]) if diverged else None
    if diverged and stop_on_divergence and (t.size == 0 or t[-1] < t_div):
        t = np.append(t, t_div)
        x = np.vstack([x, r.x_final[0]])
    message = ("A termination event occurred." if diverged and stop_on_divergence
               else "The solver successfully reached the end of the integration interval.")
    return Trajectory(t=t, x=x, tau=_applied_torque(model, t, x, controller, gait, feedback),
                      diverged=diverged, divergence_time=t_div, message=message,
                      nfev=int(r.nfev[0]))


#: Choices of the "forward" direction of figure 8D's initial velocity (docs/MODEL_NOTES.md).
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


def rk4_step(model, x, dt, tau=None, shape=None, t0=0.0):
    """One classical Runge-Kutta step of length ``dt`` (s) from time ``t0`` (s), for
    fixed-rate simulators.

    Torque mode: ``tau`` (held constant over the step, zero-order hold). Prescribed-shape
    mode: ``shape = (theta, theta_dot, theta_ddot)`` at the start of the step, held as a
    constant shape acceleration over the step (the shape entries of the result follow it).
    The wind (``model.wind``) is not held: it is evaluated at the stage times t0, t0 + dt/2,
    t0 + dt. Returns the new state; raises ModelInputError on bad input.
    """
    x = model.check_state(x)
    t0 = model._check_time(t0)
    wind = None if model.wind.is_still else model.wind
    half = 0.5 * dt
    times = (t0, t0 + half, t0 + half, t0 + dt)
    if shape is None:
        tau = model.check_torque(tau)

        def f(y, t):
            return model._derivatives(y, tau, t, wind)
    else:
        th, thd, thdd = (model._check_shape_vector(v, name) for v, name in
                         zip(shape, ("theta", "theta_dot", "theta_ddot")))
        x = x.copy()
        s = model.slices
        x[s["theta"]], x[s["theta_dot"]] = th, thd

        def f(y, t):
            return model._derivatives_prescribed(y, thdd, t, wind)
    k1 = f(x, times[0])
    k2 = f(x + 0.5 * dt * k1, times[1])
    k3 = f(x + 0.5 * dt * k2, times[2])
    k4 = f(x + dt * k3, times[3])
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_period(model, x, dt, n_sub, tau=None, shape=None, t0=0.0):
    """``n_sub`` steps of :func:`rk4_step` (each ``dt`` s, the input held), in one compiled
    call for the "fast" backend: what a fixed-rate simulator does per publish period.
    Step k starts at time ``t0 + k dt`` (s); the wind is ``model.wind`` at the stage times.

    Torque mode: ``tau`` (N m). Prescribed-shape mode: ``shape = (theta, theta_dot,
    theta_ddot)`` at the start of the period, the shape acceleration held. Returns
    ``(state, steps done)``: fewer than ``n_sub`` when a step gave a non-finite state (the
    state returned is then the last finite one). No input checks beyond rk4_step's on the
    reference backend: the caller (the simulator) has checked them.
    """
    if model.backend != "fast":
        for k in range(n_sub):
            y = rk4_step(model, x, dt, tau=tau, shape=shape, t0=t0 + k * dt)
            if not np.all(np.isfinite(y)):
                return x, k
            x = y
            if shape is not None:
                s = model.slices
                shape = (x[s["theta"]], x[s["theta_dot"]], shape[2])
        return x, n_sub
    from .kernels import rk4_period_prescribed, rk4_period_torque

    f64 = np.ascontiguousarray
    wind = model._wind_array(model.wind)
    if shape is None:
        return rk4_period_torque(model._plant, f64(x, dtype=np.float64),
                                 f64(tau, dtype=np.float64), float(dt), int(n_sub), float(t0),
                                 wind)
    th, thd, thdd = (f64(v, dtype=np.float64) for v in shape)
    return rk4_period_prescribed(model._plant, f64(x, dtype=np.float64), th, thd, thdd,
                                 float(dt), int(n_sub), float(t0), wind)
