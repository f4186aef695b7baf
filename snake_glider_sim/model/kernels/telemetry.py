"""What a ChainState message carries, computed from a state in one compiled call
(telemetry: orientation, Euler and velocity-aligned angles, link points, angles of attack,
sweep, aerodynamic force).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..state import output_layout  # noqa: F401  (the layout of outputs' vector)
from .aero import link_aero, wind_body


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
        wbx, wby, wbz = wind_body(x, t, wind)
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
            Fx, Fy, Fz, _, _, _ = link_aero(p, aGx, aGy, aGz, wx, wy, wz + thd_j,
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
