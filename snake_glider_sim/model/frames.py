"""Rotations between the frames of :mod:`.chain` (its docstring states the conventions).

The NumPy statement of the orientation kinematics, written once and used by the reference
equations, the telemetry, the heading and the air-relative state (the compiled kernels state
them once more, in :mod:`.kernels`):

* ``C = Rx(phi) Ry(psi) Rz(chi)``: inertial to body components, 3-2-1 Euler angles
  (:func:`body_from_inertial`, vectorised over arrays of angles);
* equation (3), the Euler-angle rates (:func:`euler_rates`);
* Euler angles and the unit quaternion of a rotation matrix;
* the velocity-aligned frame x'-y'-z' of section 2.5 (figure 1B).
"""
from __future__ import annotations

import numpy as np

#: The body z axis (joint axes, chain-plane normal), body components.
BODY_Z = np.array([0.0, 0.0, 1.0])


def skew(a):
    """(..., 3) -> (..., 3, 3) cross-product matrices: skew(a) @ b = a x b."""
    s = np.zeros(a.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -a[..., 2], a[..., 1]
    s[..., 1, 0], s[..., 1, 2] = a[..., 2], -a[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -a[..., 1], a[..., 0]
    return s


def cross(a, b):
    """a x b over the last axis (broadcasting); numpy.cross is several times slower here."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def body_from_inertial(phi, psi, chi):
    """Direction-cosine matrix C = Rx(phi) Ry(psi) Rz(chi) (inertial -> body components).

    Angles in rad; numbers give a (3, 3) array, arrays of angles (same shape) a
    ``(3, 3) + shape`` array (``C[i][j]`` the entry of every state).
    """
    cf, sf = np.cos(phi), np.sin(phi)
    cp, sp = np.cos(psi), np.sin(psi)
    cc, sc = np.cos(chi), np.sin(chi)
    return np.array([
        [cp * cc, cp * sc, -sp],
        [sf * sp * cc - cf * sc, sf * sp * sc + cf * cc, sf * cp],
        [cf * sp * cc + sf * sc, cf * sp * sc - sf * cc, cf * cp],
    ])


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
        q = np.array([(R[2, 1] - R[1, 2]), (R[0, 2] - R[2, 0]), (R[1, 0] - R[0, 1]),
                      0.0]) / (4 * w)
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


def quaternions_from_matrices(R):
    """:func:`quaternion_from_matrix` of each of ``R`` (k, 3, 3): (k, 4), the same numbers bit
    for bit (each branch's arithmetic in the same order for every row, the row's branch
    chosen after; each row's norm through the same dot product ``np.linalg.norm`` takes).
    The markers node draws 30 chains a second of sim time, a quaternion per link."""
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    if not np.all(np.isfinite(R)):  # (NaN compares differently in max(): one at a time)
        return np.array([quaternion_from_matrix(r) for r in R]).reshape(-1, 4)
    r00, r01, r02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
    r10, r11, r12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
    r20, r21, r22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    tr = r00 + r11 + r22
    on_w = tr > np.maximum(np.maximum(r00, r11), r22)
    on_x = ~on_w & (r00 >= r11) & (r00 >= r22)
    on_y = ~on_w & ~on_x & (r11 >= r22)
    with np.errstate(invalid="ignore", divide="ignore"):  # (the branches not taken)
        w = 0.5 * np.sqrt(1.0 + tr)
        x = 0.5 * np.sqrt(1.0 + r00 - r11 - r22)
        y = 0.5 * np.sqrt(1.0 - r00 + r11 - r22)
        z = 0.5 * np.sqrt(1.0 - r00 - r11 + r22)
        d = 4 * np.where(on_w, w, np.where(on_x, x, np.where(on_y, y, z)))
        s01, s02, s12 = r01 + r10, r02 + r20, r12 + r21
        a21, a02, a10 = r21 - r12, r02 - r20, r10 - r01
        q = np.empty((R.shape[0], 4))
        q[:, 0] = np.where(on_w, a21 / d, np.where(on_x, x, np.where(on_y, s01 / d, s02 / d)))
        q[:, 1] = np.where(on_w, a02 / d, np.where(on_x, s01 / d, np.where(on_y, y, s12 / d)))
        q[:, 2] = np.where(on_w, a10 / d, np.where(on_x, s02 / d, np.where(on_y, s12 / d, z)))
        q[:, 3] = np.where(on_w, w, np.where(on_x, a21 / d, np.where(on_y, a02 / d, a10 / d)))
    q /= np.sqrt(np.array([row.dot(row) for row in q]))[:, None]
    flip = ~(q[:, 3] >= 0)
    q[flip] = -q[flip]
    return q


def velocity_aligned_angles(R_inertial_from_body, com_velocity):
    """Roll, pitch, yaw of the x'-y'-z' frame of section 2.5 (figure 1B).

    z' is the body z axis (chain-plane normal); x' is perpendicular to it, chosen so that the
    centre-of-mass velocity lies in the x'-z' plane with a positive x' component. The angles
    are the 3-2-1 rotation from the inertial frame to x'-y'-z'. When the velocity is along z'
    (flat fall) x' falls back to the body x axis.

    Parameters
    ----------
    R_inertial_from_body : (3, 3) ndarray
        Orientation of link 1, ``C^T`` (body to inertial components).
    com_velocity : (3,) array_like
        Centre-of-mass velocity, inertial frame, m/s.

    Returns
    -------
    ndarray, (3,)
        (roll, pitch, yaw) of x'-y'-z', rad.
    """
    z = R_inertial_from_body[:, 2]
    v = np.asarray(com_velocity, dtype=float)
    x = v - np.dot(v, z) * z
    norm = np.linalg.norm(x)
    if norm < 1e-9 * max(1.0, np.linalg.norm(v)):
        x = R_inertial_from_body[:, 0]
    else:
        x = x / norm
    y = cross(z, x)
    return euler_from_matrix(np.column_stack([x, y, z]))
