"""The plant description: every constant of the n-chain that the equations use, computed once.

Both statements of the equations take their numbers from here: the NumPy reference
(:class:`~snake_glider_sim.model.chain.ChainModel`, the readable one and the tests' oracle) and
the compiled kernels (:mod:`.kernels`). This module imports neither of them, so neither imports the
other to get its constants (chain imports fast to dispatch; fast imports only this module).

Jafari et al. 2017, section 2.1: n identical links of mass m = M / n and length l = L / n,
each a uniform solid box l x chord x depth; blade elements with the midpoint rule over
``n_strips`` strips per link (eq. 1).
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from .errors import ModelInputError
from .parameters import Parameters

#: The constants in the form the compiled kernels take (a namedtuple of floats, ints and
#: contiguous float64 arrays, which Numba compiles against). Units: SI.
Plant = namedtuple("Plant", [
    "n",              # number of links
    "link_mass",      # m = M / n, kg
    "link_length",    # l = L / n, m
    "inertia",        # (3,) principal moments about (e, c, z) at the link centre, kg m^2
    "gravity",        # g, m/s^2
    "W",              # (n, n-1) d(centre of link j)/d(theta_{k+2}) = W[j, k] c_{k+1}, m
    "torque_map",     # (n-1, n-1) D = L^T: generalised forces of theta = D tau (eq. 2)
    "aerodynamics",   # bool: False is the vacuum case
    "strip_offsets",  # (n_strips,) strip midpoints from the link centre along e_j, m
    "strip_k",        # 0.5 rho chord ds: dynamic pressure x strip area per |U_perp|^2, kg/m
    "grid", "cl", "cl_slope", "cd", "cd_slope",  # C_L, C_D tables on the alpha grid (rad)
])


#: Largest chain ChainModel builds (links). Memory and time grow with n^2 (the (n, n-1) shape
#: Jacobian; one right-hand side call at n = 1000 takes about a second); the ROS nodes accept
#: 2..100 (ros.names.MAX_LINKS), bag files up to 1000.
MAX_LINKS = 1000


def check_links(n_links):
    """n_links as an int, or ModelInputError (a chain needs at least one joint)."""
    if isinstance(n_links, bool) or not isinstance(n_links, (int, np.integer)):
        raise ModelInputError(f"n_links must be an integer >= 2, got {n_links!r}")
    if n_links < 2:
        raise ModelInputError(f"n_links must be >= 2 (a chain needs a joint), got {n_links}")
    return int(n_links)


def link_inertia(mass_kg, length_m, chord_m, depth_m):
    """Principal moments (kg m^2) of a uniform solid box about its centre, along the span
    axis e, the chord axis c and the plane normal z."""
    m, l = mass_kg, length_m
    return np.array([
        m * (chord_m ** 2 + depth_m ** 2) / 12.0,   # about the span axis e
        m * (l ** 2 + depth_m ** 2) / 12.0,         # about the chord axis c
        m * (l ** 2 + chord_m ** 2) / 12.0,         # about the plane normal z
    ])


def centre_shape_jacobian(n, length_m):
    """W (n, n-1): d(centre of link j)/d(theta_{k+2}) = W[j, k] c_{k+1} (0-based links).

    A link's centre moves with the angles of the links ahead of it (whole length) and its own
    (half length); theta_1 = 0 is not a coordinate."""
    W = np.zeros((n, n - 1))
    for j in range(n):
        for k in range(n - 1):
            link_k = k + 1
            if link_k < j:
                W[j, k] = -length_m
            elif link_k == j:
                W[j, k] = -length_m / 2.0
    return W


def joint_matrix(n):
    """L (n-1, n-1): joint angles q = L theta, q_1 = theta_2, q_k = theta_{k+1} - theta_k."""
    return np.eye(n - 1) - np.eye(n - 1, k=-1)


def reduced_indices(n):
    """Indices of the reduced state of the linearisation (eq. 5): position and chi dropped."""
    return np.ascontiguousarray(np.r_[3, 4, 6:12 + 2 * (n - 1)], dtype=np.int64)


def strip_offsets(length_m, n_strips):
    """(strip width, m; strip midpoints measured from the link centre along e_j, m)."""
    width = length_m / n_strips
    return width, length_m / 2.0 - (np.arange(n_strips) + 0.5) * width


def describe(n_links, params=None, aerodynamics=True):
    """The :class:`Plant` of an n-chain with ``params`` (defaults: :class:`Parameters`)."""
    n = check_links(n_links)
    if params is None:
        params = Parameters()
    if not isinstance(params, Parameters):
        raise ModelInputError(f"params must be a Parameters object, got {type(params).__name__}")
    p = params
    m = p.total_mass / n
    l = p.total_length / n
    width, offsets = strip_offsets(l, p.n_strips)
    table = p.coefficient_table
    grid, cl, cd = table._grid_rad, table._cl_grid, table._cd_grid
    dg = np.diff(grid)

    def f64(a):
        return np.ascontiguousarray(a, dtype=np.float64)

    return Plant(
        n=n, link_mass=float(m), link_length=float(l),
        inertia=f64(link_inertia(m, l, p.chord, p.depth)), gravity=float(p.gravity),
        W=f64(centre_shape_jacobian(n, l)), torque_map=f64(joint_matrix(n).T),
        aerodynamics=bool(aerodynamics), strip_offsets=f64(offsets),
        strip_k=float(0.5 * p.air_density * p.chord * width),
        grid=f64(grid), cl=f64(cl), cl_slope=f64(np.diff(cl) / dg),
        cd=f64(cd), cd_slope=f64(np.diff(cd) / dg),
    )
