"""The equations of motion (equations 2 and 3; the prescribed-shape form, equations 8 to
10), compiled: mass matrix and drift of the chain, the right-hand side in torque and in
prescribed-shape mode, one state or a batch.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import leaf
from .aero import link_aero, wind_body, workspace


@leaf
def _mass_and_drift(p, x, ws, t, wind, full=True):
    """Fill M (N x N) and f (N) of equation (2), joint torques excluded (cf. ChainModel._terms),
    at time ``t`` (s) in the wind ``wind`` (flat encoding; the aerodynamics see the velocity
    relative to the air, the inertia terms the inertial one).

    ``full`` False fills only the six body rows, M11 | M12 and f1 (eq. 8, 10: all the
    prescribed-shape mode reads): the shape-shape block M22 is most of the work for a long
    chain. Each entry filled is the same sum in the same order either way."""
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
            wbx, wby, wbz = wind_body(x, t, wind)
    cp = math.cos(psi)
    gbx = p.gravity * math.sin(psi)
    gby = p.gravity * (-math.sin(phi) * cp)
    gbz = p.gravity * (-math.cos(phi) * cp)

    rows = N if full else 6  # (the rows of M and f filled)
    for i in range(rows):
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
        # (Rows of J and M as their own arrays, column a of J in locals: the compiler cannot
        # tell that M and J do not overlap, and reloaded J[., a] after every store to M.)
        J0, J1, J2 = J[0], J[1], J[2]
        for a in range(min(ncol, rows)):
            j0a, j1a, j2a = J0[a], J1[a], J2[a]
            Ma = M[a]
            for b in range(a, ncol):
                s = j0a * J0[b] + j1a * J1[b] + j2a * J2[b]
                Ma[b] += m * s
        M[3, 3] += I00
        M[3, 4] += I01
        M[4, 4] += I11
        M[5, 5] += I22
        if j > 0:
            kk = 6 + j - 1
            M[5, kk] += I22
            if full:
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
            sFx, sFy, sFz, tFx, tFy, tFz = link_aero(p, vGx - wbx, vGy - wby, vGz - wbz,
                                                      wjx, wjy, wjz, ex, ey, cx, cy)
            Fx += sFx
            Fy += sFy
            Fz += sFz
            # Moment about the link centre: e_j x sum(eta F).
            mx += ey * tFz
            my += -ex * tFz
            mz += ex * tFy - ey * tFx
        # f += J^T F + Jw^T moment.
        for a in range(min(ncol, rows)):
            f[a] += J[0, a] * Fx + J[1, a] * Fy + J[2, a] * Fz
        f[3] += mx
        f[4] += my
        f[5] += mz
        if j > 0 and full:
            f[6 + j - 1] += mz
    for a in range(rows):
        for b in range(a):
            M[a, b] = M[b, a]


@leaf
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


@leaf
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


@leaf
def rhs_torque_into(p, x, tau, dx, ws, t, wind):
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


@leaf
def rhs_prescribed_into(p, x, theta_ddot, dx, ws, t, wind):
    """dx/dt with the shape prescribed: M11 d(v, omega)/dt = f1 - M12 theta_ddot (eq. 8, 10),
    at time t (s) in the wind ``wind``."""
    M, f, _, _, _, _, u = ws
    nj = p.n - 1
    _mass_and_drift(p, x, ws, t, wind, False)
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
    rhs_torque_into(p, x, tau, dx, workspace(p.n), t, wind)
    return dx


@njit(cache=True)
def rhs_prescribed(p, x, theta_ddot, t, wind):
    """dx/dt for one state with the shape prescribed, at time t in the wind (no checks)."""
    dx = np.empty_like(x)
    rhs_prescribed_into(p, x, theta_ddot, dx, workspace(p.n), t, wind)
    return dx


@njit(cache=True)
def rhs_torque_batch_wind(p, X, T, t, wind):
    """dX/dt for a batch of states X (B, S) and torques T (B, n-1) at time t (s) in one wind
    (flat encoding), one core."""
    out = np.empty_like(X)
    ws = workspace(p.n)
    for b in range(X.shape[0]):
        rhs_torque_into(p, X[b], T[b], out[b], ws, t, wind)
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
    ws = workspace(p.n)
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
    tau = np.empty(nj)
    solve_torque_map(gen, tau)
    return tau


@leaf
def solve_torque_map(gen, tau):
    """tau (N m) with D tau = gen, D = L^T (plant.joint_matrix: 1 on the diagonal, -1 above
    it): back substitution, tau_k = gen_k + tau_(k+1), the arithmetic of LAPACK's LU solve
    of this matrix (no pivoting: nothing below the diagonal) without its general machinery
    (test_fast_path.py holds the two equal bit for bit)."""
    nj = gen.size
    tau[nj - 1] = gen[nj - 1]
    for k in range(nj - 2, -1, -1):
        tau[k] = gen[k] + tau[k + 1]
