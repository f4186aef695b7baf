"""Periodic orbits of the undulating glide and their Floquet multipliers (issue #21).

A periodic input -- the travelling-wave gait of equation (7) at frequency f (any n), or torque
undulation (equation 6, normalised amplitude A, frequency f) on top of the LQR of equation (5)
-- makes the glide settle onto a periodic orbit of period T = 1/f in the *reduced state*:

* **position** (head X, Y, Z) is dropped: no right-hand side reads it (still air; the
  aerodynamics use body-frame velocities, gravity is uniform), so the dynamics are invariant
  to translations and position only integrates the velocity (it drifts, it does not repeat);
* **yaw chi** is dropped: gravity is along the inertial Z axis and the air is still, so a
  rotation of the whole glide about Z changes no body-frame quantity (the heading drifts by
  a constant amount per period, the mean yaw rate of STUDIES.md); the LQR does not read chi
  either (its reduced state, :func:`~.plant.reduced_indices`);
* for the **gait**, theta and dtheta/dt are prescribed functions of time (the compiled
  integrator overwrites them at every evaluation), so the reduced state is
  (phi, psi, v_x, v_y, v_z, omega_x, omega_y, omega_z): 8 numbers for any n;
* for **torque undulation** it is the LQR's reduced state (phi, psi, v, omega, theta,
  dtheta/dt): 8 + 2 (n - 1) numbers.

The input is T-periodic and phase-locked to t = 0, so the one-period map is
P(z) = reduced(flow from t = 0 to T of full(z)); a periodic orbit is a fixed point z* of P,
found by Newton shooting on G(z) = P(z) - z from the state the glide settles to. Its
Floquet multipliers are the eigenvalues of the monodromy matrix M = dP/dz at z*; a
perturbation decays like |mu|^(t/T), rate ln|mu| / T (1/s), e-folding time -T / ln|mu|.

Monodromy by **central finite differences of the compiled Dormand-Prince integrator**
(:func:`~.batch.simulate_batch`, the integrator every basin of the studies is made with), not
by variational equations: the kernels have no Jacobian of the right-hand side (the blade
elements interpolate a piecewise-linear CL/CD table, so one would be piecewise anyway), and
the 2m + 3 perturbed trajectories of one Jacobian are one parallel batch. The map is
integrated at rtol = 1e-12, atol = 1e-14 (the studies use 1e-6/1e-8): the adaptive step
control makes P smooth only to about its global error (a step accepted or rejected on the
other side of a perturbation), so the FD noise is about that error / h while the
central-difference truncation error is about h^2. Measured: rtol 1e-10, h = 1e-5 put the
yaw multiplier 1e-4 off 1; rtol 1e-12, h = 1e-4: 1e-8..1e-6 (``floquet(check_step=)``).

Multipliers, checks of the monodromy, decay measured by simulation: :mod:`.floquet`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .batch import simulate_batch
from .errors import ModelInputError, check_number
from .limits import check_model

#: Tolerances of the one-period map's Dormand-Prince integration (rtol, atol).
MAP_RTOL, MAP_ATOL = 1e-12, 1e-14
#: Relative central-difference step of the monodromy (times max(1, |z_i|)); chi's step, rad
#: (exact invariance: no truncation error, so a large step only divides the noise).
FD_STEP, YAW_STEP = 1e-4, 1e-2
#: Newton's stopping residual: max_i |P(z)_i - z_i| / max(1, |z_i|).
NEWTON_TOL = 1e-8
MAX_NEWTON_ITER, MAX_HALVINGS = 12, 6   # Newton iterations, line-search halvings in each
#: Index of chi in the full state (position 0-2, phi, psi, chi 3-5); the gait's reduced
#: state: phi, psi, v (body), omega (body).
CHI, GAIT_INDICES = 5, np.array([3, 4, 6, 7, 8, 9, 10, 11])


class PeriodMap:
    """The one-period map of the reduced state under a periodic input (module docstring).

    Parameters
    ----------
    model : ChainModel
        In still air (``model.wind.is_still``): the yaw symmetry needs it.
    gait : TravellingWaveGait, optional
        Kinematic undulation (equation 7), frequency > 0.
    controller : LQRController, optional
        LQR plus torque undulation (equations 5, 6), frequency > 0; exactly one of gait and
        controller.
    period_scale : float
        The map runs ``period_scale / f`` s, 0.5..2; not 1: mis-timed (the tests' negative).
    rtol, atol : float
        Tolerances of the compiled integrator (default MAP_RTOL, MAP_ATOL).

    Raises
    ------
    ModelInputError
        Not a ChainModel, wind, neither or both laws, a law of another n, a zero frequency,
        a bad ``period_scale`` or tolerance.
    """

    def __init__(self, model, gait=None, controller=None, period_scale=1.0, rtol=MAP_RTOL,
                 atol=MAP_ATOL):
        check_model(model)
        if (gait is None) == (controller is None):
            raise ModelInputError("PeriodMap: give exactly one of gait (kinematic undulation) "
                                  "and controller (LQR + torque undulation)")
        if not model.wind.is_still:
            raise ModelInputError("PeriodMap: the model must be in still air (the reduction "
                                  "by yaw needs it)")
        law = gait if gait is not None else controller
        n = getattr(law, "n_links", None) if gait is not None else \
            getattr(getattr(law, "model", None), "n", None)
        if n != model.n or not hasattr(law, "frequency_hz"):
            raise ModelInputError(f"PeriodMap: the {'gait' if gait is not None else 'controller'}"
                                  f" is not a TravellingWaveGait/LQRController for n_links="
                                  f"{model.n}")
        f = check_number(law.frequency_hz, "frequency_hz", 1e-3, 100.0, "Hz")
        scale = check_number(period_scale, "period_scale", 0.5, 2.0, "(dimensionless)")
        self.model, self.gait, self.controller = model, gait, controller
        self.kind, self.frequency_hz = ("gait" if gait is not None else "torque"), f
        self.period_s = scale / f           # s
        self.rtol = check_number(rtol, "rtol", 1e-14, 1e-3, "(relative)")
        self.atol = check_number(atol, "atol", 1e-16, 1e-3, "(absolute)")
        if gait is not None:
            self.indices = GAIT_INDICES.copy()
            th, thd, _ = gait(0.0)
            self._template = model.make_state(theta=th, theta_dot=thd)
        else:
            self.indices = np.asarray(model.reduced_indices)
            self._template = np.array(controller.x_e, dtype=float)
            self._template[[0, 1, 2, CHI]] = 0.0
        self.size = self.indices.size   # m, the reduced state's length

    def scale(self, z):
        """Per-coordinate scale max(1, |z_i|) of FD steps and residuals (rad, m/s, rad/s).

        Parameters
        ----------
        z : (m,) array_like
            A reduced state.

        Returns
        -------
        ndarray, (m,)
        """
        return np.maximum(1.0, np.abs(np.asarray(z, dtype=float)))

    def full_states(self, Z, chi=None):
        """Full states at the start of a period (position 0) from reduced states.

        Parameters
        ----------
        Z : (B, m) or (m,) array_like
            Reduced states.
        chi : (B,) array_like, optional
            Yaw, rad (default 0).

        Returns
        -------
        ndarray, (B, state_size)

        Raises
        ------
        ModelInputError
            Wrong shape or non-finite values.
        """
        Z = np.array(Z, dtype=float, ndmin=2)
        if Z.ndim != 2 or Z.shape[1] != self.size or not np.all(np.isfinite(Z)):
            raise ModelInputError(f"reduced states must be finite, shape (B, {self.size}), got "
                                  f"{Z.shape}")
        X = np.tile(self._template, (Z.shape[0], 1))
        X[:, self.indices] = Z
        if chi is not None:
            X[:, CHI] = chi
        return X

    def run(self, X, periods=1.0, output_dt=None):
        """Fly full states for ``periods`` periods from t = 0 (the input's phase 0).

        Parameters
        ----------
        X : (B, state_size) array_like
            Initial states.
        periods : float
            Horizon in periods of the map.
        output_dt : float, optional
            Sample spacing, s (None: final states only).

        Returns
        -------
        BatchResult
            As :func:`~.batch.simulate_batch` (stopping at the 80 deg divergence event).

        Raises
        ------
        ModelInputError
            Bad states, or an integration failure.
        """
        return simulate_batch(self.model, X, float(periods) * self.period_s,
                              controller=self.controller, gait=self.gait, rtol=self.rtol,
                              atol=self.atol, output_dt=output_dt)

    def __call__(self, Z, chi=None):
        """The one-period map of reduced states.

        Parameters
        ----------
        Z : (B, m) array_like
            Reduced states at t = 0.
        chi : (B,) array_like, optional
            Yaw at t = 0, rad (default 0).

        Returns
        -------
        Z_next : (B, m) ndarray
            Reduced states at t = T.
        chi_next : (B,) ndarray
            Yaw at t = T, rad.
        diverged : (B,) ndarray of bool
            Reached the 80 deg limit within the period (their Z_next is the event state).

        Raises
        ------
        ModelInputError
            As :meth:`full_states` and :meth:`run`.
        """
        r = self.run(self.full_states(Z, chi))
        return r.x_final[:, self.indices], r.x_final[:, CHI], r.diverged


@dataclass
class Monodromy:
    """Central-difference Jacobians of the one-period map at a reduced state.

    Attributes
    ----------
    z, image : (m,) ndarray
        Where (reduced state), and P(z).
    chi_drift_rad : float
        Yaw change over the period from chi = 0, rad.
    reduced : (m, m) ndarray
        dP/dz.
    with_yaw : (m + 1, m + 1) ndarray
        The Jacobian of (chi, z) -> (chi', P(z)) (chi first).
    step : float
        The relative step used (``yaw_step`` for chi).
    """

    z: np.ndarray
    image: np.ndarray
    chi_drift_rad: float
    reduced: np.ndarray
    with_yaw: np.ndarray
    step: float


def monodromy(pmap, z, step=FD_STEP, yaw_step=YAW_STEP):
    """dP/dz by central differences, one compiled batch of 2 m + 3 trajectories.

    Parameters
    ----------
    pmap : PeriodMap
    z : (m,) array_like
        Reduced state at t = 0.
    step, yaw_step : float
        Relative step: coordinate i moves by step * max(1, |z_i|); chi by yaw_step, rad.

    Returns
    -------
    Monodromy

    Raises
    ------
    ModelInputError
        A bad state or step, an integration failure, or a trajectory of the batch reaching
        the 80 deg limit within the period (no Jacobian there).
    """
    z, m = np.asarray(z, dtype=float), pmap.size
    check_number(step, "step", 1e-12, 1e-1, "(relative)")
    check_number(yaw_step, "yaw_step", 1e-12, 1e-1, "rad")
    h = step * pmap.scale(z)
    Z = np.tile(z, (2 * m + 3, 1))
    chi = np.zeros(2 * m + 3)
    Z[1:m + 1] += np.diag(h)        # rows: z, z + h_i e_i, z - h_i e_i, z (chi +- step)
    Z[m + 1:2 * m + 1] -= np.diag(h)
    chi[2 * m + 1], chi[2 * m + 2] = yaw_step, -yaw_step
    Zn, chin, div = pmap(Z, chi)
    if np.any(div):
        raise ModelInputError("monodromy: a trajectory reaches the 80 deg limit within the "
                              "period (no orbit there)")
    J = (Zn[1:m + 1] - Zn[m + 1:2 * m + 1]).T / (2.0 * h)[None, :]
    full = np.empty((m + 1, m + 1))
    full[1:, 1:] = J
    full[0, 1:] = (chin[1:m + 1] - chin[m + 1:2 * m + 1]) / (2.0 * h)
    full[0, 0] = (chin[2 * m + 1] - chin[2 * m + 2]) / (2.0 * yaw_step)
    full[1:, 0] = (Zn[2 * m + 1] - Zn[2 * m + 2]) / (2.0 * yaw_step)
    return Monodromy(z=z.copy(), image=Zn[0].copy(), chi_drift_rad=float(chin[0]), reduced=J,
                     with_yaw=full, step=float(step))


@dataclass
class PeriodicOrbit:
    """Result of :func:`find_periodic_orbit`.

    Attributes
    ----------
    converged : bool
        The residual fell below the tolerance.
    message : str
        What happened (why it failed).
    reduced, state : (m,) and (state_size,) ndarray
        The last iterate (z* if converged), and its full state at t = 0 (position 0, chi 0).
    period_s : float
        The map's period, s.
    residual : float
        max_i |P(z)_i - z_i| / max(1, |z_i|) at the last iterate.
    residuals : list of float
        The residual at each iterate (the start first).
    monodromy : Monodromy or None
        At the last iterate (None if it could not be made).
    """

    converged: bool
    message: str
    reduced: np.ndarray
    state: np.ndarray
    period_s: float
    residual: float
    residuals: list
    monodromy: Monodromy | None


def scaled_residual(pmap, z, image):
    """max_i |image_i - z_i| / max(1, |z_i|) (dimensionless).

    Parameters
    ----------
    pmap : PeriodMap
    z, image : (m,) array_like
        A reduced state and its image under the map.

    Returns
    -------
    float
    """
    return float(np.max(np.abs(np.asarray(image) - z) / pmap.scale(z)))


def find_periodic_orbit(pmap, z0, tol=NEWTON_TOL, max_iter=MAX_NEWTON_ITER, step=FD_STEP):
    """Newton shooting on G(z) = P(z) - z from ``z0``, with a backtracking line search.

    Each iteration solves (M - I) dz = -G with the central-difference monodromy M at the
    iterate and halves dz (at most MAX_HALVINGS times) until the residual decreases.

    Parameters
    ----------
    pmap : PeriodMap
    z0 : (m,) array_like
        Start (e.g. :func:`settled_start`).
    tol : float
        Residual to reach (dimensionless, as :func:`scaled_residual`).
    max_iter : int
        Most Newton iterations.
    step : float
        Relative FD step of the monodromy.

    Returns
    -------
    PeriodicOrbit
        ``converged`` False with the reason in ``message`` when an iterate leaves the
        80 deg limit within a period, M - I is singular, the line search fails or the
        iterations run out (the last iterate and its residual are kept).

    Raises
    ------
    ModelInputError
        A bad start, tolerance or step.
    """
    z = np.array(z0, dtype=float)
    if z.shape != (pmap.size,) or not np.all(np.isfinite(z)):
        raise ModelInputError(f"z0 must be a finite reduced state of {pmap.size} numbers")
    check_number(tol, "tol", 1e-15, 1.0, "(relative)")
    _check_count(max_iter, "max_iter", 100)
    residuals, mono = [], None

    def result(ok, message):
        return PeriodicOrbit(converged=ok, message=message, reduced=z,
                             state=pmap.full_states(z)[0], period_s=pmap.period_s,
                             residual=residuals[-1] if residuals else np.inf,
                             residuals=residuals, monodromy=mono)

    for k in range(max_iter + 1):
        try:
            mono = monodromy(pmap, z, step)
        except ModelInputError as exc:
            mono = None
            return result(False, f"iteration {k}: {exc}")
        g = mono.image - z
        r = scaled_residual(pmap, z, mono.image)
        residuals.append(r)
        if r < tol:
            return result(True, f"converged in {k} Newton iterations, residual {r:.2e}")
        if k == max_iter:
            break
        try:
            dz = np.linalg.solve(mono.reduced - np.eye(pmap.size), -g)
        except np.linalg.LinAlgError:
            return result(False, f"iteration {k}: M - I is singular (a multiplier at 1)")
        lam = 1.0
        for _ in range(MAX_HALVINGS + 1):
            trial = z + lam * dz
            try:
                img, _, div = pmap(trial[None, :])
            except ModelInputError:
                div = [True]
            if not div[0] and scaled_residual(pmap, trial, img[0]) < r:
                z = trial
                break
            lam *= 0.5
        else:
            return result(False, f"iteration {k}: the line search found no smaller residual "
                                 f"(residual {r:.2e})")
    return result(False, f"no convergence in {max_iter} iterations (residual {r:.2e})")


def settled_start(pmap, x0=None, periods=None):
    """The reduced state the glide settles to: ``x0`` flown ``periods`` whole periods.

    Parameters
    ----------
    pmap : PeriodMap
    x0 : (state_size,) array_like, optional
        Default: the fixed point with 2 % more velocity (torque, figure 3) or figure 8D's
        upright start (gait, :func:`~.simulate.passive_initial_state`).
    periods : int, optional
        Default: the whole periods in 10 s.

    Returns
    -------
    z : (m,) ndarray
        The reduced state at the end (phase 0 of the input).
    diverged : bool
        The settling run reached the 80 deg limit (z is then the event state).

    Raises
    ------
    ModelInputError
        Bad state or periods, or an integration failure.
    """
    from .simulate import initial_state, passive_initial_state

    if x0 is None:
        x0 = passive_initial_state(pmap.model, pmap.gait) if pmap.gait is not None else \
            initial_state(pmap.model, pmap.controller.fixed_point, 0.0, 0.0, 0.02)
    if periods is None:
        periods = max(1, int(round(10.0 / pmap.period_s)))
    _check_count(periods, "periods", 100000)
    r = pmap.run(np.asarray(x0, dtype=float)[None, :], periods)
    return r.x_final[0, pmap.indices], bool(r.diverged[0])


def _check_count(value, name, most):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not 1 <= value <= most:
        raise ModelInputError(f"{name} must be an integer in 1..{most}, got {value!r}"[:160])
