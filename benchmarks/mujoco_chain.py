"""The n-chain as a MuJoCo model, for the side-by-side benchmark (not used by the package).

Same links as :class:`snake_glider_sim.model.ChainModel`: n boxes of mass m, length l, chord and
depth from :class:`Parameters`, with the same principal inertias; link 1 carries a free joint
with its body origin at the head (our body frame), each further link hangs from a hinge about
z at the tail end of the link before it. No aerodynamics (MuJoCo has none of ours), no contacts.
"""
from __future__ import annotations

import numpy as np


def chain_mjcf(model, timestep=0.001, integrator="Euler"):
    """MJCF text of the vacuum chain equal to ``model`` (a ChainModel)."""
    p = model.params
    l, m = model.link_length, model.link_mass
    Ie, Ic, Ib = model.link_inertia
    half = f"{l / 2:.17g} {p.chord / 2:.17g} {p.depth / 2:.17g}"

    def link(j):
        inner = link(j + 1) if j < model.n else ""
        joint = ('<freejoint name="base"/>' if j == 1
                 else f'<joint name="joint_{j - 1}" type="hinge" axis="0 0 1"/>')
        pos = "0 0 0" if j == 1 else f"{-l:.17g} 0 0"
        return (f'<body name="link_{j}" pos="{pos}">{joint}'
                f'<inertial pos="{-l / 2:.17g} 0 0" mass="{m:.17g}" '
                f'diaginertia="{Ie:.17g} {Ic:.17g} {Ib:.17g}"/>'
                f'<geom type="box" size="{half}" pos="{-l / 2:.17g} 0 0"/>{inner}</body>')

    return (f'<mujoco model="n_chain_{model.n}"><compiler inertiafromgeom="false"/>'
            f'<option timestep="{timestep}" gravity="0 0 {-p.gravity:.17g}" '
            f'integrator="{integrator}"><flag contact="disable"/></option>'
            f'<worldbody>{link(1)}</worldbody></mujoco>')


def mujoco_state(model, x):
    """(qpos, qvel) of the MuJoCo chain for our state x."""
    from snake_glider_sim.model.frames import body_from_inertial, quaternion_from_matrix

    s = model.slices
    C = body_from_inertial(*x[s["euler"]])
    qx, qy, qz, qw = quaternion_from_matrix(C.T)
    theta = np.concatenate([[0.0], x[s["theta"]]])
    theta_dot = np.concatenate([[0.0], x[s["theta_dot"]]])
    qpos = np.concatenate([x[s["position"]], [qw, qx, qy, qz], np.diff(theta)])
    # Free joint: linear velocity of the body origin (the head) in world axes, angular
    # velocity in body axes; hinges: joint rates dq_k/dt.
    qvel = np.concatenate([C.T @ x[s["velocity"]], x[s["omega"]], np.diff(theta_dot)])
    return qpos, qvel


def joint_points(mj_model, mj_data, model):
    """World positions of the n+1 joints (head first) of a MuJoCo data, (n+1, 3) m."""
    import mujoco

    ids = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, f"link_{j}")
           for j in range(1, model.n + 1)]
    pts = [mj_data.xpos[i].copy() for i in ids]
    R = mj_data.xmat[ids[-1]].reshape(3, 3)
    pts.append(mj_data.xpos[ids[-1]] + R @ np.array([-model.link_length, 0.0, 0.0]))
    return np.array(pts)
