"""Aerodynamics of the links by blade elements (section 2.1, equation 1), NumPy reference.

Midpoint rule over ``Parameters.n_strips`` strips per link; each strip uses its own velocity
(body velocity, rotation and shape rates included, relative to the air), only the
span-normal velocity makes force (simple sweep theory, eq. 1: ``F = F_perp cos^2(sweep)``),
no span-wise force, no interaction between links. The angle of attack is measured in the
chord-normal plane, ``alpha = atan2(-u_b, |u_c|)``, flow from the other side of the chord
being the mirror case (the cross-section is left/right symmetric). The compiled statement is
:mod:`.kernels.aero`.
"""
from __future__ import annotations

import numpy as np

from .frames import cross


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


def strip_forces(model, e, c, vG, wj):
    """Blade-element forces on every strip of every link, (n, n_strips, 3) body frame, N.

    ``e``, ``c``: (n, 3) span and chord unit vectors; ``vG``: (n, 3) link-centre velocities
    relative to the air, m/s; ``wj``: (n, 3) link angular velocities, rad/s (body frame).
    """
    p = model.params
    eta = model.strip_offsets
    # Strip velocity: v_G + omega_j x (eta e_j).
    U = vG[:, None, :] + eta[None, :, None] * cross(wj, e)[:, None, :]
    u_c = np.einsum("jka,ja->jk", U, c)
    u_b = U[:, :, 2]
    F_c, F_b = blade_element_forces(p, model.strip_width, u_c, u_b)
    F = F_c[:, :, None] * c[:, None, :]
    F[:, :, 2] += F_b
    return F


def link_aerodynamics(model, e, c, vG, wj):
    """Aerodynamic force (N) and moment about the link centre (N m) on each link, (n, 3) each,
    body frame, from the strips of :func:`strip_forces` (same arguments)."""
    F = strip_forces(model, e, c, vG, wj)
    F_link = F.sum(axis=1)
    T_link = cross(e, np.einsum("k,jka->ja", model.strip_offsets, F))
    return F_link, T_link
