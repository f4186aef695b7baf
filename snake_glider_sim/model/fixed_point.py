"""Fixed-point (steady glide) solutions of the n-chain (section 2.3, equations 4a and 4b).

At a fixed point phi = psi = 0, the shape is frozen (dtheta/dt = 0) and the generalised
accelerations vanish; for n = 3 the yaw rate omega_z is left free, for n >= 4 omega = 0
(section 2.3). The six whole-body equations ``f1 = 0`` then fix v, theta (and omega_z), and
the shape rows give the joint torques ``tau_e = -D^{-1} f2``.

The solutions are not unique. With omega = 0 there is a one-parameter **equal-angle family**
in which every link carries its own weight with zero joint torque (docs/MODEL_NOTES.md): every
link sees the same span-normal speed ``V`` and the same angle of attack ``alpha*`` with
``tan(alpha*) = CD(alpha*) / CL(alpha*)`` (zero in-plane force), and
``0.5 rho V^2 chord (L/n) sqrt(CL^2 + CD^2) = (m/n) g`` (V does not depend on n). The
family is parametrised here by

* ``sweep_deg``: the sweep angle shared by all links (angle between the velocity and the
  plane normal to the span), signed: it sets the velocity component along link 1,
  ``v_x = V tan(sweep)`` (positive: towards the head of link 1), with ``v_y = V cos(alpha*)``
  (the mirror-image members with ``v_y < 0`` are not listed: they are the same glides
  reflected left to right), and
* ``pattern``: for each link 2..n, which of the four directions with that sweep it takes
  relative to link 1 (``theta = 0`` 'A', ``-2 delta`` 'B', ``pi`` 'a', ``pi - 2 delta`` 'b',
  with ``delta = atan2(v_x, v_y)``).

:func:`find_fixed_points` searches the general equations from many starting guesses (it
finds members of this family and whatever else exists); :func:`~.selection.select_fixed_point`
applies the paper's rule ("the one having the farthest dominant pole from the origin") over a
grid of family members. The member used by default for each n is stored in
``DEFAULT_FAMILY_MEMBER`` (see docs/model.md, "Fixed point", for how it was chosen) and is a
parameter of :meth:`ChainModel.fixed_point`.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, least_squares

from .blas import one_blas_thread
from .equations import mass_matrix_and_drift
from .errors import ModelInputError

#: Spurious roots: angles of attack above this (from the table extension) are rejected.
MAX_FIXED_POINT_AOA_DEG = 60.0

#: Default family member per n: (sweep_deg, pattern). Chosen by selection.select_fixed_point on the
#: grid SELECTION_SWEEPS_DEG x all non-folding patterns, default LQR weights and
#: rule='closed_loop' (test/test_fixed_point.py re-runs that selection). Other n: default_member.
DEFAULT_FAMILY_MEMBER = {
    3: (-45.0, "Ba"),   # C-shape: theta = (96.8, 180) deg
    4: (-35.0, "Baa"),  # C-shape: theta = (76.5, 180, 180) deg
}


@dataclass
class FixedPoint:
    """One fixed-point solution.

    Attributes
    ----------
    state : ndarray
        Full state x_e (position 0, chi 0).
    torque : ndarray
        Joint torques tau_e, N m.
    angle_of_attack_deg, sweep_deg : ndarray
        Per link.
    residual : float
        Max |f1| of the whole-body equations at the solution (N or N m).
    family : tuple or None
        (sweep_deg, pattern) if the point is a member of the equal-angle family.
    open_loop_poles, closed_loop_poles : ndarray or None
        Eigenvalues of A and of A - B K, 1/s (filled by :func:`~.selection.select_fixed_point` /
        on request).
    all_solutions : list
        Other solutions found alongside (from :func:`find_fixed_points`), if any.
    """

    state: np.ndarray
    torque: np.ndarray
    angle_of_attack_deg: np.ndarray
    sweep_deg: np.ndarray
    residual: float
    family: tuple | None = None
    open_loop_poles: np.ndarray | None = None
    closed_loop_poles: np.ndarray | None = None
    all_solutions: list = field(default_factory=list)

    @property
    def velocity(self):
        """Head velocity v at the fixed point, body frame, m/s (a view of ``state``)."""
        return self.state[6:9]

    @property
    def omega(self):
        """Angular velocity of link 1, body frame, rad/s (a view of ``state``)."""
        return self.state[9:12]

    @property
    def theta(self):
        """Shape angles theta_2..theta_n, rad (a view of ``state``)."""
        n_j = (self.state.size - 12) // 2
        return self.state[12:12 + n_j]


def glide_angle_of_attack(table):
    """The glide angle of attack of a flat chord: tan(alpha) = CD/CL (section 2.3).

    Parameters
    ----------
    table : CoefficientTable
        The airfoil's coefficients.

    Returns
    -------
    float
        alpha*, rad: the lowest root with positive lift in 0..60 deg (27.4 deg for the
        default table).

    Raises
    ------
    ModelInputError
        The table admits no steady glide (no root, or none with positive lift).
    """
    def g(a):
        cl, cd = table.coefficients_rad(a)
        return cl * np.sin(a) - cd * np.cos(a)  # zero in-plane force of a level chord

    grid = np.radians(np.linspace(1.0, MAX_FIXED_POINT_AOA_DEG, 591))
    vals = np.array([g(a) for a in grid])
    roots = [brentq(g, grid[i], grid[i + 1], xtol=1e-14)
             for i in range(grid.size - 1) if vals[i] * vals[i + 1] < 0]
    if not roots:
        raise ModelInputError("coefficient table admits no steady glide (CL/CD never "
                              "equals cot(alpha) between 0 and 60 deg)")
    # The lowest root with lift positive is the glide of figure 3 (27.4 deg by default).
    for a in roots:
        if table.coefficients_rad(a)[0] > 0:
            return a
    raise ModelInputError("coefficient table admits no steady glide with positive lift")


def _check_pattern(pattern, n):
    if not isinstance(pattern, str) or len(pattern) != n - 1 or set(pattern) - set("ABab"):
        raise ModelInputError(f"fixed-point pattern must be {n - 1} letters from 'ABab' "
                              f"(one per link 2..{n}), got {pattern!r}")


@one_blas_thread
def family_member(model, sweep_deg, pattern):
    """The equal-angle fixed point with the given sweep and pattern (exact construction,
    equations 4a and 4b): every link at the glide angle of attack.

    Parameters
    ----------
    model : ChainModel
        With aerodynamics.
    sweep_deg : float
        Sweep of every link, deg, in (-89, 89).
    pattern : str
        Direction of links 2..n relative to link 1, one letter each from "ABab".

    Returns
    -------
    FixedPoint
        With ``family = (sweep_deg, pattern)``.

    Raises
    ------
    ModelInputError
        A bad pattern or sweep, or a model without aerodynamics.
    """
    n = model.n
    _check_pattern(pattern, n)
    if not (-89.0 < sweep_deg < 89.0):
        raise ModelInputError(f"sweep_deg must be in (-89, 89) deg, got {sweep_deg}")
    if not model.aerodynamics:
        raise ModelInputError("a glide fixed point needs aerodynamics (model built with "
                              "aerodynamics=False)")
    p = model.params
    a = glide_angle_of_attack(p.coefficient_table)
    cl, cd = p.coefficient_table.coefficients_rad(a)
    # Vertical balance of one link: 0.5 rho V^2 chord l sqrt(CL^2 + CD^2) = m_l g.
    V = np.sqrt(model.link_mass * p.gravity
                / (0.5 * p.air_density * p.chord * model.link_length * np.hypot(cl, cd)))
    vy = V * np.cos(a)
    vz = -V * np.sin(a)  # sinking (z up)
    vx = V * np.tan(np.radians(sweep_deg))
    delta = np.arctan2(vx, vy)
    directions = {"A": 0.0, "B": -2.0 * delta, "a": np.pi, "b": np.pi - 2.0 * delta}
    theta = np.array([directions[ch] for ch in pattern])
    theta = np.angle(np.exp(1j * theta))  # wrap to (-pi, pi]
    x = model.make_state(velocity=(vx, vy, vz), theta=theta)
    return _finish(model, x, family=(float(sweep_deg), pattern))


def _finish(model, x, family=None):
    M, f = mass_matrix_and_drift(model, 0.0, 0.0, x[6:9], x[9:12], x[model.slices["theta"]],
                                 np.zeros(model.n_joints))
    tau = -np.linalg.solve(model.torque_map, f[6:])
    tel = model.telemetry(x, still_air=True)
    return FixedPoint(state=x, torque=tau, angle_of_attack_deg=tel.angle_of_attack_deg,
                      sweep_deg=tel.sweep_deg, residual=float(np.max(np.abs(f[:6]))),
                      family=family)


def non_folding_patterns(n):
    """All patterns in which no link lies back on its neighbour (relative angle != pi)."""
    out = []
    for pat in itertools.product("ABab", repeat=n - 1):
        full = "A" + "".join(pat)
        ok = all(not (full[i].lower() == full[i + 1].lower() and full[i] != full[i + 1])
                 for i in range(n - 1))
        if ok:
            out.append("".join(pat))
    return out


def _unknowns(model):
    """Indices of the state that are unknown at a fixed point: v, theta (and omega_z, n=3)."""
    idx = list(range(6, 9))
    if model.n == 3:
        idx.append(11)  # yaw rate free for n = 3 (section 2.3)
    idx.extend(range(12, 12 + model.n_joints))
    return np.array(idx)


@one_blas_thread
def find_fixed_points(model, n_starts=60, seed=0, tol=1e-9):
    """Solve the fixed-point equations (4a, 4b) from random starting guesses.

    Parameters
    ----------
    model : ChainModel
        With aerodynamics.
    n_starts : int
        Number of starting guesses (Levenberg-Marquardt from each).
    seed : int
        Seed of the guesses.
    tol : float
        Largest residual of the whole-body equations accepted, N or N m.

    Returns
    -------
    list of FixedPoint
        The distinct solutions with all link angles of attack in (0, 60] deg; spurious
        roots (alpha > 60 deg: table extension; flat fall) are rejected.

    Raises
    ------
    ModelInputError
        The model has no aerodynamics or its table admits no glide.
    """
    rng = np.random.default_rng(seed)
    idx = _unknowns(model)
    x_base = model.make_state()
    nj = model.n_joints

    def residual(z):
        x = x_base.copy()
        x[idx] = z
        _, f = mass_matrix_and_drift(model, 0.0, 0.0, x[6:9], x[9:12], x[12:12 + nj],
                                     np.zeros(nj))
        return f[:6]

    V0 = family_member(model, 0.0, "A" * nj).velocity
    found = []
    for _ in range(n_starts):
        z0 = np.empty(idx.size)
        z0[:3] = V0 * rng.uniform(0.5, 1.5, 3) * rng.choice([-1, 1], 3) \
            + rng.normal(0, 1.0, 3)
        k = 3
        if model.n == 3:
            z0[3] = rng.normal(0, 1.0)
            k = 4
        z0[k:] = rng.uniform(-np.pi, np.pi, nj)
        sol = least_squares(residual, z0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                            max_nfev=4000)
        if np.max(np.abs(sol.fun)) > tol:
            continue
        x = x_base.copy()
        x[idx] = sol.x
        x[12:12 + nj] = np.angle(np.exp(1j * x[12:12 + nj]))
        fp = _finish(model, x)
        aoa = fp.angle_of_attack_deg
        if np.any(aoa <= 0.0) or np.any(aoa > MAX_FIXED_POINT_AOA_DEG):
            continue
        if any(np.allclose(fp.state, other.state, atol=1e-6) for other in found):
            continue
        found.append(fp)
    return found


def default_member(n):
    """(sweep_deg, pattern) used by ChainModel.fixed_point for n links."""
    if n in DEFAULT_FAMILY_MEMBER:
        return DEFAULT_FAMILY_MEMBER[n]
    # Other n: the C-shape of n = 3 generalised: a B run in the middle, 'a' runs at the tail.
    k = max(1, (n - 1) // 3)
    pattern = "A" * k + "B" * (n - 1 - 2 * k) + "a" * k
    return -45.0, pattern[: n - 1]


def dominant_pole(poles):
    """The pole with the largest real part (the slowest, or the most unstable, mode)."""
    poles = np.asarray(poles)
    return poles[np.argmax(poles.real)]
