"""What the chain looks like and feels at one state: :class:`Telemetry` (NumPy reference).

The compiled statement of the numbers a state message carries is :mod:`.kernels.telemetry`
(tested equal). Angles of attack, sweep and aerodynamic forces are those of the blade
elements at each link centre (:mod:`.blade_elements`), relative to the air.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .blade_elements import link_aerodynamics
from .frames import (BODY_Z, body_from_inertial, cross, quaternion_from_matrix,
                     velocity_aligned_angles)
from .wind import Wind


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


def chain_telemetry(model, x, t=0.0, still_air=False):
    """:class:`Telemetry` of ``model`` at state ``x`` and time ``t`` (s); what
    :meth:`ChainModel.telemetry <snake_glider_sim.model.chain.ChainModel.telemetry>` returns
    (its docstring has the arguments)."""
    t = model._check_time(t)
    x = model.check_state(x)
    wind_model = Wind.still() if still_air else model.wind
    s = model.slices
    phi, psi, chi = x[s["euler"]]
    C = body_from_inertial(phi, psi, chi)
    v, omega = x[s["velocity"]], x[s["omega"]]
    theta, theta_dot = x[s["theta"]], x[s["theta_dot"]]
    th, e, c, joints, G = model.shape_geometry(theta)
    thd = np.concatenate(([0.0], theta_dot))
    Gdot = (model._W * theta_dot[None, :]) @ c[1:]
    vG = v[None, :] + cross(omega, G) + Gdot
    wj = omega[None, :] + thd[:, None] * BODY_Z[None, :]
    w_body = model._wind_body(x, t, wind_model)
    vA = vG if w_body is None else vG - w_body[None, :]   # relative to the air
    # Per-link angle of attack and sweep at the link centre.
    u_c = np.einsum("ja,ja->j", vA, c)
    u_b = vA[:, 2]
    speed = np.linalg.norm(vA, axis=1)
    perp = np.sqrt(u_c ** 2 + u_b ** 2)
    aoa = np.degrees(np.arctan2(-u_b, np.abs(u_c)))
    with np.errstate(invalid="ignore", divide="ignore"):
        sweep = np.degrees(np.arccos(np.clip(np.where(speed > 0, perp / speed, 1.0), 0, 1)))
    if model.aerodynamics:
        F, _ = link_aerodynamics(model, e, c, vA, wj)
    else:
        F = np.zeros((model.n, 3))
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
        joint_position=model.joint_matrix @ theta,
        joint_velocity=model.joint_matrix @ theta_dot,
        wind_velocity=wind,
        com_air_velocity=vcom - wind,
    )
