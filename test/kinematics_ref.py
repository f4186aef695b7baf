"""Independent forward kinematics for the physics tests.

Written from the definitions in docs/model.md (frames, link layout), not from the model's own
formulas: orientation from scipy's Rotation, link geometry by hand, velocities by finite
differences in time. The tests compare the model's dynamics against invariants computed here.
"""
import numpy as np
from scipy.spatial.transform import Rotation


def link_frames(x, n, link_length):
    """(centres (n, 3), rotations (n, 3, 3) inertial-from-link) of state x."""
    r = x[0:3]
    phi, psi, chi = x[3:6]
    R = Rotation.from_euler("ZYX", [chi, psi, phi]).as_matrix()  # inertial from body
    theta = np.concatenate(([0.0], x[12:12 + n - 1]))
    centres, rots = [], []
    p = r.copy()
    for j in range(n):
        Rj = R @ Rotation.from_euler("z", theta[j]).as_matrix()
        e = Rj[:, 0]  # link direction, tail end -> head end
        p_next = p - link_length * e
        centres.append(0.5 * (p + p_next))
        rots.append(Rj)
        p = p_next
    return np.array(centres), np.array(rots)


def box_inertia(mass, length, chord, depth):
    """Principal inertia of a uniform box (span, chord, normal axes)."""
    return np.array([mass * (chord ** 2 + depth ** 2), mass * (length ** 2 + depth ** 2),
                     mass * (length ** 2 + chord ** 2)]) / 12.0


def invariants(sol, t, n, link_mass, link_length, inertia, gravity, h=1e-4):
    """Energy, angular momentum about the CoM, CoM position, at time t (dense solution)."""
    cm, Rm = link_frames(sol(t - h), n, link_length)
    c0, R0 = link_frames(sol(t), n, link_length)
    cp, Rp = link_frames(sol(t + h), n, link_length)
    v = (cp - cm) / (2 * h)
    energy = 0.0
    com = c0.mean(axis=0)
    vcom = v.mean(axis=0)
    H = np.zeros(3)
    for j in range(n):
        Rdot = (Rp[j] - Rm[j]) / (2 * h)
        W = Rdot @ R0[j].T  # skew(omega), inertial frame
        w = np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2.0
        I = R0[j] @ np.diag(inertia) @ R0[j].T
        energy += 0.5 * link_mass * v[j] @ v[j] + 0.5 * w @ I @ w + link_mass * gravity * c0[j, 2]
        H += link_mass * np.cross(c0[j] - com, v[j] - vcom) + I @ w
    return energy, H, com


def joint_angles(x, n):
    theta = np.concatenate(([0.0], x[12:12 + n - 1]))
    return np.diff(theta)


def quaternion_rotation(q):
    """Rotation matrix of a unit quaternion (x, y, z, w), written out here (not the code's)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
