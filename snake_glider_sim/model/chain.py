"""Equations of motion of the n-chain glider (Jafari et al. 2017, sections 2.1 and 2.2).

Frames and sign conventions (the one source of truth; docs/model.md repeats it)
---------------------------------------------------------------------------
* Inertial frame X-Y-Z: right-handed, **Z up** (gravity is ``-g Z``), as in ROS (REP 103) and
  Rerun, so positions are published and drawn without conversion.
* Body frame x-y-z is fixed to link 1 with its origin at the head O (paper's figure 1A):
  **x** along link 1 pointing from its tail end to the head (forward), **z** normal to the
  chain plane on the dorsal side (up when upright), **y = z x x** (left). All links lie in the
  x-y plane (joint axes are parallel to z).
* Orientation: 3-2-1 Euler angles ``(phi, psi, chi)``: the body frame is the inertial frame
  rotated by chi about Z, then psi about the new y, then phi about the new x (yaw, pitch,
  roll of link 1). ``C = Rx(phi) Ry(psi) Rz(chi)`` maps inertial components to body
  components. Positive psi pitches the head down (z up).
* Shape: ``theta_j`` (j = 2..n) is the angle of link j from the x-axis about z (relative to
  link 1, as in the paper); ``theta_1 = 0`` by definition. Link j runs from joint j (its head
  end) to joint j+1 along ``-e_j``, ``e_j = (cos theta_j, sin theta_j, 0)``; the head is joint
  1 and the tail joint n+1.
* Joints: joint k (k = 1..n-1) joins links k and k+1. Its **joint angle** is
  ``q_k = theta_{k+1} - theta_k`` (what an encoder reads) and the **joint torque** ``tau_k``
  acts on link k+1 about +z and on link k about -z, so the power it delivers is
  ``tau_k * dq_k/dt``. This is the torque of the paper's equations (2), (5), (6) and (A.1).
* State vector ``x`` (length ``12 + 2 (n - 1)``): head position r (inertial), Euler angles
  (phi, psi, chi), head velocity v (body frame), angular velocity omega of link 1 (body frame),
  theta_2..theta_n, and their rates.
* Wind (:mod:`.wind`): ``w(t)`` is the velocity of the air mass in the **inertial** frame
  (m/s, Z up, so an up-gust has w_Z > 0), uniform in space. The state stays inertial (r, v
  are relative to the ground); only the aerodynamics see the air: each strip's velocity
  relative to the air is its velocity minus ``C w(t)`` (body components). The plant is
  time-dependent only through w(t). In a steady wind W the motion relative to the air mass
  is the still-air motion: r(t) - W t and v - C W follow the still-air equations (tested).
  Fixed points and the linearisation are of the still-air plant (equivalently: relative to
  the air).

Dynamics: equation (2) by Kane's method, stated in :mod:`.equations`.

Aerodynamics (section 2.1): blade elements with the midpoint rule, relative to the air
(:mod:`.blade_elements`). The NumPy statement of the model is this module with
:mod:`.frames` (rotations, eq. 3), :mod:`.blade_elements` (eq. 1), :mod:`.state` (the state
vector) and :mod:`.telemetry`; the compiled one is :mod:`.kernels`.
"""
from __future__ import annotations

import numpy as np

from .equations import (body_accelerations, reference_derivatives,
                        reference_derivatives_prescribed, terms_at)
from .errors import ModelInputError
from .frames import body_from_inertial
from .parameters import Parameters
from .plant import MAX_LINKS, check_links, describe, strip_offsets
from .state import StateLayout
from .telemetry import chain_telemetry
from .wind import Wind

#: Implementations of the right-hand side: "fast" (compiled, :mod:`.kernels`) and "reference"
#: (the NumPy code in this module, the readable statement and the tests' oracle).
BACKENDS = ("fast", "reference")


def air_relative(x, wind_inertial):
    """State ``x`` with its body velocity taken relative to the air, ``v - C w``.

    Parameters
    ----------
    x : array_like, (state_size,)
        A state (body velocity at ``x[6:9]``, m/s; Euler angles at ``x[3:6]``, rad).
    wind_inertial : array_like, (3,)
        The wind at the chain, inertial components, m/s.

    Returns
    -------
    ndarray
        A copy of ``x`` with ``v - C w`` (what an air-data sensor measures, and what the laws
        are designed on: the fixed point is an equilibrium relative to the air); ``x`` itself
        when the wind is zero.
    """
    if not (wind_inertial[0] or wind_inertial[1] or wind_inertial[2]):
        return x
    x = np.array(x, dtype=float)
    x[6:9] -= body_from_inertial(x[3], x[4], x[5]) @ wind_inertial
    return x


class ChainModel(StateLayout):
    """The n-chain glider: n identical airfoil links joined by parallel revolute joints.

    Parameters
    ----------
    n_links : int
        Number of links, 2..MAX_LINKS (1000).
    params : Parameters, optional
        Physical parameters (defaults: :class:`Parameters`).
    aerodynamics : bool
        False gives the vacuum case (gravity only).
    backend : {"fast", "reference"}
        Which implementation of the right-hand side ``derivatives`` uses: the compiled one
        (:mod:`snake_glider_sim.model.kernels`, default) or the NumPy reference in this module.
        They agree to round-off (tested).
    wind : Wind, optional
        The air the chain flies in (:class:`~snake_glider_sim.model.wind.Wind`; None: still
        air). Stored as ``model.wind`` (always a Wind; assignable, e.g. to start a gust during
        a run); ``derivatives(t, ...)`` evaluates it at t.

    Raises
    ------
    ModelInputError
        ``n_links`` outside 2..MAX_LINKS, ``backend`` or ``aerodynamics`` not one of the
        choices, ``params`` or ``wind`` of the wrong type.
    """

    def __init__(self, n_links, params=None, aerodynamics=True, backend="fast", wind=None):
        if not isinstance(backend, str) or backend not in BACKENDS:
            raise ModelInputError(f"backend must be one of {BACKENDS}, got {backend!r}"[:160])
        self.backend = backend
        # The constants come from the plant description that the compiled kernels use too.
        n = check_links(n_links)
        if n > MAX_LINKS:
            raise ModelInputError(f"n_links must be in 2..{MAX_LINKS}, got {n_links!r}"[:160])
        if not isinstance(aerodynamics, (bool, np.bool_)):
            raise ModelInputError(f"aerodynamics must be true or false, got "
                                  f"{type(aerodynamics).__name__}")
        if params is None:
            params = Parameters()
        self._plant = plant = describe(n, params, aerodynamics)
        super().__init__(n)    # n, n_joints, state_size, slices, joint names and matrix
        self.params = params
        self.aerodynamics = plant.aerodynamics
        self.link_mass = plant.link_mass
        self.link_length = plant.link_length
        # Uniform solid box l x chord x depth; principal axes (e, c, b) of the link.
        self.link_inertia = plant.inertia
        self.strip_width, self.strip_offsets = strip_offsets(self.link_length,
                                                             self.params.n_strips)
        # W[j, k]: d(centre of link j)/d(theta_{k+2}) = W[j, k] c_{k+1} (0-based link indices).
        self._W = plant.W
        self.torque_map = plant.torque_map  # generalised forces of theta = L^T tau
        self.n_speeds = n + 5
        self.wind = wind

    @property
    def wind(self):
        """The :class:`~snake_glider_sim.model.wind.Wind` the chain flies in (inertial)."""
        return self._wind

    @wind.setter
    def wind(self, value):
        self._wind = Wind.coerce(value)

    def air_relative_state(self, t, x):
        """The state with its body velocity relative to the air, ``v - C w(t)``.

        What an air-data sensor measures, and what the compiled torque law feeds back by
        default (:func:`air_relative` with ``model.wind`` at ``t``).

        Parameters
        ----------
        t : float
            Time, s.
        x : (state_size,) array_like
            The state (inertial velocity).

        Returns
        -------
        ndarray, (state_size,)
            A copy of ``x`` with ``v - C w(t)`` at ``x[6:9]``, m/s (equal to ``x`` in still
            air).

        Raises
        ------
        ModelInputError
            ``x`` is not a finite state of this chain.
        """
        x = self.check_state(x).copy()
        if self._wind.is_still:
            return x
        return air_relative(x, self._wind.velocity(float(t)))

    def _wind_body(self, x, t, wind):
        """C w(t) (body components, m/s) at state x, or None in still air (NumPy)."""
        if wind is None or wind.is_still:
            return None
        w = wind.velocity(float(t))
        if not np.any(w):
            return None
        return body_from_inertial(*x[self.slices["euler"]]) @ w

    # ------------------------------------------------------------------ kinematics
    def shape_geometry(self, theta):
        """Body-frame geometry of a shape (section 2.2).

        Parameters
        ----------
        theta : (n-1,) ndarray
            Shape angles theta_2..theta_n, rad (not checked).

        Returns
        -------
        theta_all : (n,) ndarray
            The shape angles with theta_1 = 0, rad.
        e, c : (n, 3) ndarray
            Span and chord unit vectors of the links.
        joints : (n+1, 3) ndarray
            Joint positions relative to the head, m.
        centres : (n, 3) ndarray
            Link centres relative to the head, m.
        """
        th = np.concatenate(([0.0], theta))
        ct, st = np.cos(th), np.sin(th)
        zeros = np.zeros_like(th)
        e = np.stack([ct, st, zeros], axis=1)
        c = np.stack([-st, ct, zeros], axis=1)
        joints = np.zeros((self.n + 1, 3))
        joints[1:] = -self.link_length * np.cumsum(e, axis=0)
        centres = joints[:-1] - 0.5 * self.link_length * e
        return th, e, c, joints, centres

    # ------------------------------------------------------------------ equations of motion
    def derivatives(self, t, x, tau=None):
        """dx/dt of the state in torque mode: equations (2) and (3).

        The aerodynamics are relative to the air, ``model.wind`` at ``t`` (the plant depends
        on t only through the wind).

        Parameters
        ----------
        t : float
            Time, s.
        x : (state_size,) array_like
            The state.
        tau : (n-1,) array_like, optional
            Joint torques, N m (None: zero).

        Returns
        -------
        ndarray, (state_size,)
            dx/dt (units of the state per second).

        Raises
        ------
        ModelInputError
            ``t``, ``x`` or ``tau`` not finite or of the wrong shape.
        """
        t = self._check_time(t)
        x = self.check_state(x)
        tau = self.check_torque(tau)
        return self._derivatives(x, tau, t, self._wind)

    @staticmethod
    def _wind_array(wind):
        """The kernels' wind argument: None for still air (their pruned specialisation)."""
        return None if wind is None or wind.is_still else wind._array

    def _derivatives(self, x, tau, t=0.0, wind=None):
        """dx/dt (no checks) at time t in ``wind`` (a Wind; None: still air, as the fixed
        point and the linearisation use it)."""
        if self.backend == "fast":
            from .kernels import rhs_torque

            # Fresh C-contiguous writable float64 copies: the type the kernels were compiled
            # (and cached) for, whatever views or read-only arrays the caller hands in.
            return rhs_torque(self._plant, np.array(x, dtype=np.float64),
                              np.array(tau, dtype=np.float64), float(t),
                              self._wind_array(wind))
        return reference_derivatives(self, x, tau, t, wind)

    def derivatives_prescribed(self, t, x, theta, theta_dot, theta_ddot):
        """dx/dt with the shape prescribed (equations 8 to 10, kinematic undulation).

        The shape entries of ``x`` are replaced by ``theta`` and ``theta_dot``; the whole-body
        equations ``M11 d(v, omega)/dt = f1 - M12 theta_ddot`` give the body motion and the
        shape rows of dx/dt are ``theta_dot`` and ``theta_ddot``; ``model.wind`` at ``t``.

        Parameters
        ----------
        t : float
            Time, s.
        x : (state_size,) array_like
            The state (its shape entries are not used).
        theta, theta_dot, theta_ddot : (n-1,) array_like
            The prescribed shape angles (rad), rates (rad/s) and accelerations (rad/s^2).

        Returns
        -------
        ndarray, (state_size,)
            dx/dt.

        Raises
        ------
        ModelInputError
            An argument is not finite or has the wrong shape.
        """
        t = self._check_time(t)
        x = self.check_state(x).copy()
        s = self.slices
        x[s["theta"]] = self._check_shape_vector(theta, "theta")
        x[s["theta_dot"]] = self._check_shape_vector(theta_dot, "theta_dot")
        theta_ddot = self._check_shape_vector(theta_ddot, "theta_ddot")
        return self._derivatives_prescribed(x, theta_ddot, t, self._wind)

    def _derivatives_prescribed(self, x, theta_ddot, t=0.0, wind=None):
        if self.backend == "fast":
            from .kernels import rhs_prescribed

            return rhs_prescribed(self._plant, np.array(x, dtype=np.float64),
                                  np.array(theta_ddot, dtype=np.float64), float(t),
                                  self._wind_array(wind))
        return reference_derivatives_prescribed(self, x, theta_ddot, t, wind)

    def prescribed_torque(self, x, theta_ddot, t=0.0):
        """Joint torques that realise a shape acceleration (inverse dynamics, eq. 2).

        Parameters
        ----------
        x : (state_size,) array_like
            The state.
        theta_ddot : (n-1,) array_like
            Shape accelerations, rad/s^2.
        t : float
            Time, s (``model.wind`` at t).

        Returns
        -------
        ndarray, (n-1,)
            Joint torques, N m.

        Raises
        ------
        ModelInputError
            An argument is not finite or has the wrong shape.
        """
        t = self._check_time(t)
        x = self.check_state(x)
        theta_ddot = self._check_shape_vector(theta_ddot, "theta_ddot")
        M, f = terms_at(self, x, t, self._wind)
        body = body_accelerations(M, f, theta_ddot)
        gen = M[6:, :6] @ body + M[6:, 6:] @ theta_ddot - f[6:]
        return np.linalg.solve(self.torque_map, gen)

    # ------------------------------------------------------------------ fixed point
    def fixed_point(self, sweep_deg=None, pattern=None):
        """A fixed point (section 2.3): a member of the equal-angle family.

        Parameters
        ----------
        sweep_deg : float, optional
            Sweep of the member, deg (default: the member the paper's rule picks for this n,
            :data:`snake_glider_sim.model.fixed_point.DEFAULT_FAMILY_MEMBER`).
        pattern : str, optional
            Its pattern of link directions ("A", "B", "a", "b" per link; same default).

        Returns
        -------
        FixedPoint
            With ``.state``, ``.torque`` (N m) and ``.angle_of_attack_deg``.

        Raises
        ------
        ModelInputError
            No such member (a sweep or pattern outside the family).
        """
        from .fixed_point import default_member, family_member

        d_sweep, d_pattern = default_member(self.n)
        return family_member(self, d_sweep if sweep_deg is None else float(sweep_deg),
                             d_pattern if pattern is None else pattern)

    # ------------------------------------------------------------------ outputs
    def link_points(self, x):
        """Inertial positions of the n+1 joints, head first.

        Parameters
        ----------
        x : (state_size,) array_like
            The state.

        Returns
        -------
        ndarray, (n+1, 3)
            Joint positions, inertial frame, m.

        Raises
        ------
        ModelInputError
            ``x`` is not a finite state of this chain.
        """
        x = self.check_state(x)
        s = self.slices
        C = body_from_inertial(*x[s["euler"]])
        _, _, _, joints, _ = self.shape_geometry(x[s["theta"]])
        return x[s["position"]][None, :] + joints @ C

    def telemetry(self, x, t=0.0, *, still_air=False):
        """Telemetry at a state (:class:`~snake_glider_sim.model.telemetry.Telemetry`).

        Parameters
        ----------
        x : (state_size,) array_like
            The state.
        t : float
            Time, s (only the wind depends on it).
        still_air : bool
            True ignores ``model.wind`` (for quantities of the still-air plant, such as a
            fixed point's angles of attack).

        Returns
        -------
        Telemetry
            Joint positions, link directions, angles of attack and sweep, forces, centre of
            mass, velocity-aligned angles, quaternion, joint angles, wind (SI units, angles in
            degrees).

        Raises
        ------
        ModelInputError
            ``x`` is not a finite state of this chain or ``t`` not a finite time.
        """
        return chain_telemetry(self, x, t, still_air)
