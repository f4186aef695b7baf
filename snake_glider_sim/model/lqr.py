"""Linearisation about a fixed point, LQR (equation 5) and torque undulation (equation 6).

The reduced state of the linearisation drops the head position and chi (they appear in no
equation of motion, section 2.3): ``x_r = (phi, psi, v, omega, theta, dtheta/dt)``, of size
``8 + 2 (n - 1)``. A and B come from a fourth-order central-difference stencil of the full
right-hand side (the tests compare them with plain central differences and with the
nonlinear response).

Default weights (the paper gives none): Bryson's rule, ``Q = diag(1 / x_max^2)``,
``R = diag(1 / tau_max^2)``, with the expected deviations in :data:`BRYSON_MAX_DEVIATION`
and ``tau_max`` :data:`BRYSON_MAX_TORQUE`. ``Q = R = I`` puts closed-loop poles near
-1e4 1/s (docs/MODEL_NOTES.md); these keep the fastest pole of the n = 3 and n = 4 loops within a
few hundred 1/s, so an explicit Dormand-Prince integrator handles the closed loop.
"""
from __future__ import annotations

import numpy as np

from .blas import one_blas_thread
from .errors import ModelInputError, check_number
from .fixed_point import dominant_pole, family_member, non_folding_patterns
from .limits import check_model

#: Bryson's rule: expected deviation of each reduced-state group (rad, m/s, rad/s).
BRYSON_MAX_DEVIATION = {
    "euler": np.radians(30.0),      # phi, psi
    "velocity": 1.0,                # head velocity components, m/s
    "omega": 2.0,                   # body rates, rad/s
    "theta": np.radians(30.0),      # shape angles
    "theta_dot": 5.0,               # shape rates, rad/s
}
#: Bryson's rule: acceptable joint torque, N m.
BRYSON_MAX_TORQUE = 0.0005
#: Default frequency of torque undulation, Hz (section 2.5: 1.4 Hz unless stated).
DEFAULT_UNDULATION_FREQUENCY_HZ = 1.4
#: Control effort (RMS joint-torque amplitude, equation A.3) of a normalised torque-undulation
#: amplitude of 1, N m. The paper does not print its maximum amplitude; this one is chosen so
#: that full amplitude is of the order of the LQR torques at phi_i = 30, psi_i = 40 deg.
DEFAULT_MAX_UNDULATION_EFFORT = 0.0005
#: Largest normalised torque-undulation amplitude (1 gives ``max_effort``; the paper's grids
#: go to 1). Beyond it the torques are far outside any joint's reach.
MAX_UNDULATION_AMPLITUDE = 100.0
#: Largest magnitude of an entry of the LQR weights Q and R (Bryson's rule gives ~4e6 for R).
MAX_WEIGHT = 1e100
#: Largest torque-undulation frequency, Hz (the paper's: 1.0..2.2 Hz).
MAX_UNDULATION_FREQUENCY_HZ = 100.0
#: Largest ``max_effort`` (RMS joint torque of amplitude 1), N m (the simulator's |torque|
#: limit is at most 100 N m too).
MAX_UNDULATION_EFFORT_NM = 100.0


def reduced_state_names(model):
    """Names of the reduced state entries, in order."""
    names = ["phi", "psi", "v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z"]
    names += [f"theta_{j}" for j in range(2, model.n + 1)]
    names += [f"theta_dot_{j}" for j in range(2, model.n + 1)]
    return names


def default_weights(model, max_deviation=None, max_torque=BRYSON_MAX_TORQUE):
    """Bryson's-rule Q and R for the reduced state of ``model``."""
    dev = dict(BRYSON_MAX_DEVIATION)
    if max_deviation:
        unknown = set(max_deviation) - set(dev)
        if unknown:
            raise ModelInputError(f"max_deviation: unknown groups {sorted(unknown)}; "
                                  f"known: {sorted(dev)}")
        dev.update(max_deviation)
    nj = model.n_joints
    xmax = np.concatenate([[dev["euler"]] * 2, [dev["velocity"]] * 3, [dev["omega"]] * 3,
                           [dev["theta"]] * nj, [dev["theta_dot"]] * nj])
    return np.diag(1.0 / xmax ** 2), np.eye(nj) / max_torque ** 2


@one_blas_thread
def linearize(model, fixed_point, rel_step=1e-6):
    """A, B of the reduced state about ``fixed_point`` (fourth-order central differences).

    Returns
    -------
    A : (nr, nr) ndarray, B : (nr, n-1) ndarray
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
    _check_fixed_point(model, fixed_point)
    A, B = linearize(model, fixed_point)
    names = reduced_state_names(model)
    return control.ss(A, B, np.eye(A.shape[0]), np.zeros(B.shape), states=names,
                      inputs=[f"tau_{j}" for j in range(2, model.n + 1)], outputs=names,
                      name=f"n_chain_{model.n}_linearised")


class LQRController:
    """tau = tau_e - K (x_r - x_r,e) [+ alpha_u h sin(2 pi f t)]: equations (5) and (6).

    Call as ``controller(t, x) -> tau``. Attributes: ``K``, ``A``, ``B``, ``Q``, ``R``,
    ``closed_loop_poles``, ``fixed_point``; for torque undulation also ``h`` (sum of the
    columns of K for phi and psi), ``amplitude`` (normalised, 0..1), ``alpha_u`` (N m per unit
    of h), ``frequency_hz``.
    """

    @one_blas_thread
    def __init__(self, model, fixed_point, K, A, B, Q, R, amplitude=0.0,
                 frequency_hz=DEFAULT_UNDULATION_FREQUENCY_HZ,
                 max_effort=DEFAULT_MAX_UNDULATION_EFFORT):
        self.model = model
        self.fixed_point = fixed_point
        self.K, self.A, self.B, self.Q, self.R = K, A, B, Q, R
        self.closed_loop_poles = np.linalg.eigvals(A - B @ K)
        self.x_e = np.asarray(fixed_point.state, dtype=float)
        self.xr_e = self.x_e[model.reduced_indices]
        self.tau_e = np.asarray(fixed_point.torque, dtype=float)
        self.h = K[:, 0] + K[:, 1]  # columns of phi and psi (section 2.5)
        self.amplitude = float(amplitude)
        self.frequency_hz = float(frequency_hz)
        self.max_effort = float(max_effort)
        self.alpha_u = undulation_alpha(self.h, self.amplitude, model.n, self.max_effort)

    def feedback(self, x):
        """LQR part tau_e - K (x_r - x_r,e) (equation 5)."""
        xr = np.asarray(x, dtype=float)[self.model.reduced_indices]
        return self.tau_e - self.K @ (xr - self.xr_e)

    def periodic(self, t):
        """The torque-undulation term alpha_u h sin(Omega_u t) (equation 6)."""
        if self.alpha_u == 0.0:
            return np.zeros_like(self.tau_e)
        return self.alpha_u * self.h * np.sin(2.0 * np.pi * self.frequency_hz * t)

    def __call__(self, t, x):
        return self.feedback(x) + self.periodic(t)

    def compiled_form(self, base, amplitude, frequency_hz):
        """This law inside the compiled integrator: ``base`` (a kernels ``Control`` in mode 0)
        with its gain, fixed point and undulation, equations (5) and (6), one row per
        trajectory of the normalised ``amplitude`` and ``frequency_hz`` (arrays, Hz)."""
        alpha = np.array([undulation_alpha(self.h, ai, self.model.n, self.max_effort)
                          for ai in amplitude])
        return base._replace(K=np.ascontiguousarray(self.K, dtype=float),
                             xr_e=np.ascontiguousarray(self.xr_e, dtype=float),
                             tau_e=np.ascontiguousarray(self.tau_e, dtype=float),
                             amplitude=np.ascontiguousarray(alpha[:, None] * self.h[None, :]),
                             omega=2.0 * np.pi * frequency_hz)


def control_effort(torque_amplitudes, n_links):
    """RMS joint-torque amplitude of equation (A.3): sqrt(sum_j tau_j^2 / n), N m."""
    tau = np.asarray(torque_amplitudes, dtype=float)
    return float(np.sqrt(np.sum(tau ** 2) / n_links))


def _check_amplitude(amplitude):
    try:
        bad = not (np.isfinite(amplitude) and 0 <= amplitude <= MAX_UNDULATION_AMPLITUDE)
    except (TypeError, ValueError):
        bad = True
    if bad or isinstance(amplitude, (bool, np.bool_)):
        check_number(amplitude, "undulation amplitude", 0.0, MAX_UNDULATION_AMPLITUDE,
                     "(normalised, 1 = max_effort)")


def undulation_alpha(h, amplitude, n_links, max_effort=DEFAULT_MAX_UNDULATION_EFFORT):
    """alpha_u for a normalised amplitude (appendix): effort(alpha_u h) = amplitude * max_effort.

    The normalisation makes a given ``amplitude`` cost the same control effort for any n, so
    n = 3 and n = 4 can be compared (figure 4).
    """
    _check_amplitude(amplitude)
    if amplitude == 0.0:
        return 0.0
    effort_h = control_effort(h, n_links)
    if effort_h == 0.0:
        raise ModelInputError("torque undulation: h (sum of the phi and psi columns of K) is "
                              "zero, so no amplitude can be normalised")
    return amplitude * max_effort / effort_h


def _check_fixed_point(model, fixed_point):
    """A fixed point of this model: ``state`` (state_size) and ``torque`` (n-1), finite."""
    try:
        x = np.asarray(fixed_point.state, dtype=float)
        tau = np.asarray(fixed_point.torque, dtype=float)
    except (AttributeError, TypeError, ValueError):
        raise ModelInputError(f"fixed_point must be a FixedPoint (state and torque), got "
                              f"{type(fixed_point).__name__}") from None
    if x.shape != (model.state_size,) or tau.shape != (model.n_joints,):
        raise ModelInputError(f"fixed_point has a state of shape {x.shape} and a torque of "
                              f"shape {tau.shape}: not a fixed point of this model "
                              f"(n_links={model.n}: {model.state_size} and {model.n_joints})")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(tau))):
        raise ModelInputError("fixed_point contains NaN or infinite values")


def _matrix(value, name):
    try:
        return np.atleast_2d(np.asarray(value, dtype=float))
    except (TypeError, ValueError, OverflowError):
        raise ModelInputError(f"{name} must be a numeric matrix") from None


@one_blas_thread
def _design(model, fixed_point, Q, R):
    # (scipy's CARE directly: what python-control's lqr does here, bit for bit, without its
    # 0.7 s import of matplotlib at a controller node's start-up; state_space gives users
    # the linearisation as python-control's system)
    from scipy.linalg import solve_continuous_are

    check_model(model)
    if model.n < 3:
        raise ModelInputError(f"LQR needs n_links >= 3 (two joint torques to control roll "
                              f"and pitch, section 2.3); got n_links={model.n}")
    if fixed_point is None:
        fixed_point = model.fixed_point()
    _check_fixed_point(model, fixed_point)
    A, B = linearize(model, fixed_point)
    Qd, Rd = default_weights(model)
    Q = Qd if Q is None else _matrix(Q, "Q")
    R = Rd if R is None else _matrix(R, "R")
    nr, nj = A.shape[0], B.shape[1]
    if Q.shape != (nr, nr):
        raise ModelInputError(f"Q must be {nr} x {nr} for n_links={model.n} (reduced state "
                              f"{reduced_state_names(model)}), got {Q.shape}")
    if R.shape != (nj, nj):
        raise ModelInputError(f"R must be {nj} x {nj} for n_links={model.n}, got {R.shape}")
    if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(R))):
        raise ModelInputError("Q and R must be finite")
    for name, M in (("Q", Q), ("R", R)):
        if np.abs(M).max() > MAX_WEIGHT:
            raise ModelInputError(f"{name}: entries must be at most {MAX_WEIGHT:g} in magnitude")
        if not np.allclose(M, M.T, rtol=1e-9, atol=0.0):
            raise ModelInputError(f"{name} must be symmetric")
    # K = R^-1 B^T P with P the stabilising solution of A^T P + P A - P B R^-1 B^T P + Q = 0.
    try:
        P = solve_continuous_are(A, B, Q, R)
        K = np.linalg.solve(R, B.T @ P)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ModelInputError(f"the LQR design failed for these Q and R (Q must be symmetric "
                              f"positive semi-definite, R positive definite): "
                              f"{' '.join(str(exc).split())[:100]}") from None
    if not np.all(np.isfinite(K)):
        raise ModelInputError("the LQR design gave a non-finite gain for these Q and R")
    return fixed_point, np.asarray(K), A, B, Q, R


def lqr_controller(model, fixed_point=None, Q=None, R=None):
    """LQR stabilisation of a fixed point (equation 5). Returns an :class:`LQRController`.

    Parameters
    ----------
    model : ChainModel with n_links >= 3.
    fixed_point : FixedPoint, optional (default ``model.fixed_point()``).
    Q, R : array_like, optional
        Weights of the reduced state and the joint torques (default: :func:`default_weights`).
    """
    fp, K, A, B, Q, R = _design(model, fixed_point, Q, R)
    return LQRController(model, fp, K, A, B, Q, R)


def torque_undulation_controller(model, fixed_point=None, amplitude=0.5,
                                 frequency_hz=DEFAULT_UNDULATION_FREQUENCY_HZ, Q=None, R=None,
                                 max_effort=DEFAULT_MAX_UNDULATION_EFFORT):
    """LQR plus torque undulation (equation 6).

    ``amplitude`` is normalised (appendix): 1 gives the control effort ``max_effort`` (N m,
    RMS over joints, equation A.3) for any n; 0..MAX_UNDULATION_AMPLITUDE (100).
    ``frequency_hz`` is Omega_u / 2 pi, 0..MAX_UNDULATION_FREQUENCY_HZ (100 Hz);
    ``max_effort`` in (0, 100] N m.
    """
    check_number(frequency_hz, "frequency_hz", 0.0, MAX_UNDULATION_FREQUENCY_HZ, "Hz")
    check_number(max_effort, "max_effort", 0.0, MAX_UNDULATION_EFFORT_NM, "N m")
    if not max_effort > 0:
        raise ModelInputError(f"max_effort must be a positive number (N m), got {max_effort}")
    _check_amplitude(amplitude)  # (before the design)
    fp, K, A, B, Q, R = _design(model, fixed_point, Q, R)
    return LQRController(model, fp, K, A, B, Q, R, amplitude=amplitude,
                         frequency_hz=frequency_hz, max_effort=max_effort)


# ---------------------------------------------------------------- the paper's selection rule
#: A closed loop whose dominant pole has a real part above this (1/s) is not counted as
#: asymptotically stable (the family direction leaves a numerically zero pole when the LQR
#: cannot move it, e.g. for a straight chain).
NEUTRAL_POLE_TOL = 1e-3


#: Default selection grid: the half of the family whose velocity has a backward component
#: along link 1 (v_x < 0). On the other half (v_x > 0) the rule's pick for n = 3,
#: (45 deg, 'Ba'), has an LQR basin that misses the paper's figure-3 start (it settles at
#: phi = -27 deg); see docs/model.md, "Fixed point".
SELECTION_SWEEPS_DEG = np.arange(-85.0, -4.0, 5.0)


@one_blas_thread
def select_fixed_point(model, sweeps_deg=SELECTION_SWEEPS_DEG, patterns=None,
                       rule="closed_loop", Q=None, R=None):
    """Apply the paper's rule over a grid of equal-angle family members.

    Among the members whose LQR closed loop is asymptotically stable, pick the one whose
    dominant pole is farthest from the origin (section 2.5). ``rule='closed_loop'`` (default)
    uses the poles of A - B K, i.e. the member with the fastest slowest mode;
    ``rule='open_loop'`` uses the unstable pole of A (the most unstable member).

    Returns ``(best, table)``: the chosen FixedPoint (with poles filled in) and a list of
    rows ``(sweep_deg, pattern, open-loop dominant pole, closed-loop dominant pole)``.
    """
    if rule not in ("closed_loop", "open_loop"):
        raise ModelInputError(f"rule must be 'closed_loop' or 'open_loop', got {rule!r}")
    patterns = non_folding_patterns(model.n) if patterns is None else patterns
    best, best_score, table = None, -np.inf, []
    for sweep in sweeps_deg:
        for pattern in patterns:
            fp = family_member(model, float(sweep), pattern)
            try:
                ctrl = lqr_controller(model, fp, Q=Q, R=R)
            except (np.linalg.LinAlgError, ValueError, ArithmeticError):
                continue  # not stabilisable (e.g. a straight chain)
            ol = np.linalg.eigvals(ctrl.A)
            cl = ctrl.closed_loop_poles
            d_ol, d_cl = dominant_pole(ol), dominant_pole(cl)
            table.append((float(sweep), pattern, d_ol, d_cl))
            if d_cl.real >= -NEUTRAL_POLE_TOL:
                continue  # LQR leaves a neutral mode
            score = abs(d_cl) if rule == "closed_loop" else abs(d_ol)
            if score > best_score:
                fp.open_loop_poles, fp.closed_loop_poles = ol, cl
                best, best_score = fp, score
    if best is None:
        raise ModelInputError("no family member on the grid has a stabilisable fixed point")
    return best, table
