"""The fast path: the n-chain's right-hand side and a batch integrator compiled with Numba.

Same equations as the reference implementation (:meth:`ChainModel._terms`, NumPy, kept as the
readable statement of the physics and as the oracle of the tests), written as loops over
links and strips so that Numba compiles them to machine code. The tests hold the two equal to
round-off (about 1e-12 relative) on random states, with and without aerodynamics, in torque
and prescribed-shape mode.

The integrator is Dormand-Prince 5(4) with the step-size control, initial step, dense output
and event location of :func:`scipy.integrate.solve_ivp` (``method="RK45"``), so a trajectory
agrees with the scipy one to round-off growth along the trajectory, not to a looser integrator
tolerance. Each trajectory of a batch has its own step size and stops at its own divergence
event (|phi| or |psi| reaches the limit, section 3); a batch is spread over all cores
(``numba.prange``, one trajectory per work item).

Controllers inside the compiled loop are the paper's: the affine LQR law with torque
undulation, ``tau = tau_e - K (x_r - x_r,e) + a sin(Omega_u t)`` (equations 5 and 6; zero K
and a give the passive chain), and the travelling-wave gait of equation (7) in
prescribed-shape mode. Anything else goes through :func:`~snake_glider_sim.model.simulate`
with a Python controller (still using the compiled right-hand side).

The constants come from :mod:`.plant` (the one description both statements of the equations
use); this module imports nothing else of the model, so the reference never needs the compiled
path to build itself.

Wind (:mod:`.wind`): every kernel of the right-hand side takes the time ``t`` and the wind as
a flat float64 array (:meth:`~snake_glider_sim.model.wind.Wind.to_array`) or ``None`` for
still air; the aerodynamics use the strip velocity minus ``C w(t)``. ``None`` compiles a
specialisation of its own in which the wind code is pruned away (Numba drops ``if wind is
not None`` branches at typing), so still air runs the windless arithmetic (an all-zero array
gives the same numbers, with the wind code run). The compiled torque law sees the body velocity
relative to the air (``Control.air_feedback``, the default; see simulate's ``feedback``).

Also here: the fixed-step classical RK4 of the ROS simulator, one whole publish period (any
number of substeps) per call (:func:`rk4_period_torque`, :func:`rk4_period_prescribed`).

Compiled code is cached on disk (``cache=True``, next to this file); ``python -m
snake_glider_sim.model.fast`` compiles everything once (``make setup`` runs it).
"""
from __future__ import annotations

import math
import os
from collections import namedtuple

import numba
import numpy as np
from numba import njit, prange

from .plant import Plant, describe, reduced_indices  # noqa: F401  (Plant: the kernels' input)

# ---------------------------------------------------------------------------- kernels
@njit(cache=True)
def _interp(grid, values, slopes, a):
    """numpy.interp on a sorted grid (same formula: slope * (a - x_j) + f_j, clipped ends)."""
    last = grid.size - 1
    if a <= grid[0]:
        return values[0]
    if a >= grid[last]:
        return values[last]
    lo, hi = 0, last
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if grid[mid] <= a:
            lo = mid
        else:
            hi = mid
    if a == grid[lo]:
        return values[lo]
    return slopes[lo] * (a - grid[lo]) + values[lo]


@njit(cache=True)
def _workspace(n):
    N = n + 5
    return (np.zeros((N, N)), np.zeros(N), np.zeros((n, 3)), np.zeros((n, 3)),
            np.zeros((n, 3)), np.zeros((3, N)), np.zeros(N))


@njit(cache=True)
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


@njit(cache=True)
def _wind_body(x, t, wind):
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


@njit(cache=True)
def _link_aero(p, vGx, vGy, vGz, wjx, wjy, wjz, ex, ey, cx, cy):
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
        cl = _interp(p.grid, p.cl, p.cl_slope, alpha)
        cd = _interp(p.grid, p.cd, p.cd_slope, alpha)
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


@njit(cache=True)
def _mass_and_drift(p, x, ws, t, wind):
    """Fill M (N x N) and f (N) of equation (2), joint torques excluded (cf. ChainModel._terms),
    at time ``t`` (s) in the wind ``wind`` (flat encoding; the aerodynamics see the velocity
    relative to the air, the inertia terms the inertial one)."""
    M, f, e, c, G, J, _ = ws
    n = p.n
    nj = n - 1
    N = n + 5
    m = p.link_mass
    l = p.link_length
    Ie, Ic, Ib = p.inertia[0], p.inertia[1], p.inertia[2]
    W = p.W
    phi, psi = x[3], x[4]
    vx, vy, vz = x[6], x[7], x[8]
    wx, wy, wz = x[9], x[10], x[11]

    # Shape geometry: e_j, c_j, link centres G_j (head at the origin, links in the x-y plane).
    sx, sy = 0.0, 0.0  # cumulative sum of e_i over the links ahead of link j
    for j in range(n):
        th = 0.0 if j == 0 else x[12 + j - 1]
        ct, st = math.cos(th), math.sin(th)
        e[j, 0], e[j, 1], e[j, 2] = ct, st, 0.0
        c[j, 0], c[j, 1], c[j, 2] = -st, ct, 0.0
        G[j, 0] = -l * sx - 0.5 * l * ct
        G[j, 1] = -l * sy - 0.5 * l * st
        G[j, 2] = 0.0
        sx += ct
        sy += st

    wbx, wby, wbz = 0.0, 0.0, 0.0
    if wind is not None:
        if p.aerodynamics:
            wbx, wby, wbz = _wind_body(x, t, wind)
    cp = math.cos(psi)
    gbx = p.gravity * math.sin(psi)
    gby = p.gravity * (-math.sin(phi) * cp)
    gbz = p.gravity * (-math.cos(phi) * cp)

    for i in range(N):
        f[i] = 0.0
        for k in range(N):
            M[i, k] = 0.0

    for j in range(n):
        ex, ey = e[j, 0], e[j, 1]
        cx, cy = c[j, 0], c[j, 1]
        Gx, Gy, Gz = G[j, 0], G[j, 1], G[j, 2]
        thd_j = 0.0 if j == 0 else x[12 + nj + j - 1]
        # Partial velocities of the link centre: J = [I, -skew(G), W c] (active columns only).
        ncol = 6 + min(j, nj)
        for a in range(3):
            for k in range(ncol):
                J[a, k] = 0.0
        J[0, 0] = 1.0
        J[1, 1] = 1.0
        J[2, 2] = 1.0
        J[0, 4], J[0, 5] = Gz, -Gy
        J[1, 3], J[1, 5] = -Gz, Gx
        J[2, 3], J[2, 4] = Gy, -Gx
        # Centre velocity rate from the shape, Gdot = sum_k W[j,k] thd_k c_{k+1}, and the
        # centripetal part -sum_k W[j,k] thd_k^2 e_{k+1}.
        gdx, gdy, gdz = 0.0, 0.0, 0.0
        cex, cey, cez = 0.0, 0.0, 0.0
        for k in range(6, ncol):
            w = W[j, k - 6]
            J[0, k] = w * c[k - 5, 0]
            J[1, k] = w * c[k - 5, 1]
            J[2, k] = w * c[k - 5, 2]
            td = x[12 + nj + k - 6]
            gdx += w * td * c[k - 5, 0]
            gdy += w * td * c[k - 5, 1]
            gdz += w * td * c[k - 5, 2]
            cex -= w * td * td * e[k - 5, 0]
            cey -= w * td * td * e[k - 5, 1]
            cez -= w * td * td * e[k - 5, 2]
        # Link inertia about its centre: Ie e e^T + Ic c c^T + Ib z z^T (body frame).
        I00 = Ie * ex * ex + Ic * cx * cx
        I01 = Ie * ex * ey + Ic * cx * cy
        I11 = Ie * ey * ey + Ic * cy * cy
        I22 = Ib
        # M += m J^T J + Jw^T I Jw (Jw: identity on omega, z on this link's shape rate).
        for a in range(ncol):
            for b in range(a, ncol):
                s = J[0, a] * J[0, b] + J[1, a] * J[1, b] + J[2, a] * J[2, b]
                M[a, b] += m * s
        M[3, 3] += I00
        M[3, 4] += I01
        M[4, 4] += I11
        M[5, 5] += I22
        if j > 0:
            kk = 6 + j - 1
            M[5, kk] += I22
            M[kk, kk] += I22

        # Velocities (body components): v_G = v + omega x G + Gdot, w_j = omega + thd_j z.
        vGx = vx + (wy * Gz - wz * Gy) + gdx
        vGy = vy + (wz * Gx - wx * Gz) + gdy
        vGz = vz + (wx * Gy - wy * Gx) + gdz
        wjx, wjy, wjz = wx, wy, wz + thd_j
        # Velocity-product accelerations: omega x Gdot + centripetal + omega x v_G.
        ax = (wy * gdz - wz * gdy) + cex + (wy * vGz - wz * vGy)
        ay = (wz * gdx - wx * gdz) + cey + (wz * vGx - wx * vGz)
        az = (wx * gdy - wy * gdx) + cez + (wx * vGy - wy * vGx)
        # alpha_vp = omega x (thd_j z); moment = -I alpha_vp - w_j x (I w_j).
        avx, avy = wy * thd_j, -wx * thd_j
        Iwx = I00 * wjx + I01 * wjy
        Iwy = I01 * wjx + I11 * wjy
        Iwz = I22 * wjz
        mx = -(I00 * avx + I01 * avy) - (wjy * Iwz - wjz * Iwy)
        my = -(I01 * avx + I11 * avy) - (wjz * Iwx - wjx * Iwz)
        mz = -(wjx * Iwy - wjy * Iwx)
        Fx = m * (gbx - ax)
        Fy = m * (gby - ay)
        Fz = m * (gbz - az)
        if p.aerodynamics:
            # Relative to the air: v_G - C w(t) (uniform wind: the same for every strip).
            sFx, sFy, sFz, tFx, tFy, tFz = _link_aero(p, vGx - wbx, vGy - wby, vGz - wbz,
                                                      wjx, wjy, wjz, ex, ey, cx, cy)
            Fx += sFx
            Fy += sFy
            Fz += sFz
            # Moment about the link centre: e_j x sum(eta F).
            mx += ey * tFz
            my += -ex * tFz
            mz += ex * tFy - ey * tFx
        # f += J^T F + Jw^T moment.
        for a in range(ncol):
            f[a] += J[0, a] * Fx + J[1, a] * Fy + J[2, a] * Fz
        f[3] += mx
        f[4] += my
        f[5] += mz
        if j > 0:
            f[6 + j - 1] += mz
    for a in range(N):
        for b in range(a):
            M[a, b] = M[b, a]


@njit(cache=True)
def _cholesky_solve(M, rhs, size, out):
    """Solve M[:size, :size] out = rhs (M symmetric positive definite; M is overwritten)."""
    for i in range(size):
        for k in range(i):
            s = M[i, k]
            for q in range(k):
                s -= M[i, q] * M[k, q]
            M[i, k] = s / M[k, k]
        s = M[i, i]
        for q in range(i):
            s -= M[i, q] * M[i, q]
        M[i, i] = math.sqrt(s)
    for i in range(size):
        s = rhs[i]
        for q in range(i):
            s -= M[i, q] * out[q]
        out[i] = s / M[i, i]
    for i in range(size - 1, -1, -1):
        s = out[i]
        for q in range(i + 1, size):
            s -= M[q, i] * out[q]
        out[i] = s / M[i, i]


@njit(cache=True)
def _kinematic_rates(x, dx):
    """dr/dt = C^T v (C = Rx(phi) Ry(psi) Rz(chi)) and the Euler-angle rates, eq. (3)."""
    phi, psi, chi = x[3], x[4], x[5]
    cf, sf = math.cos(phi), math.sin(phi)
    cp, sp = math.cos(psi), math.sin(psi)
    cc, sc = math.cos(chi), math.sin(chi)
    v0, v1, v2 = x[6], x[7], x[8]
    dx[0] = cp * cc * v0 + (sf * sp * cc - cf * sc) * v1 + (cf * sp * cc + sf * sc) * v2
    dx[1] = cp * sc * v0 + (sf * sp * sc + cf * cc) * v1 + (cf * sp * sc - sf * cc) * v2
    dx[2] = -sp * v0 + sf * cp * v1 + cf * cp * v2
    p_, q_, r_ = x[9], x[10], x[11]
    qr = q_ * sf + r_ * cf
    dx[3] = p_ + qr * math.tan(psi)
    dx[4] = q_ * cf - r_ * sf
    dx[5] = qr / cp


@njit(cache=True)
def _rhs_torque(p, x, tau, dx, ws, t, wind):
    """dx/dt in torque mode (equations 2 and 3) at time t (s) in the wind ``wind``."""
    M, f, _, _, _, _, u = ws
    n = p.n
    nj = n - 1
    _mass_and_drift(p, x, ws, t, wind)
    D = p.torque_map
    for k in range(nj):
        s = 0.0
        for q in range(nj):
            s += D[k, q] * tau[q]
        f[6 + k] += s
    N = n + 5
    _cholesky_solve(M, f, N, u)
    _kinematic_rates(x, dx)
    for i in range(6):
        dx[6 + i] = u[i]
    for k in range(nj):
        dx[12 + k] = x[12 + nj + k]
        dx[12 + nj + k] = u[6 + k]


@njit(cache=True)
def _rhs_prescribed(p, x, theta_ddot, dx, ws, t, wind):
    """dx/dt with the shape prescribed: M11 d(v, omega)/dt = f1 - M12 theta_ddot (eq. 8, 10),
    at time t (s) in the wind ``wind``."""
    M, f, _, _, _, _, u = ws
    nj = p.n - 1
    _mass_and_drift(p, x, ws, t, wind)
    for i in range(6):
        s = f[i]
        for k in range(nj):
            s -= M[i, 6 + k] * theta_ddot[k]
        f[i] = s
    _cholesky_solve(M, f, 6, u)
    _kinematic_rates(x, dx)
    for i in range(6):
        dx[6 + i] = u[i]
    for k in range(nj):
        dx[12 + k] = x[12 + nj + k]
        dx[12 + nj + k] = theta_ddot[k]


@njit(cache=True)
def rhs_torque(p, x, tau, t, wind):
    """dx/dt for one state in torque mode at time ``t`` (s) in the wind ``wind`` (flat
    encoding, Wind.to_array; still air: np.zeros(3)). No checks; see ChainModel.derivatives."""
    dx = np.empty_like(x)
    _rhs_torque(p, x, tau, dx, _workspace(p.n), t, wind)
    return dx


@njit(cache=True)
def rhs_prescribed(p, x, theta_ddot, t, wind):
    """dx/dt for one state with the shape prescribed, at time t in the wind (no checks)."""
    dx = np.empty_like(x)
    _rhs_prescribed(p, x, theta_ddot, dx, _workspace(p.n), t, wind)
    return dx


@njit(cache=True)
def rhs_torque_batch_wind(p, X, T, t, wind):
    """dX/dt for a batch of states X (B, S) and torques T (B, n-1) at time t (s) in one wind
    (flat encoding), one core."""
    out = np.empty_like(X)
    ws = _workspace(p.n)
    for b in range(X.shape[0]):
        _rhs_torque(p, X[b], T[b], out[b], ws, t, wind)
    return out


@njit(cache=True)
def rhs_torque_batch(p, X, T):
    """dX/dt for a batch of states X (B, S) and torques T (B, n-1) in still air, one core: the
    cost of an evaluation inside compiled code, without the Python call (the benchmark's
    figure)."""
    return rhs_torque_batch_wind(p, X, T, 0.0, None)


@njit(cache=True)
def prescribed_torque(p, x, theta_ddot):
    """Joint torques (N m) that realise ``theta_ddot`` at state ``x`` in still air (see
    :func:`prescribed_torque_wind`). No checks."""
    return prescribed_torque_wind(p, x, theta_ddot, 0.0, None)


@njit(cache=True)
def prescribed_torque_wind(p, x, theta_ddot, t, wind):
    """Joint torques (N m) that realise ``theta_ddot`` at state ``x`` at time t (s) in the
    wind (inverse dynamics of eq. 2 with eq. 8: M11 a = f1 - M12 theta_ddot, then
    D tau = M21 a + M22 theta_ddot - f2); cf. ChainModel.prescribed_torque. No checks."""
    ws = _workspace(p.n)
    M, f, _, _, _, _, u = ws
    nj = p.n - 1
    _mass_and_drift(p, x, ws, t, wind)
    M0 = M.copy()  # (the Cholesky solve overwrites M)
    rhs = np.empty(6)
    for i in range(6):
        s = f[i]
        for k in range(nj):
            s -= M[i, 6 + k] * theta_ddot[k]
        rhs[i] = s
    _cholesky_solve(M, rhs, 6, u)
    gen = np.empty(nj)
    for k in range(nj):
        s = -f[6 + k]
        for i in range(6):
            s += M0[6 + k, i] * u[i]
        for q in range(nj):
            s += M0[6 + k, 6 + q] * theta_ddot[q]
        gen[k] = s
    return np.linalg.solve(p.torque_map, gen)


def output_layout(n_links):
    """Slices of the vector :func:`outputs` fills, in the order of the ChainState fields."""
    n, nj = n_links, n_links - 1
    sizes = (("head_position", 3), ("orientation", 4), ("euler", 3), ("roll_pitch_yaw", 3),
             ("head_velocity", 3), ("angular_velocity", 3), ("com_velocity", 3),
             ("shape_angle", nj), ("shape_rate", nj), ("joint_position", nj),
             ("joint_velocity", nj), ("joint_effort", nj), ("link_points", 3 * (n + 1)),
             ("angle_of_attack", n), ("sweep", n), ("aero_force", 3 * n))
    out, at = {}, 0
    for name, size in sizes:
        out[name] = slice(at, at + size)
        at += size
    return out


@njit(cache=True)
def outputs(p, x, effort, out):
    """:func:`outputs_wind` in still air (the layout and meaning of ``out`` are there)."""
    return outputs_wind(p, x, effort, out, 0.0, None)


@njit(cache=True)
def outputs_wind(p, x, effort, out, t, wind):
    """What a state message carries, computed in one call (cf. ChainModel.telemetry, the
    reference, which the tests hold this equal to): into ``out`` (layout
    :func:`output_layout`): head position (m), orientation quaternion (x, y, z, w) of link 1,
    Euler angles, roll-pitch-yaw of the velocity-aligned frame (sec. 2.5), head velocity and
    angular velocity (body), centre-of-mass velocity (inertial), shape angles and rates,
    joint angles and rates (q = L theta), ``effort`` (N m, copied), the n+1 joint positions
    (inertial), angle of attack and sweep at each link centre (rad) and the aerodynamic force
    on each link (inertial, N). Angles in radians. Returns False if any number is not finite
    (``out`` is then not to be published). At time ``t`` (s) in the wind ``wind`` (flat
    encoding, or None for still air): angle of attack, sweep and aerodynamic force use the velocity relative to the
    air; the velocities reported stay inertial."""
    n = p.n
    nj = n - 1
    l = p.link_length
    W = p.W
    phi, psi, chi = x[3], x[4], x[5]
    cf, sf = math.cos(phi), math.sin(phi)
    cp, sp = math.cos(psi), math.sin(psi)
    cc, sc = math.cos(chi), math.sin(chi)
    # C = Rx(phi) Ry(psi) Rz(chi) (inertial -> body); R = C^T (inertial from body).
    C = np.empty((3, 3))
    C[0, 0], C[0, 1], C[0, 2] = cp * cc, cp * sc, -sp
    C[1, 0], C[1, 1], C[1, 2] = sf * sp * cc - cf * sc, sf * sp * sc + cf * cc, sf * cp
    C[2, 0], C[2, 1], C[2, 2] = cf * sp * cc + sf * sc, cf * sp * sc - sf * cc, cf * cp
    vx, vy, vz = x[6], x[7], x[8]
    wx, wy, wz = x[9], x[10], x[11]
    o_pts = 22 + 5 * nj
    o_aoa = o_pts + 3 * (n + 1)
    o_sw = o_aoa + n
    o_F = o_sw + n
    wbx, wby, wbz = 0.0, 0.0, 0.0
    if wind is not None:
        wbx, wby, wbz = _wind_body(x, t, wind)
    for i in range(3):
        out[i] = x[i]
        out[7 + i] = x[3 + i]
        out[13 + i] = x[6 + i]
        out[16 + i] = x[9 + i]
    for k in range(nj):
        out[22 + k] = x[12 + k]
        out[22 + nj + k] = x[12 + nj + k]
        prev, prevd = (0.0, 0.0) if k == 0 else (x[12 + k - 1], x[12 + nj + k - 1])
        out[22 + 2 * nj + k] = x[12 + k] - prev
        out[22 + 3 * nj + k] = x[12 + nj + k] - prevd
        out[22 + 4 * nj + k] = effort[k]
    # Link geometry and velocities, link by link (as in _mass_and_drift).
    jx, jy = 0.0, 0.0          # joint j (head end of link j), body frame
    for i in range(3):
        out[o_pts + i] = x[i]
    comx, comy = 0.0, 0.0
    vcx, vcy, vcz = 0.0, 0.0, 0.0
    for j in range(n):
        th = 0.0 if j == 0 else x[12 + j - 1]
        thd_j = 0.0 if j == 0 else x[12 + nj + j - 1]
        ex, ey = math.cos(th), math.sin(th)
        cx, cy = -ey, ex
        Gx, Gy = jx - 0.5 * l * ex, jy - 0.5 * l * ey
        jx, jy = jx - l * ex, jy - l * ey
        for i in range(3):  # joint j+1, inertial: r + R (jx, jy, 0)
            out[o_pts + 3 * (j + 1) + i] = x[i] + C[0, i] * jx + C[1, i] * jy
        gdx, gdy = 0.0, 0.0
        for k in range(min(j, nj)):
            w = W[j, k] * x[12 + nj + k]
            gdx += w * -math.sin(x[12 + k])
            gdy += w * math.cos(x[12 + k])
        # v_G = v + omega x G + Gdot (G_z = 0), w_j = omega + thd_j z.
        vGx = vx + (-wz * Gy) + gdx
        vGy = vy + (wz * Gx) + gdy
        vGz = vz + (wx * Gy - wy * Gx)
        comx += Gx
        comy += Gy
        vcx += vGx
        vcy += vGy
        vcz += vGz
        # Relative to the air.
        aGx, aGy, aGz = vGx - wbx, vGy - wby, vGz - wbz
        u_c = aGx * cx + aGy * cy
        u_b = aGz
        speed = math.sqrt(aGx * aGx + aGy * aGy + aGz * aGz)
        perp = math.sqrt(u_c * u_c + u_b * u_b)
        out[o_aoa + j] = math.atan2(-u_b, abs(u_c))
        ratio = perp / speed if speed > 0 else 1.0
        out[o_sw + j] = math.acos(min(1.0, max(0.0, ratio)))
        Fx, Fy, Fz = 0.0, 0.0, 0.0
        if p.aerodynamics:
            Fx, Fy, Fz, _, _, _ = _link_aero(p, aGx, aGy, aGz, wx, wy, wz + thd_j,
                                             ex, ey, cx, cy)
        for i in range(3):  # F inertial = R F = C^T F
            out[o_F + 3 * j + i] = C[0, i] * Fx + C[1, i] * Fy + C[2, i] * Fz
    vcx, vcy, vcz = vcx / n, vcy / n, vcz / n
    vc = np.empty(3)
    for i in range(3):
        vc[i] = C[0, i] * vcx + C[1, i] * vcy + C[2, i] * vcz
        out[19 + i] = vc[i]
    # Orientation quaternion of R = C^T (Shepperd's method, w >= 0): R[a, b] = C[b, a].
    r00, r11, r22 = C[0, 0], C[1, 1], C[2, 2]
    tr = r00 + r11 + r22
    if tr > max(r00, r11, r22):
        w = 0.5 * math.sqrt(1.0 + tr)
        q0, q1, q2, q3 = (C[1, 2] - C[2, 1]) / (4 * w), (C[2, 0] - C[0, 2]) / (4 * w), \
            (C[0, 1] - C[1, 0]) / (4 * w), w
    elif r00 >= r11 and r00 >= r22:
        a = 0.5 * math.sqrt(1.0 + r00 - r11 - r22)
        q0, q1, q2, q3 = a, (C[1, 0] + C[0, 1]) / (4 * a), (C[2, 0] + C[0, 2]) / (4 * a), \
            (C[1, 2] - C[2, 1]) / (4 * a)
    elif r11 >= r22:
        a = 0.5 * math.sqrt(1.0 - r00 + r11 - r22)
        q0, q1, q2, q3 = (C[1, 0] + C[0, 1]) / (4 * a), a, (C[2, 1] + C[1, 2]) / (4 * a), \
            (C[2, 0] - C[0, 2]) / (4 * a)
    else:
        a = 0.5 * math.sqrt(1.0 - r00 - r11 + r22)
        q0, q1, q2, q3 = (C[2, 0] + C[0, 2]) / (4 * a), (C[2, 1] + C[1, 2]) / (4 * a), a, \
            (C[0, 1] - C[1, 0]) / (4 * a)
    qn = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    sg = 1.0 if q3 >= 0 else -1.0
    out[3], out[4], out[5], out[6] = sg * q0 / qn, sg * q1 / qn, sg * q2 / qn, sg * q3 / qn
    # Velocity-aligned frame (sec. 2.5, fig. 1B): z' = body z, x' = CoM velocity minus its
    # z' part (body x for a flat fall), y' = z' x x'; its 3-2-1 angles.
    zx, zy, zz = C[2, 0], C[2, 1], C[2, 2]
    d = vc[0] * zx + vc[1] * zy + vc[2] * zz
    ax, ay, az = vc[0] - d * zx, vc[1] - d * zy, vc[2] - d * zz
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    vnorm = math.sqrt(vc[0] * vc[0] + vc[1] * vc[1] + vc[2] * vc[2])
    if norm < 1e-9 * max(1.0, vnorm):
        ax, ay, az = C[0, 0], C[0, 1], C[0, 2]
    else:
        ax, ay, az = ax / norm, ay / norm, az / norm
    by = zx * ay - zy * ax  # (y')_z = (z' x x')_z
    out[10] = math.atan2(by, zz)
    out[11] = -math.asin(min(1.0, max(-1.0, az)))
    out[12] = math.atan2(ay, ax)
    for i in range(out.size):
        if not math.isfinite(out[i]):
            return False
    return True


# ---------------------------------------------------------------------------- controllers
# Parameters of the compiled controllers, one row per trajectory where they differ.
Control = namedtuple("Control", [
    "mode",          # 0: affine torque law (LQR + undulation, eq. 5/6); 1: travelling wave (eq. 7)
    "K", "reduced_indices", "xr_e", "tau_e",   # eq. (5): tau_e - K (x_r - x_r,e)
    "amplitude",     # (B, n-1): alpha_u h, N m, of eq. (6)
    "omega",         # (B,): Omega_u, rad/s (torque undulation or gait)
    "wave_A", "wave_phase", "wave_link1",      # eq. (7): A, 2 pi j / n (j = 1..n), link 1 too
    "wind",          # (B, L): each trajectory's wind, flat encoding (Wind.to_array, zero-
                     # padded), or None: still air for all (the pruned specialisation)
    "air_feedback",  # bool: the torque law sees the body velocity relative to the air
])


@njit(cache=True)
def _torque(ctl, b, t, x, tau):
    nj = tau.size
    idx = ctl.reduced_indices
    st = 0.0
    if ctl.omega[b] != 0.0:
        st = math.sin(ctl.omega[b] * t)
    for k in range(nj):
        s = 0.0
        for q in range(idx.size):
            s += ctl.K[k, q] * (x[idx[q]] - ctl.xr_e[q])
        tau[k] = ctl.tau_e[k] - s + ctl.amplitude[b, k] * st


@njit(cache=True)
def _wave(ctl, b, t, nj, th, thd, thdd):
    """Travelling wave of equation (7) and its derivatives (theta_j for j = 2..n)."""
    A = ctl.wave_A
    w = ctl.omega[b]
    ph = ctl.wave_phase
    p0, v0, a0 = 0.0, 0.0, 0.0
    if ctl.wave_link1:
        arg = ph[0] - w * t
        p0, v0, a0 = A * math.cos(arg), A * w * math.sin(arg), -A * w * w * math.cos(arg)
    for k in range(nj):
        arg = ph[k + 1] - w * t
        th[k] = A * math.cos(arg) - p0
        thd[k] = A * w * math.sin(arg) - v0
        thdd[k] = -A * w * w * math.cos(arg) - a0


@njit(cache=True)
def _wind_row(winds, b):
    """Row b of the per-trajectory winds, or None (still air for the whole batch)."""
    if winds is None:
        return None
    return winds[b]


@njit(cache=True)
def _air_feedback_state(y, t, wind, ybuf):
    """ybuf = y with v - C w(t); False (ybuf untouched) when no air moves at t."""
    if wind is None:
        return False
    wbx, wby, wbz = _wind_body(y, t, wind)
    if wbx == 0.0 and wby == 0.0 and wbz == 0.0:
        return False
    for i in range(y.size):
        ybuf[i] = y[i]
    ybuf[6] -= wbx
    ybuf[7] -= wby
    ybuf[8] -= wbz
    return True


@njit(cache=True)
def _f(p, ctl, b, t, y, dy, ws, tau, ybuf, th, thd):
    wind = _wind_row(ctl.wind, b)
    if ctl.mode == 0:
        # What the law sees: v - C w(t), the velocity relative to the air (air_feedback).
        if ctl.air_feedback and _air_feedback_state(y, t, wind, ybuf):
            _torque(ctl, b, t, ybuf, tau)
        else:
            _torque(ctl, b, t, y, tau)
        _rhs_torque(p, y, tau, dy, ws, t, wind)
    else:
        nj = p.n - 1
        for i in range(y.size):
            ybuf[i] = y[i]
        _wave(ctl, b, t, nj, th, thd, tau)  # tau holds theta_ddot here
        for k in range(nj):
            ybuf[12 + k] = th[k]
            ybuf[12 + nj + k] = thd[k]
        _rhs_prescribed(p, ybuf, tau, dy, ws, t, wind)


# ---------------------------------------------------------------------------- Dormand-Prince
# Dormand & Prince (1980) 5(4) tableau with Shampine's dense output, as scipy's RK45 uses it
# (the tests check these against scipy.integrate.RK45).
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
])
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933,
     87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408,
     701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
])
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERROR_EXPONENT = -1.0 / 5.0   # error estimator of order 4


@njit(cache=True)
def _rms(v):
    s = 0.0
    for i in range(v.size):
        s += v[i] * v[i]
    return math.sqrt(s) / math.sqrt(v.size)


@njit(cache=True)
def _dense(y_old, K, h, theta, out):
    """Shampine's interpolant at t_old + theta h (scipy's RkDenseOutput)."""
    x1 = theta
    x2 = x1 * theta
    x3 = x2 * theta
    x4 = x3 * theta
    for i in range(y_old.size):
        q0 = 0.0
        q1 = 0.0
        q2 = 0.0
        q3 = 0.0
        for s in range(7):
            q0 += K[s, i] * _P[s, 0]
            q1 += K[s, i] * _P[s, 1]
            q2 += K[s, i] * _P[s, 2]
            q3 += K[s, i] * _P[s, 3]
        out[i] = y_old[i] + h * (q0 * x1 + q1 * x2 + q2 * x3 + q3 * x4)


@njit(cache=True)
def _event_root(y_old, K, h, t_old, index, limit, ybuf):
    """Time in the step where |y[index]| reaches ``limit`` (it is below at the start and not
    below at the end), by Brent-like bisection-secant (Illinois) on the dense output."""
    a, b = 0.0, 1.0
    _dense(y_old, K, h, a, ybuf)
    fa = limit - abs(ybuf[index])
    _dense(y_old, K, h, b, ybuf)
    fb = limit - abs(ybuf[index])
    if fa == 0.0:
        return 0.0
    side = 0
    for _ in range(200):
        if fb == fa:
            m = 0.5 * (a + b)
        else:
            m = (a * fb - b * fa) / (fb - fa)
        if not (a < m < b) or (b - a) < 1e-14:
            m = 0.5 * (a + b)
        _dense(y_old, K, h, m, ybuf)
        fm = limit - abs(ybuf[index])
        if fm == 0.0 or (b - a) * abs(h) < 4.0 * 2.220446049250313e-16 * (1.0 + abs(t_old)):
            return m
        if (fm > 0.0) == (fa > 0.0):
            a, fa = m, fm
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = m, fm
            if side == 1:
                fa *= 0.5
            side = 1
    return 0.5 * (a + b)


@njit(cache=True)
def _dopri_workspace(p):
    """Buffers of one trajectory: (rhs workspace, tau, th, thd, ybuf, K, y_new, ystage, f0,
    scale, err) for a state of 12 + 2 (n - 1) numbers."""
    S = 12 + 2 * (p.n - 1)
    nj = p.n - 1
    return (_workspace(p.n), np.zeros(nj), np.zeros(nj), np.zeros(nj), np.zeros(S),
            np.zeros((7, S)), np.zeros(S), np.zeros(S), np.zeros(S), np.zeros(S), np.zeros(S))


@njit(cache=True)
def _initial_step(p, ctl, b, t, y, f0, interval, rtol, atol, dw):
    """First step size (Hairer, Norsett & Wanner, II.4, as scipy's select_initial_step);
    ``f0`` holds f(t, y). Costs one evaluation of f."""
    ws, tau, th, thd, ybuf, K, _, ystage, _, scale, err = dw
    S = y.size
    for i in range(S):
        scale[i] = atol + abs(y[i]) * rtol
        err[i] = y[i] / scale[i]
    d0 = _rms(err)
    for i in range(S):
        err[i] = f0[i] / scale[i]
    d1 = _rms(err)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, interval)
    for i in range(S):
        ystage[i] = y[i] + h0 * f0[i]
    _f(p, ctl, b, t + h0, ystage, K[1], ws, tau, ybuf, th, thd)
    for i in range(S):
        err[i] = (K[1, i] - f0[i]) / scale[i]
    d2 = _rms(err) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 5.0)
    return min(100 * h0, h1, interval)


@njit(cache=True)
def _rk_stages(p, ctl, b, t, h, y, dw):
    """One Dormand-Prince step of length h from (t, y) (scipy's rk_step): the stages K[0..6]
    (K[0] = f0 on entry) and y_new; six evaluations of f."""
    ws, tau, th, thd, ybuf, K, y_new, ystage, f0, _, _ = dw
    S = y.size
    for i in range(S):
        K[0, i] = f0[i]
    for s in range(1, 6):
        for i in range(S):
            acc = 0.0
            for q in range(s):
                acc += K[q, i] * _A[s, q]
            ystage[i] = y[i] + acc * h
        _f(p, ctl, b, t + _C[s] * h, ystage, K[s], ws, tau, ybuf, th, thd)
    for i in range(S):
        acc = 0.0
        for q in range(6):
            acc += K[q, i] * _B[q]
        y_new[i] = y[i] + h * acc
    _f(p, ctl, b, t + h, y_new, K[6], ws, tau, ybuf, th, thd)


@njit(cache=True)
def _error_norm(y, h, rtol, atol, dw):
    """RMS of the embedded 4th-order error estimate, scaled by atol + rtol max(|y|, |y_new|)."""
    K, y_new, err = dw[5], dw[6], dw[10]
    for i in range(y.size):
        sc = atol + max(abs(y[i]), abs(y_new[i])) * rtol
        acc = 0.0
        for q in range(7):
            acc += K[q, i] * _E[q]
        err[i] = acc * h / sc
    return _rms(err)


@njit(cache=True)
def _accepted_step(p, ctl, b, t, y, t_final, h_abs, rtol, atol, dw):
    """Try steps from (t, y) until one is accepted (scipy's step-size control).

    Returns (ok, t_new, h, next h_abs, evaluations of f); ok is False when the step size fell
    below 10 ulp of t (scipy's "step size too small")."""
    min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
    if h_abs < min_step:
        h_abs = min_step
    rejected = False
    nfev = 0
    while True:
        if h_abs < min_step:
            return False, t, 0.0, h_abs, nfev
        t_new = t + h_abs
        if t_new - t_final > 0:
            t_new = t_final
        h = t_new - t
        h_abs = abs(h)
        _rk_stages(p, ctl, b, t, h, y, dw)
        nfev += 6
        error_norm = _error_norm(y, h, rtol, atol, dw)
        if error_norm < 1.0:
            if error_norm == 0.0:
                factor = _MAX_FACTOR
            else:
                factor = min(_MAX_FACTOR, _SAFETY * error_norm ** _ERROR_EXPONENT)
            if rejected:
                factor = min(1.0, factor)
            return True, t_new, h, h_abs * factor, nfev
        h_abs *= max(_MIN_FACTOR, _SAFETY * error_norm ** _ERROR_EXPONENT)
        rejected = True


@njit(cache=True)
def _divergence_root(y, y_new, h, t, g_old_phi, g_old_psi, limit, dw):
    """Where in the step |phi| or |psi| first reaches ``limit`` (fraction 0..1 of h), or 2.0
    if neither crosses (direction -1, from >= 0 to <= 0, as solve_ivp detects events)."""
    K, ybuf = dw[5], dw[4]
    root = 2.0
    if g_old_phi >= 0.0 and limit - abs(y_new[3]) <= 0.0:
        root = min(root, _event_root(y, K, h, t, 3, limit, ybuf))
    if g_old_psi >= 0.0 and limit - abs(y_new[4]) <= 0.0:
        root = min(root, _event_root(y, K, h, t, 4, limit, ybuf))
    return root


@njit(cache=True)
def _write_samples(y, h, t, t_end, t_samples, samples, n_written, dw):
    """Dense-output samples at the sample times in (t, t_end]; returns the new count."""
    K, ybuf = dw[5], dw[4]
    while n_written < t_samples.size and t_samples[n_written] <= t_end:
        _dense(y, K, h, (t_samples[n_written] - t) / h, ybuf)
        for i in range(y.size):
            samples[n_written, i] = ybuf[i]
        n_written += 1
    return n_written


@njit(cache=True)
def _integrate_one(p, ctl, b, x0, t_final, rtol, atol, limit, stop_on_divergence,
                   t_samples, samples, x_final, peaks):
    """One trajectory: scipy-RK45-equivalent steps; returns (t_end, diverged, t_div, nfev,
    n_samples_written, ok). ``peaks`` gets max |phi| and max |psi| over the accepted steps."""
    S = x0.size
    nj = p.n - 1
    dw = _dopri_workspace(p)
    ws, tau, th, thd, ybuf, K, y_new, _, f0, _, _ = dw
    y = x0.copy()
    if ctl.mode == 1:  # prescribed shape: the gait's shape at t = 0 (eq. 7)
        _wave(ctl, b, 0.0, nj, th, thd, tau)
        for k in range(nj):
            y[12 + k] = th[k]
            y[12 + nj + k] = thd[k]
    t = 0.0
    _f(p, ctl, b, t, y, f0, ws, tau, ybuf, th, thd)
    h_abs = _initial_step(p, ctl, b, t, y, f0, t_final, rtol, atol, dw)
    nfev = 2

    # Sample at t = 0 (as solve_ivp's t_eval does).
    n_written = 0
    while n_written < t_samples.size and t_samples[n_written] <= t:
        for i in range(S):
            samples[n_written, i] = y[i]
        n_written += 1
    diverged = False
    t_div = -1.0
    g_old_phi = limit - abs(y[3])
    g_old_psi = limit - abs(y[4])
    peaks[0] = abs(y[3])
    peaks[1] = abs(y[4])
    if g_old_phi <= 0.0 or g_old_psi <= 0.0:
        # Already at or past the limit: it has reached it, at t = 0 (no crossing to find).
        diverged = True
        t_div = 0.0
        if stop_on_divergence:
            x_final[:] = y
            return 0.0, True, 0.0, nfev, n_written, True
    while t < t_final:
        ok, t_new, h, h_abs, used = _accepted_step(p, ctl, b, t, y, t_final, h_abs, rtol,
                                                   atol, dw)
        nfev += used
        if not ok or not np.all(np.isfinite(y_new)):
            x_final[:] = y
            return t, diverged, t_div, nfev, n_written, False
        root = _divergence_root(y, y_new, h, t, g_old_phi, g_old_psi, limit, dw)
        t_end = t_new
        if root <= 1.0:
            if not diverged:
                diverged = True
                t_div = t + root * h
            if stop_on_divergence:
                t_end = t + root * h
        n_written = _write_samples(y, h, t, t_end, t_samples, samples, n_written, dw)
        if diverged and stop_on_divergence:
            _dense(y, K, h, root, x_final)
            peaks[0] = max(peaks[0], abs(x_final[3]))
            peaks[1] = max(peaks[1], abs(x_final[4]))
            return t_end, True, t_div, nfev, n_written, True
        peaks[0] = max(peaks[0], abs(y_new[3]))
        peaks[1] = max(peaks[1], abs(y_new[4]))
        # Advance: the last stage is f at the new point (first-same-as-last).
        for i in range(S):
            y[i] = y_new[i]
            f0[i] = K[6, i]
        t = t_new
        g_old_phi = limit - abs(y[3])
        g_old_psi = limit - abs(y[4])
    x_final[:] = y
    return t, diverged, t_div, nfev, n_written, True


@njit(cache=True, parallel=True)
def _integrate_batch(p, ctl, X0, t_final, rtol, atol, limit, stop_on_divergence, t_samples,
                     samples, x_final, t_end, diverged, t_div, nfev, n_written, ok, peaks):
    for b in prange(X0.shape[0]):
        te, dv, td, nf, nw, good = _integrate_one(p, ctl, b, X0[b], t_final, rtol, atol, limit,
                                                  stop_on_divergence, t_samples, samples[b],
                                                  x_final[b], peaks[b])
        t_end[b] = te
        diverged[b] = dv
        t_div[b] = td
        nfev[b] = nf
        n_written[b] = nw
        ok[b] = good


# ---------------------------------------------------------------------------- fixed-step RK4
# The ROS simulator's integrator: classical RK4 with the input held over each step (zero-order
# hold), ``n_sub`` steps of ``dt`` s per call, so a whole publish period costs one call from
# Python. Same arithmetic, operation for operation, as simulate.rk4_step (tested equal).
@njit(cache=True)
def _rk4_combine(x, k1, k2, k3, k4, dt, out):
    """out = x + (dt / 6) (k1 + 2 k2 + 2 k3 + k4)."""
    c = dt / 6.0
    for i in range(x.size):
        out[i] = x[i] + c * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i])


@njit(cache=True)
def _axpy(x, a, k, out):
    """out = x + a k."""
    for i in range(x.size):
        out[i] = x[i] + a * k[i]


@njit(cache=True)
def _all_finite(x):
    for i in range(x.size):
        if not math.isfinite(x[i]):
            return False
    return True


@njit(cache=True)
def _rhs_either(p, y, prescribed, u, out, ws, t, wind):
    """The right-hand side of one of the two modes: ``u`` is the joint torque (N m) or, with
    ``prescribed``, the held shape acceleration (rad/s^2); at time t in the wind."""
    if prescribed:
        _rhs_prescribed(p, y, u, out, ws, t, wind)
    else:
        _rhs_torque(p, y, u, out, ws, t, wind)


@njit(cache=True)
def _rk4_period(p, y, prescribed, u, dt, n_sub, t0, wind):
    """``n_sub`` classical RK4 steps of ``dt`` s from ``y`` at time ``t0`` (changed in place)
    with ``u`` held (the wind is not held: it is part of the plant, evaluated at the stage
    times); the substeps done (fewer than n_sub if a step gave a non-finite state: ``y`` is
    then the last finite one)."""
    ws = _workspace(p.n)
    S = y.size
    k1, k2, k3, k4 = np.empty(S), np.empty(S), np.empty(S), np.empty(S)
    ys, y_new = np.empty(S), np.empty(S)
    half = 0.5 * dt
    for step in range(n_sub):
        t = t0 + step * dt
        _rhs_either(p, y, prescribed, u, k1, ws, t, wind)
        _axpy(y, half, k1, ys)
        _rhs_either(p, ys, prescribed, u, k2, ws, t + half, wind)
        _axpy(y, half, k2, ys)
        _rhs_either(p, ys, prescribed, u, k3, ws, t + half, wind)
        _axpy(y, dt, k3, ys)
        _rhs_either(p, ys, prescribed, u, k4, ws, t + dt, wind)
        _rk4_combine(y, k1, k2, k3, k4, dt, y_new)
        if not _all_finite(y_new):
            return step
        y[:] = y_new
    return n_sub


@njit(cache=True)
def rk4_period_torque(p, x, tau, dt, n_sub, t0, wind):
    """``n_sub`` RK4 steps of ``dt`` s from state ``x`` at time ``t0`` (s) with joint torques
    ``tau`` (N m) held (eq. 2 and 3), in the wind ``wind`` (flat encoding). Returns (new
    state, substeps done): fewer than n_sub if a step gave a non-finite state (the returned
    state is then the last finite one)."""
    y = x.copy()
    return y, _rk4_period(p, y, False, tau, dt, n_sub, t0, wind)


@njit(cache=True)
def rk4_period_prescribed(p, x, theta, theta_dot, theta_ddot, dt, n_sub, t0, wind):
    """``n_sub`` RK4 steps of ``dt`` s from time ``t0`` with the shape prescribed (eq. 8 to
    10): the shape entries of ``x`` start at (theta, theta_dot) and follow the held shape
    acceleration ``theta_ddot`` (rad/s^2). Returns (new state, substeps done), as
    rk4_period_torque."""
    nj = p.n - 1
    y = x.copy()
    for k in range(nj):
        y[12 + k] = theta[k]
        y[12 + nj + k] = theta_dot[k]
    return y, _rk4_period(p, y, True, theta_ddot, dt, n_sub, t0, wind)


def warm_up():
    """Compile (or load from the on-disk cache) every kernel, for n = 3 (still air and a
    wind with a gust: the same compiled code, the wind is an array argument)."""
    p = describe(3)
    x = np.zeros(12 + 2 * 2)
    x[6] = 1.0
    z = np.zeros(2)
    gusty = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 0.0, 1.0, 0.0, 9.0, 9.0])
    for wind in (None, gusty):
        rhs_torque(p, x, z, 0.5, wind)
        rhs_prescribed(p, x, z, 0.5, wind)
        rhs_torque_batch_wind(p, x[None, :], np.zeros((1, 2)), 0.5, wind)
        rk4_period_torque(p, x, z, 1e-3, 1, 0.5, wind)
        prescribed_torque_wind(p, x, z, 0.5, wind)
        rk4_period_prescribed(p, x, z, z.copy(), z.copy(), 1e-3, 1, 0.5, wind)
    outputs_wind(p, x, z, np.zeros(22 + 5 * 2 + 3 * 4 + 2 * 3 + 3 * 3), 0.5, gusty)
    wind_velocity(gusty, 0.5)
    rhs_torque_batch(p, x[None, :], np.zeros((1, 2)))
    prescribed_torque(p, x, z)
    outputs(p, x, z, np.zeros(22 + 5 * 2 + 3 * 4 + 2 * 3 + 3 * 3))
    for mode in (0, 1):
        for winds in (None, gusty[None, :]):
            ctl = passive_control(3, 1, mode=mode)._replace(wind=winds)
            run_batch(p, ctl, x[None, :], 0.01, 1e-6, 1e-8, np.radians(80.0), True,
                      np.array([0.0]))


def kernels_cached():
    """Whether Numba's on-disk cache holds the simulator's kernels already (True), or they
    will be compiled on first use (False: ~1 min on 2 cores, e.g. the first start of a fresh
    installation); None if it cannot tell (Numba's cache layout is not public API)."""
    try:
        return all(os.path.exists(k._cache._cache_file._index_path)
                   for k in (rk4_period_torque, rk4_period_prescribed, outputs_wind))
    except AttributeError:
        return None


def passive_control(n_links, batch_size, mode=0):
    """A Control with zero gains (mode 0) or a zero-amplitude wave (mode 1), in still air
    (``wind`` None), the law fed the air-relative velocity."""
    nj = n_links - 1
    idx = reduced_indices(n_links)
    nr = idx.size
    return Control(
        mode=int(mode), K=np.zeros((nj, nr)), reduced_indices=idx,
        xr_e=np.zeros(nr), tau_e=np.zeros(nj), amplitude=np.zeros((batch_size, nj)),
        omega=np.zeros(batch_size), wave_A=0.0,
        wave_phase=2.0 * np.pi * np.arange(1, n_links + 1) / n_links, wave_link1=False,
        wind=None, air_feedback=True)


def run_batch(p, ctl, X0, t_final, rtol, atol, limit, stop_on_divergence, t_samples):
    """Run the compiled batch integrator; returns a dict of per-trajectory arrays."""
    B, S = X0.shape
    samples = np.zeros((B, t_samples.size, S))
    out = dict(x_final=np.zeros((B, S)), t_end=np.zeros(B), diverged=np.zeros(B, np.bool_),
               t_div=np.zeros(B), nfev=np.zeros(B, np.int64), n_written=np.zeros(B, np.int64),
               ok=np.zeros(B, np.bool_), peaks=np.zeros((B, 2)))
    # One trajectory per work item: diverging ones end early, so static halves would idle.
    with numba.parallel_chunksize(1):
        _integrate_batch(p, ctl, np.ascontiguousarray(X0, dtype=np.float64), float(t_final),
                         float(rtol), float(atol), float(limit), bool(stop_on_divergence),
                         np.ascontiguousarray(t_samples, dtype=np.float64), samples,
                         out["x_final"], out["t_end"], out["diverged"], out["t_div"],
                         out["nfev"], out["n_written"], out["ok"], out["peaks"])
    out["samples"] = samples
    return out


if __name__ == "__main__":
    # Compile through the imported module, not this __main__ copy: the on-disk cache is keyed
    # by module, and the nodes and tests import snake_glider_sim.model.fast.
    from snake_glider_sim.model import fast as _fast

    _fast.warm_up()
    print("snake_glider_sim.model.fast: kernels compiled and cached")
