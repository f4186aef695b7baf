"""LQR (equation 5) and torque undulation (equation 6) about a fixed point.

The design is on the reduced state of :mod:`.linearization`. Default weights (the paper
gives none): Bryson's rule, ``Q = diag(1 / x_max^2)``, ``R = diag(1 / tau_max^2)``, with the
expected deviations in :data:`BRYSON_MAX_DEVIATION` and ``tau_max``
:data:`BRYSON_MAX_TORQUE`. ``Q = R = I`` puts closed-loop poles near -1e4 1/s
(docs/MODEL_NOTES.md); these keep the fastest pole of the n = 3 and n = 4 loops within a few
hundred 1/s, so an explicit Dormand-Prince integrator handles the closed loop.
The paper's rule for choosing the fixed point is :mod:`.selection`.
"""
from __future__ import annotations

import numpy as np

from .blas import one_blas_thread
from .errors import ModelInputError, check_number
from .limits import check_fixed_point, check_model
from .linearization import linearize, reduced_state_names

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


def default_weights(model, max_deviation=None, max_torque=BRYSON_MAX_TORQUE):
    """Bryson's-rule weights of the LQR: ``Q = diag(1 / x_max^2)``, ``R = I / tau_max^2``.

    Parameters
    ----------
    model : ChainModel
    max_deviation : dict, optional
        Expected deviation per group, overriding :data:`BRYSON_MAX_DEVIATION` ("euler",
        "theta": rad; "velocity": m/s; "omega", "theta_dot": rad/s).
    max_torque : float
        Acceptable joint torque tau_max, N m.

    Returns
    -------
    Q : (nr, nr) ndarray
        Weight of the reduced state (:func:`reduced_state_names`), in 1 / its units^2.
    R : (n-1, n-1) ndarray
        Weight of the joint torques, 1/(N m)^2.

    Raises
    ------
    ModelInputError
        ``max_deviation`` names an unknown group.
    """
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


class LQRController:
    """tau = tau_e - K (x_r - x_r,e) [+ alpha_u h sin(2 pi f t)]: equations (5) and (6).

    Call as ``controller(t, x) -> tau``; built by :func:`lqr_controller` and
    :func:`torque_undulation_controller`. Attributes: the parameters, ``closed_loop_poles``
    (1/s), ``x_e``, ``xr_e``, ``tau_e`` (N m); for torque undulation ``h`` (sum of the columns
    of K for phi and psi) and ``alpha_u`` (N m per unit of h).

    Parameters
    ----------
    model : ChainModel
    fixed_point : FixedPoint
        The equilibrium stabilised.
    K : (n-1, nr) ndarray
        The gain, N m per unit of the reduced state.
    A, B, Q, R : ndarray
        The linearisation (:func:`linearize`) and the weights it was designed with.
    amplitude : float
        Normalised torque-undulation amplitude (1 = ``max_effort``), 0 for LQR alone.
    frequency_hz : float
        Undulation frequency Omega_u / 2 pi, Hz.
    max_effort : float
        Control effort of amplitude 1 (RMS joint torque, eq. A.3), N m.

    Raises
    ------
    ModelInputError
        ``amplitude`` out of 0..MAX_UNDULATION_AMPLITUDE, or h = 0 with a non-zero amplitude.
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
        """The LQR part of the law, equation (5).

        Parameters
        ----------
        x : (state_size,) array_like
            The state (not checked).

        Returns
        -------
        ndarray, (n-1,)
            tau_e - K (x_r - x_r,e), N m.
        """
        xr = np.asarray(x, dtype=float)[self.model.reduced_indices]
        return self.tau_e - self.K @ (xr - self.xr_e)

    def periodic(self, t):
        """The torque-undulation term of the law, equation (6).

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        ndarray, (n-1,)
            alpha_u h sin(Omega_u t), N m (zeros without undulation).
        """
        if self.alpha_u == 0.0:
            return np.zeros_like(self.tau_e)
        return self.alpha_u * self.h * np.sin(2.0 * np.pi * self.frequency_hz * t)

    def __call__(self, t, x):
        """The joint torques of the law, equations (5) and (6).

        Parameters
        ----------
        t : float
            Time, s.
        x : (state_size,) array_like
            The state (relative to the air where the caller feeds back so).

        Returns
        -------
        ndarray, (n-1,)
            Joint torques, N m.
        """
        return self.feedback(x) + self.periodic(t)

    def compiled_form(self, base, amplitude, frequency_hz):
        """This law inside the compiled integrator (the law's own compiled form).

        Parameters
        ----------
        base : kernels.Control
            The compiled integrator's law in mode 0 (torque), as
            :func:`~snake_glider_sim.model.batch.compiled_control` builds it.
        amplitude, frequency_hz : (B,) ndarray
            Normalised undulation amplitude and frequency (Hz) of each trajectory.

        Returns
        -------
        kernels.Control
            ``base`` with the gain, fixed point and undulation of equations (5) and (6).

        Raises
        ------
        ModelInputError
            An amplitude out of range (:func:`undulation_alpha`).
        """
        alpha = np.array([undulation_alpha(self.h, ai, self.model.n, self.max_effort)
                          for ai in amplitude])
        return base._replace(K=np.ascontiguousarray(self.K, dtype=float),
                             xr_e=np.ascontiguousarray(self.xr_e, dtype=float),
                             tau_e=np.ascontiguousarray(self.tau_e, dtype=float),
                             amplitude=np.ascontiguousarray(alpha[:, None] * self.h[None, :]),
                             omega=2.0 * np.pi * frequency_hz)


def control_effort(torque_amplitudes, n_links):
    """Control effort of equation (A.3), the RMS joint-torque amplitude.

    Parameters
    ----------
    torque_amplitudes : (n-1,) array_like
        Amplitude of each joint torque, N m.
    n_links : int
        n (the paper divides by the number of links).

    Returns
    -------
    float
        sqrt(sum_j tau_j^2 / n), N m.
    """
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
    """alpha_u of a normalised amplitude (appendix): effort(alpha_u h) = amplitude *
    max_effort.

    The normalisation makes a given ``amplitude`` cost the same control effort for any n, so
    n = 3 and n = 4 can be compared (figure 4).

    Parameters
    ----------
    h : (n-1,) array_like
        Undulation direction (sum of K's phi and psi columns), N m per rad.
    amplitude : float
        Normalised amplitude, 0..MAX_UNDULATION_AMPLITUDE.
    n_links : int
        n.
    max_effort : float
        Effort of amplitude 1, N m.

    Returns
    -------
    float
        alpha_u (0 for a zero amplitude), rad.

    Raises
    ------
    ModelInputError
        ``amplitude`` out of range, or h = 0 with a non-zero amplitude.
    """
    _check_amplitude(amplitude)
    if amplitude == 0.0:
        return 0.0
    effort_h = control_effort(h, n_links)
    if effort_h == 0.0:
        raise ModelInputError("torque undulation: h (sum of the phi and psi columns of K) is "
                              "zero, so no amplitude can be normalised")
    return amplitude * max_effort / effort_h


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
    check_fixed_point(model, fixed_point)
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
    """LQR stabilisation of a fixed point (equation 5).

    Parameters
    ----------
    model : ChainModel
        n_links >= 3.
    fixed_point : FixedPoint, optional
        Default ``model.fixed_point()``.
    Q, R : array_like, optional
        Weights of the reduced state and the joint torques (default: :func:`default_weights`).

    Returns
    -------
    LQRController
        Without undulation.

    Raises
    ------
    ModelInputError
        n_links < 3, a fixed point of another model, Q or R of the wrong shape, not finite,
        not symmetric or too large, or a failed design (Q not positive semi-definite, R not
        positive definite).
    """
    fp, K, A, B, Q, R = _design(model, fixed_point, Q, R)
    return LQRController(model, fp, K, A, B, Q, R)


def torque_undulation_controller(model, fixed_point=None, amplitude=0.5,
                                 frequency_hz=DEFAULT_UNDULATION_FREQUENCY_HZ, Q=None, R=None,
                                 max_effort=DEFAULT_MAX_UNDULATION_EFFORT):
    """LQR plus torque undulation (equations 5 and 6).

    Parameters
    ----------
    model, fixed_point, Q, R
        As :func:`lqr_controller`.
    amplitude : float
        Normalised (appendix): 1 gives the control effort ``max_effort`` for any n;
        0..MAX_UNDULATION_AMPLITUDE (100).
    frequency_hz : float
        Omega_u / 2 pi, Hz, 0..MAX_UNDULATION_FREQUENCY_HZ (100).
    max_effort : float
        RMS joint torque of amplitude 1 (equation A.3), N m, in (0, 100].

    Returns
    -------
    LQRController

    Raises
    ------
    ModelInputError
        An argument out of range, or as :func:`lqr_controller`.
    """
    check_number(frequency_hz, "frequency_hz", 0.0, MAX_UNDULATION_FREQUENCY_HZ, "Hz")
    check_number(max_effort, "max_effort", 0.0, MAX_UNDULATION_EFFORT_NM, "N m")
    if not max_effort > 0:
        raise ModelInputError(f"max_effort must be a positive number (N m), got {max_effort}")
    _check_amplitude(amplitude)  # (before the design)
    fp, K, A, B, Q, R = _design(model, fixed_point, Q, R)
    return LQRController(model, fp, K, A, B, Q, R, amplitude=amplitude,
                         frequency_hz=frequency_hz, max_effort=max_effort)
