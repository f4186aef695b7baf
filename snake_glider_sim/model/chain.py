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

Dynamics: generalised speeds ``u = (v, omega, dtheta/dt)``; Newton-Euler summed over links
for the six whole-body equations and the moment about each joint axis for the shape
equations, assembled with Kane's method (paper: "identical to using Kane's method") for any n:

    M(theta) du/dt = f(phi, psi, v, omega, theta, dtheta/dt) + [0; 0; D tau]      (eq. 2)

with ``D = L^T`` mapping joint torques to the generalised forces of theta (``q = L theta``).
Equation (3) (Euler-angle rates) and ``dr/dt = C^T v`` complete it.

Aerodynamics (section 2.1): blade elements with the midpoint rule; each strip uses its own
velocity (body velocity, rotation and shape rates included), only the span-normal velocity
makes force (simple sweep theory, eq. 1: ``F = F_perp cos^2(sweep)``), no span-wise force, no
interaction between links. Angle of attack is measured in the chord-normal plane; flow from
the other side of the chord is the mirror case (the cross-section is left/right symmetric):
``alpha = atan2(-u_b, |u_c|)`` with ``u_c`` the velocity along the chord direction
``c_j = z x e_j`` and ``u_b`` along z; lift is perpendicular to the span-normal velocity and
turned towards the dorsal side.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ModelInputError
from .parameters import Parameters
from .plant import MAX_LINKS, check_links, describe, joint_matrix, reduced_indices, strip_offsets
from .wind import Wind

_Z = np.array([0.0, 0.0, 1.0])
#: Implementations of the right-hand side: "fast" (compiled, :mod:`.fast`) and "reference"
#: (the NumPy code in this module, the readable statement and the tests' oracle).
BACKENDS = ("fast", "reference")


def _skew_batch(a):
    """(..., 3) -> (..., 3, 3) cross-product matrices: skew(a) @ b = a x b."""
    s = np.zeros(a.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -a[..., 2], a[..., 1]
    s[..., 1, 0], s[..., 1, 2] = a[..., 2], -a[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -a[..., 1], a[..., 0]
    return s


def _cross(a, b):
    """a x b over the last axis (broadcasting); numpy.cross is several times slower here."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def blade_element_forces(params, strip_width, u_c, u_b):
    """Force on strips of width ``strip_width`` (m) along the chord (F_c) and the plane normal
    (F_b), N, from the strip velocities along the chord (u_c) and the normal (u_b), m/s.

    Section 2.1: only the span-normal velocity makes force (sweep theory, eq. 1); the angle of
    attack is folded for flow from either side of the chord (mirror-symmetric section); drag
    opposes the span-normal velocity, lift is normal to it, turned to the dorsal side.
    Works on arrays of any (equal) shape.
    """
    speed_perp = np.sqrt(u_c * u_c + u_b * u_b)
    alpha = np.arctan2(-u_b, np.abs(u_c))
    cl, cd = params.coefficient_table.coefficients_rad(alpha)
    sign = np.where(u_c >= 0.0, 1.0, -1.0)
    # q / |U_perp| with q = 0.5 rho |U_perp|^2 chord ds.
    k = 0.5 * params.air_density * params.chord * strip_width * speed_perp
    return k * (-sign * cl * u_b - cd * u_c), k * (cl * np.abs(u_c) - cd * u_b)


def body_from_inertial(phi, psi, chi):
    """Direction-cosine matrix C = Rx(phi) Ry(psi) Rz(chi) (inertial -> body components)."""
    cf, sf = np.cos(phi), np.sin(phi)
    cp, sp = np.cos(psi), np.sin(psi)
    cc, sc = np.cos(chi), np.sin(chi)
    return np.array([
        [cp * cc, cp * sc, -sp],
        [sf * sp * cc - cf * sc, sf * sp * sc + cf * cc, sf * cp],
        [cf * sp * cc + sf * sc, cf * sp * sc - sf * cc, cf * cp],
    ])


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


def euler_rates(phi, psi, omega):
    """Equation (3): d(phi, psi, chi)/dt = J(phi, psi) omega for 3-2-1 Euler angles."""
    p, q, r = omega
    cf, sf = np.cos(phi), np.sin(phi)
    cp = np.cos(psi)
    qr = q * sf + r * cf
    return np.array([p + qr * np.tan(psi), q * cf - r * sf, qr / cp])


def euler_from_matrix(R_inertial_from_body):
    """3-2-1 Euler angles (phi, psi, chi) of a rotation matrix (inertial from body)."""
    R = R_inertial_from_body
    psi = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    phi = np.arctan2(R[2, 1], R[2, 2])
    chi = np.arctan2(R[1, 0], R[0, 0])
    return np.array([phi, psi, chi])


def quaternion_from_matrix(R):
    """Unit quaternion (x, y, z, w) of a rotation matrix (ROS order), w >= 0."""
    # Shepperd's method: branch on the largest of w, x, y, z for accuracy.
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > max(R[0, 0], R[1, 1], R[2, 2]):
        w = 0.5 * np.sqrt(1.0 + tr)
        q = np.array([(R[2, 1] - R[1, 2]), (R[0, 2] - R[2, 0]), (R[1, 0] - R[0, 1]), 0.0]) / (4 * w)
        q[3] = w
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        x = 0.5 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([0.0, R[0, 1] + R[1, 0], R[0, 2] + R[2, 0], R[2, 1] - R[1, 2]]) / (4 * x)
        q[0] = x
    elif R[1, 1] >= R[2, 2]:
        y = 0.5 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        q = np.array([R[0, 1] + R[1, 0], 0.0, R[1, 2] + R[2, 1], R[0, 2] - R[2, 0]]) / (4 * y)
        q[1] = y
    else:
        z = 0.5 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        q = np.array([R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 0.0, R[1, 0] - R[0, 1]]) / (4 * z)
        q[2] = z
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


@dataclass(frozen=True)
class StateFields:
    """The named parts of a state vector (views, not copies)."""

    position: np.ndarray
    euler: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray


@dataclass(frozen=True)
class Telemetry:
    """What the chain looks like and feels at one state (all angles in degrees).

    Attributes
    ----------
    link_points : (n+1, 3) inertial positions of the joints, head first, m.
    link_directions : (n, 3) inertial unit vectors e_j (tail end to head end of each link).
    chain_normal : (3,) inertial unit normal of the chain plane (dorsal side, body z).
    angle_of_attack_deg, sweep_deg : (n,) at each link centre.
    aero_force : (n, 3) aerodynamic force on each link, inertial frame, N.
    com_position, com_velocity : (3,) centre of mass, inertial frame, m and m/s.
    roll_pitch_yaw_deg : (3,) of the velocity-aligned x'-y'-z' frame (section 2.5, fig. 1B).
    quaternion : (4,) orientation of link 1 (x, y, z, w), inertial from body.
    joint_position, joint_velocity : (n-1,) joint angles q_k and rates, rad and rad/s.
    wind_velocity : (3,) wind at this time, inertial, m/s (zeros in still air).
    com_air_velocity : (3,) centre-of-mass velocity relative to the air, inertial, m/s
        (its norm is the airspeed).

    Angle of attack, sweep and aerodynamic force are relative to the air; com_velocity and
    roll_pitch_yaw_deg (the velocity-aligned frame) are relative to the ground.
    """

    link_points: np.ndarray
    link_directions: np.ndarray
    chain_normal: np.ndarray
    angle_of_attack_deg: np.ndarray
    sweep_deg: np.ndarray
    aero_force: np.ndarray
    com_position: np.ndarray
    com_velocity: np.ndarray
    roll_pitch_yaw_deg: np.ndarray
    quaternion: np.ndarray
    joint_position: np.ndarray
    joint_velocity: np.ndarray
    wind_velocity: np.ndarray
    com_air_velocity: np.ndarray


class ChainModel:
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
        self.n = n
        self.n_joints = n - 1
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
        # Joint angles q = L theta (theta_1 = 0): q_1 = theta_2, q_k = theta_{k+1} - theta_k.
        self.joint_matrix = joint_matrix(n)
        self.torque_map = plant.torque_map  # generalised forces of theta = L^T tau
        self.n_speeds = n + 5
        self.state_size = 12 + 2 * (n - 1)
        self.joint_names = tuple(f"joint_{k}" for k in range(1, n))
        nj = n - 1
        self.slices = {
            "position": slice(0, 3), "euler": slice(3, 6), "velocity": slice(6, 9),
            "omega": slice(9, 12), "theta": slice(12, 12 + nj),
            "theta_dot": slice(12 + nj, 12 + 2 * nj),
        }
        # Reduced state of the linearisation (eq. 5): position and chi dropped.
        self.reduced_indices = reduced_indices(n)
        self.wind = wind

    @property
    def wind(self):
        """The :class:`~snake_glider_sim.model.wind.Wind` the chain flies in (inertial)."""
        return self._wind

    @wind.setter
    def wind(self, value):
        self._wind = Wind.coerce(value)

    def air_relative_state(self, t, x):
        """A copy of state ``x`` with the body velocity replaced by the velocity relative to
        the air at time ``t`` (s), ``v - C w(t)``: what an air-data sensor measures, and what
        the compiled torque law feeds back by default. Equal to x in still air."""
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

    @staticmethod
    def _check_time(t):
        try:
            value = float(t) if isinstance(t, (float, int)) or np.ndim(t) == 0 else math.nan
        except (TypeError, ValueError):
            value = math.nan
        if not math.isfinite(value):
            raise ModelInputError(f"time t must be a finite number (s), got {t!r}")
        return value

    # ------------------------------------------------------------------ state helpers
    def make_state(self, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                   velocity=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), theta=None,
                   theta_dot=None):
        """Assemble a state vector from its named parts (angles in radians, SI units).

        ``theta`` and ``theta_dot`` have length n-1 (theta_2..theta_n); they default to zero.
        """
        nj = self.n_joints
        parts = {
            "position": (position, 3), "euler": (euler, 3), "velocity": (velocity, 3),
            "omega": (omega, 3),
            "theta": (np.zeros(nj) if theta is None else theta, nj),
            "theta_dot": (np.zeros(nj) if theta_dot is None else theta_dot, nj),
        }
        x = np.empty(self.state_size)
        for name, (value, size) in parts.items():
            arr = np.asarray(value, dtype=float).ravel()
            if arr.size != size:
                raise ModelInputError(f"make_state: {name} must have {size} elements for "
                                      f"n_links={self.n}, got {arr.size}")
            if not np.all(np.isfinite(arr)):
                raise ModelInputError(f"make_state: {name} contains NaN or infinite values")
            x[self.slices[name]] = arr
        return x

    def unpack(self, x):
        """Named views of a state vector: position, euler, velocity, omega, theta, theta_dot."""
        x = self.check_state(x)
        return StateFields(**{name: x[s] for name, s in self.slices.items()})

    def check_state(self, x, what="state"):
        """Validate a state vector (shape and finiteness) and return it as a float array."""
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise ModelInputError(f"{what} must be a numeric vector") from None
        if x.shape != (self.state_size,):
            raise ModelInputError(f"{what} must have {self.state_size} elements for "
                                  f"n_links={self.n} (12 + 2*(n-1)), got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            bad = [name for name, s in self.slices.items() if not np.all(np.isfinite(x[s]))]
            raise ModelInputError(f"{what} contains NaN or infinite values (in {', '.join(bad)})")
        return x

    def check_torque(self, tau):
        """Validate a joint-torque vector (length n-1, finite)."""
        if tau is None:
            return np.zeros(self.n_joints)
        try:
            tau = np.asarray(tau, dtype=float)
        except (TypeError, ValueError):
            raise ModelInputError("joint torque must be a numeric vector") from None
        if tau.ndim == 0 or tau.shape != (self.n_joints,):
            raise ModelInputError(f"joint torque must have n_links-1 = {self.n_joints} "
                                  f"elements, got shape {tau.shape}")
        if not np.all(np.isfinite(tau)):
            raise ModelInputError("joint torque contains NaN or infinite values")
        return tau

    def _check_shape_vector(self, value, name):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ModelInputError(f"{name} must be a numeric vector") from None
        if arr.shape != (self.n_joints,):
            raise ModelInputError(f"{name} must have n_links-1 = {self.n_joints} elements, "
                                  f"got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ModelInputError(f"{name} contains NaN or infinite values")
        return arr

    # ------------------------------------------------------------------ kinematics
    def shape_geometry(self, theta):
        """Body-frame geometry of a shape: (theta_all, e, c, joints, centres).

        theta_all is (n,) with theta_1 = 0; e, c are (n, 3) span and chord unit vectors;
        joints (n+1, 3) and centres (n, 3) are positions relative to the head.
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

    def _terms(self, phi, psi, v, omega, theta, theta_dot, wind_body=None):
        """Mass matrix M (N x N) and drift f (N) of equation (2), torques excluded.

        ``wind_body``: the wind velocity in body components, C w(t), m/s (None: still air);
        the aerodynamics use the velocities relative to the air, the inertia terms the
        inertial ones."""
        n = self.n
        m = self.link_mass
        th, e, c, _, G = self.shape_geometry(theta)
        thd = np.concatenate(([0.0], theta_dot))
        W = self._W
        N = self.n_speeds

        # Partial velocities (Jacobians of link-centre velocity and link angular velocity).
        Jv = np.zeros((n, 3, N))
        Jv[:, :, 0:3] = np.eye(3)
        Jv[:, :, 3:6] = -_skew_batch(G)
        Jv[:, :, 6:] = W[:, None, :] * c[1:].T[None, :, :]
        Jw = np.zeros((n, 3, N))
        Jw[:, :, 3:6] = np.eye(3)
        Jw[np.arange(1, n), 2, 6 + np.arange(n - 1)] = 1.0

        Ie, Ic, Ib = self.link_inertia
        I_links = (Ie * e[:, :, None] * e[:, None, :] + Ic * c[:, :, None] * c[:, None, :])
        I_links[:, 2, 2] += Ib

        M = m * np.einsum("jai,jak->ik", Jv, Jv) + np.einsum("jai,jab,jbk->ik", Jw, I_links, Jw)

        # Velocities.
        Gdot = (W * theta_dot[None, :]) @ c[1:]          # body-frame rate of link centres
        vG = v[None, :] + _cross(omega, G) + Gdot       # link-centre velocity (body comps)
        wj = omega[None, :] + thd[:, None] * _Z[None, :]  # link angular velocities

        # Velocity-product (quadratic) parts of the accelerations.
        centripetal = -(W * (theta_dot ** 2)[None, :]) @ e[1:]
        acc_vp = _cross(omega, Gdot) + centripetal + _cross(omega, vG)
        alpha_vp = _cross(omega[None, :], thd[:, None] * _Z[None, :])
        Iw = np.einsum("jab,jb->ja", I_links, wj)
        gyro = _cross(wj, Iw)

        # Gravity in body components: C @ (0, 0, -g).
        g = self.params.gravity
        cp = np.cos(psi)
        g_body = g * np.array([np.sin(psi), -np.sin(phi) * cp, -np.cos(phi) * cp])

        force = m * (g_body[None, :] - acc_vp)
        moment = -np.einsum("jab,jb->ja", I_links, alpha_vp) - gyro
        if self.aerodynamics:
            vG_air = vG if wind_body is None else vG - wind_body[None, :]
            F_aero, T_aero = self._aero(e, c, vG_air, wj)
            force = force + F_aero
            moment = moment + T_aero
        f = np.einsum("jai,ja->i", Jv, force) + np.einsum("jai,ja->i", Jw, moment)
        return M, f

    def _strip_forces(self, e, c, vG, wj):
        """Blade-element forces on every strip: (F (n, ns, 3) body frame, strip offsets)."""
        p = self.params
        eta = self.strip_offsets
        # Strip velocity: v_G + omega_j x (eta e_j).
        U = vG[:, None, :] + eta[None, :, None] * _cross(wj, e)[:, None, :]
        u_c = np.einsum("jka,ja->jk", U, c)
        u_b = U[:, :, 2]
        F_c, F_b = blade_element_forces(p, self.strip_width, u_c, u_b)
        F = F_c[:, :, None] * c[:, None, :]
        F[:, :, 2] += F_b
        return F

    def _aero(self, e, c, vG, wj):
        """Aerodynamic force and moment (about the link centre) on each link, body frame."""
        F = self._strip_forces(e, c, vG, wj)
        F_link = F.sum(axis=1)
        T_link = _cross(e, np.einsum("k,jka->ja", self.strip_offsets, F))
        return F_link, T_link

    # ------------------------------------------------------------------ equations of motion
    def _kinematic_rates(self, x):
        s = self.slices
        phi, psi, chi = x[s["euler"]]
        C = body_from_inertial(phi, psi, chi)
        return C.T @ x[s["velocity"]], euler_rates(phi, psi, x[s["omega"]])

    def derivatives(self, t, x, tau=None):
        """dx/dt of the state at time ``t`` (s) for joint torques ``tau`` (length n-1, N m;
        None = zero).

        Equations (2) and (3), the aerodynamics relative to the air: ``model.wind`` at t (the
        plant depends on t only through the wind).
        """
        t = self._check_time(t)
        x = self.check_state(x)
        tau = self.check_torque(tau)
        return self._derivatives(x, tau, t, self._wind)

    def _terms_at(self, x, t=0.0, wind=None):
        """M and f of equation (2) at state x, time t in ``wind`` (NumPy reference; None:
        still air)."""
        s = self.slices
        phi, psi, _ = x[s["euler"]]
        return self._terms(phi, psi, x[s["velocity"]], x[s["omega"]], x[s["theta"]],
                           x[s["theta_dot"]], self._wind_body(x, t, wind))

    @staticmethod
    def _body_accelerations(M, f, theta_ddot):
        """d(v, omega)/dt for a prescribed shape: M11 a = f1 - M12 theta_ddot (eq. 8/10)."""
        return np.linalg.solve(M[:6, :6], f[:6] - M[:6, 6:] @ theta_ddot)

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
        return self._derivatives_reference(x, tau, t, wind)

    def _derivatives_reference(self, x, tau, t=0.0, wind=None):
        s = self.slices
        M, f = self._terms_at(x, t, wind)
        f[6:] += self.torque_map @ tau
        udot = np.linalg.solve(M, f)
        dx = np.empty_like(x)
        dx[s["position"]], dx[s["euler"]] = self._kinematic_rates(x)
        dx[s["theta"]] = x[s["theta_dot"]]
        dx[6:12] = udot[:6]
        dx[s["theta_dot"]] = udot[6:]
        return dx

    def derivatives_prescribed(self, t, x, theta, theta_dot, theta_ddot):
        """dx/dt at time ``t`` (s) with the shape prescribed (equations 8 to 10, kinematic
        undulation), in ``model.wind`` at t.

        The shape entries of ``x`` are replaced by ``theta`` and ``theta_dot``; the whole-body
        equations ``M11 d(v, omega)/dt = f1 - M12 theta_ddot`` give the body motion and the
        shape rows of dx/dt are ``theta_dot`` and ``theta_ddot``.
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
        return self._derivatives_prescribed_reference(x, theta_ddot, t, wind)

    def _derivatives_prescribed_reference(self, x, theta_ddot, t=0.0, wind=None):
        s = self.slices
        M, f = self._terms_at(x, t, wind)
        body = self._body_accelerations(M, f, theta_ddot)
        dx = np.empty_like(x)
        dx[s["position"]], dx[s["euler"]] = self._kinematic_rates(x)
        dx[6:12] = body
        dx[s["theta"]] = x[s["theta_dot"]]
        dx[s["theta_dot"]] = theta_ddot
        return dx

    def prescribed_torque(self, x, theta_ddot, t=0.0):
        """Joint torques (N m) that realise ``theta_ddot`` at state ``x`` and time ``t`` (s),
        in ``model.wind`` (inverse dynamics)."""
        t = self._check_time(t)
        x = self.check_state(x)
        theta_ddot = self._check_shape_vector(theta_ddot, "theta_ddot")
        M, f = self._terms_at(x, t, self._wind)
        body = self._body_accelerations(M, f, theta_ddot)
        gen = M[6:, :6] @ body + M[6:, 6:] @ theta_ddot - f[6:]
        return np.linalg.solve(self.torque_map, gen)

    # ------------------------------------------------------------------ fixed point
    def fixed_point(self, sweep_deg=None, pattern=None):
        """A fixed point (section 2.3): the equal-angle family member (sweep_deg, pattern).

        Defaults to the member chosen by the paper's rule for this n
        (:data:`snake_glider_sim.model.fixed_point.DEFAULT_FAMILY_MEMBER`). Returns a
        :class:`~snake_glider_sim.model.fixed_point.FixedPoint` with ``.state``, ``.torque``
        and ``.angle_of_attack_deg``.
        """
        from .fixed_point import default_member, family_member

        d_sweep, d_pattern = default_member(self.n)
        return family_member(self, d_sweep if sweep_deg is None else float(sweep_deg),
                             d_pattern if pattern is None else pattern)

    # ------------------------------------------------------------------ outputs
    def link_points(self, x):
        """Inertial positions of the n+1 joints (head first), (n+1, 3) m."""
        x = self.check_state(x)
        s = self.slices
        C = body_from_inertial(*x[s["euler"]])
        _, _, _, joints, _ = self.shape_geometry(x[s["theta"]])
        return x[s["position"]][None, :] + joints @ C

    def joint_positions(self, theta):
        """Joint angles q_k = theta_{k+1} - theta_k (rad) from shape angles."""
        return self.joint_matrix @ np.asarray(theta, dtype=float)

    def shape_from_joint_positions(self, q):
        """Shape angles theta_2..theta_n from joint angles (inverse of joint_positions)."""
        return np.cumsum(np.asarray(q, dtype=float))

    def telemetry(self, x, t=0.0, *, still_air=False):
        """Telemetry at state x and time ``t`` (s; only the wind depends on it), see
        :class:`Telemetry`. ``still_air=True`` ignores ``model.wind`` (for quantities of the
        still-air plant, such as a fixed point's angles of attack)."""
        t = self._check_time(t)
        x = self.check_state(x)
        wind_model = Wind.still() if still_air else self._wind
        s = self.slices
        phi, psi, chi = x[s["euler"]]
        C = body_from_inertial(phi, psi, chi)
        v, omega = x[s["velocity"]], x[s["omega"]]
        theta, theta_dot = x[s["theta"]], x[s["theta_dot"]]
        th, e, c, joints, G = self.shape_geometry(theta)
        thd = np.concatenate(([0.0], theta_dot))
        Gdot = (self._W * theta_dot[None, :]) @ c[1:]
        vG = v[None, :] + _cross(omega, G) + Gdot
        wj = omega[None, :] + thd[:, None] * _Z[None, :]
        w_body = self._wind_body(x, t, wind_model)
        vA = vG if w_body is None else vG - w_body[None, :]   # relative to the air
        # Per-link angle of attack and sweep at the link centre.
        u_c = np.einsum("ja,ja->j", vA, c)
        u_b = vA[:, 2]
        speed = np.linalg.norm(vA, axis=1)
        perp = np.sqrt(u_c ** 2 + u_b ** 2)
        aoa = np.degrees(np.arctan2(-u_b, np.abs(u_c)))
        with np.errstate(invalid="ignore", divide="ignore"):
            sweep = np.degrees(np.arccos(np.clip(np.where(speed > 0, perp / speed, 1.0), 0, 1)))
        if self.aerodynamics:
            F, _ = self._aero(e, c, vA, wj)
        else:
            F = np.zeros((self.n, 3))
        com_body = G.mean(axis=0)
        vcom_body = vG.mean(axis=0)
        R = C.T  # inertial from body
        vcom = R @ vcom_body
        wind = wind_model.velocity(t)
        return Telemetry(
            link_points=x[s["position"]][None, :] + joints @ C,
            link_directions=e @ C,
            chain_normal=R[:, 2].copy(),
            angle_of_attack_deg=aoa,
            sweep_deg=sweep,
            aero_force=F @ C,
            com_position=x[s["position"]] + R @ com_body,
            com_velocity=vcom,
            roll_pitch_yaw_deg=np.degrees(velocity_aligned_angles(R, vcom)),
            quaternion=quaternion_from_matrix(R),
            joint_position=self.joint_matrix @ theta,
            joint_velocity=self.joint_matrix @ theta_dot,
            wind_velocity=wind,
            com_air_velocity=vcom - wind,
        )


def velocity_aligned_angles(R_inertial_from_body, com_velocity):
    """Roll, pitch, yaw (rad) of the x'-y'-z' frame of section 2.5 (figure 1B).

    z' is the body z axis (chain-plane normal); x' is perpendicular to it, chosen so that the
    centre-of-mass velocity lies in the x'-z' plane with a positive x' component. The angles
    are the 3-2-1 rotation from the inertial frame to x'-y'-z'. When the velocity is along z'
    (flat fall) x' falls back to the body x axis.
    """
    z = R_inertial_from_body[:, 2]
    v = np.asarray(com_velocity, dtype=float)
    x = v - np.dot(v, z) * z
    norm = np.linalg.norm(x)
    if norm < 1e-9 * max(1.0, np.linalg.norm(v)):
        x = R_inertial_from_body[:, 0]
    else:
        x = x / norm
    y = _cross(z, x)
    return euler_from_matrix(np.column_stack([x, y, z]))

