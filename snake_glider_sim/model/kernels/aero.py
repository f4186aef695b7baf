"""Blade-element aerodynamics of one link and the wind at a time (compiled).

The coefficient table interpolated as in :class:`~snake_glider_sim.model.airfoil.CoefficientTable`,
the wind of :mod:`~snake_glider_sim.model.wind` from its flat array, the force and moment of
the strips of one link (equation 1 and appendix A of the paper).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import leaf


@leaf
def _interp_pair(grid, values_a, slopes_a, values_b, slopes_b, a):
    """numpy.interp of two tables on one sorted grid at ``a`` (the same formula: slope * (a -
    x_j) + f_j, clipped ends), one search for both (C_l and C_d share the grid)."""
    last = grid.size - 1
    if a <= grid[0]:
        return values_a[0], values_b[0]
    if a >= grid[last]:
        return values_a[last], values_b[last]
    lo, hi = 0, last
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if grid[mid] <= a:
            lo = mid
        else:
            hi = mid
    if a == grid[lo]:
        return values_a[lo], values_b[lo]
    d = a - grid[lo]
    return slopes_a[lo] * d + values_a[lo], slopes_b[lo] * d + values_b[lo]


@njit(cache=True)
def workspace(n):
    N = n + 5
    return (np.zeros((N, N)), np.zeros(N), np.zeros((n, 3)), np.zeros((n, 3)),
            np.zeros((n, 3)), np.zeros((3, N)), np.zeros(N))


@leaf
def _wind_inertial(wind, t):
    """(wx, wy, wz): inertial wind velocity at time ``t`` (s), m/s, from the flat encoding of
    :meth:`~snake_glider_sim.model.wind.Wind.to_array` (steady 3 floats, then 8 per gust:
    start, duration, peak, direction (3), length, encounter speed): the same arithmetic as
    Wind.velocity, the 1-cosine gust summed over the gusts."""
    wx, wy, wz = wind[0], wind[1], wind[2]
    for at in range(3, wind.size - 7, 8):
        peak = wind[at + 2]
        if peak == 0.0:
            continue
        s = (t - wind[at]) / wind[at + 1]
        if s >= 0.0 and s <= 1.0:
            w = 0.5 * peak * (1.0 - math.cos(2.0 * math.pi * s))
            wx += w * wind[at + 3]
            wy += w * wind[at + 4]
            wz += w * wind[at + 5]
    return wx, wy, wz


@leaf
def wind_body(x, t, wind):
    """Wind velocity at time ``t`` (s) in body components, ``C w(t)``, m/s (the flat
    encoding: :func:`_wind_inertial`). Still air returns zeros without touching the
    attitude."""
    wx, wy, wz = _wind_inertial(wind, t)
    if wx == 0.0 and wy == 0.0 and wz == 0.0:
        return 0.0, 0.0, 0.0
    phi, psi, chi = x[3], x[4], x[5]
    cf, sf = math.cos(phi), math.sin(phi)
    cp, sp = math.cos(psi), math.sin(psi)
    cc, sc = math.cos(chi), math.sin(chi)
    # C = Rx(phi) Ry(psi) Rz(chi) (inertial -> body), rows times w.
    bx = cp * cc * wx + cp * sc * wy - sp * wz
    by = (sf * sp * cc - cf * sc) * wx + (sf * sp * sc + cf * cc) * wy + sf * cp * wz
    bz = (cf * sp * cc + sf * sc) * wx + (cf * sp * sc - sf * cc) * wy + cf * cp * wz
    return bx, by, bz


@njit(cache=True)
def wind_velocity(wind, t):
    """Inertial wind velocity (3,), m/s, at time ``t`` from the flat encoding (the kernels'
    statement of Wind.velocity; tested equal)."""
    out = np.zeros(3)
    out[0], out[1], out[2] = _wind_inertial(wind, t)
    return out


@leaf
def link_aero(p, vGx, vGy, vGz, wjx, wjy, wjz, ex, ey, cx, cy):
    """Blade elements of one link (section 2.1, eq. 1), body frame: the summed strip force
    (sFx, sFy, sFz), N, and the sum of eta times it (tFx, tFy, tFz), N m, from the centre
    velocity v_G and angular velocity w_j of the link; strip velocity v_G + eta (w_j x e_j)."""
    rx = wjy * 0.0 - wjz * ey
    ry = wjz * ex - wjx * 0.0
    rz = wjx * ey - wjy * ex
    sFx, sFy, sFz = 0.0, 0.0, 0.0
    tFx, tFy, tFz = 0.0, 0.0, 0.0
    for s_i in range(p.strip_offsets.size):
        eta = p.strip_offsets[s_i]
        Ux = vGx + eta * rx
        Uy = vGy + eta * ry
        Uz = vGz + eta * rz
        u_c = Ux * cx + Uy * cy
        u_b = Uz
        speed = math.sqrt(u_c * u_c + u_b * u_b)
        alpha = math.atan2(-u_b, abs(u_c))
        cl, cd = _interp_pair(p.grid, p.cl, p.cl_slope, p.cd, p.cd_slope, alpha)
        sign = 1.0 if u_c >= 0.0 else -1.0
        k = p.strip_k * speed
        F_c = k * (-sign * cl * u_b - cd * u_c)
        F_b = k * (cl * abs(u_c) - cd * u_b)
        sx_ = F_c * cx
        sy_ = F_c * cy
        sFx += sx_
        sFy += sy_
        sFz += F_b
        tFx += eta * sx_
        tFy += eta * sy_
        tFz += eta * F_b
    return sFx, sFy, sFz, tFx, tFy, tFz
