"""Vacuum (no air): centre of mass falls at g, energy and angular momentum are conserved.

Invariants are computed from link kinematics (test/kinematics_ref.py), independently of the
model's mass matrix and drift vector.
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from kinematics_ref import box_inertia, invariants, joint_angles
from snake_glider_sim.model import ChainModel


def random_state(model, seed):
    rng = np.random.default_rng(seed)
    nj = model.n_joints
    return model.make_state(position=rng.normal(0, 1, 3),
                            euler=rng.uniform(-0.6, 0.6, 3),
                            velocity=rng.normal(0, 2, 3), omega=rng.normal(0, 2, 3),
                            theta=rng.uniform(-1.5, 1.5, nj), theta_dot=rng.normal(0, 2, nj))


def integrate(model, x0, torque_fn, t_end=0.6):
    return solve_ivp(lambda t, x: model.derivatives(t, x, torque_fn(t)), (0, t_end), x0,
                     method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True).sol


def setup(n, seed):
    model = ChainModel(n, aerodynamics=False)
    p = model.params
    inertia = box_inertia(model.link_mass, model.link_length, p.chord, p.depth)
    return model, random_state(model, seed), inertia


@pytest.mark.parametrize("n", [3, 4, 7])
def test_com_accelerates_at_g_and_energy_momentum_conserved(n):
    model, x0, inertia = setup(n, seed=n)
    sol = integrate(model, x0, lambda t: np.zeros(n - 1))
    args = (n, model.link_mass, model.link_length, inertia, model.params.gravity)
    E0, H0, _ = invariants(sol, 0.01, *args)
    for t in (0.2, 0.4, 0.55):
        E, H, _ = invariants(sol, t, *args)
        assert abs(E - E0) < 1e-7 * (1 + abs(E0)), (t, E, E0)
        assert np.allclose(H, H0, atol=1e-8 + 1e-6 * np.abs(H0).max()), (t, H, H0)
    # CoM acceleration by second differences of the CoM position.
    h = 1e-3
    for t in (0.1, 0.3, 0.5):
        com = [invariants(sol, tt, *args)[2] for tt in (t - h, t, t + h)]
        acc = (com[0] - 2 * com[1] + com[2]) / h ** 2
        assert np.allclose(acc, [0, 0, -model.params.gravity], atol=1e-4), acc


@pytest.mark.parametrize("n", [3, 4, 7])
def test_joint_torques_change_energy_by_their_work_and_keep_momentum(n):
    model, x0, inertia = setup(n, seed=10 + n)
    rng = np.random.default_rng(n)
    amp, freq = rng.normal(0, 2e-3, n - 1), rng.uniform(1, 4, n - 1)

    def torque(t):
        return amp * np.cos(2 * np.pi * freq * t) + 1e-3

    t_end = 0.5
    sol = integrate(model, x0, torque, t_end)
    args = (n, model.link_mass, model.link_length, inertia, model.params.gravity)
    ts = np.linspace(0.01, t_end - 0.01, 2001)
    # Work of the joint torques: integral of sum_k tau_k dq_k/dt, q_k the joint angles
    # (tau_k acts between links k and k+1); rates by central differences.
    h = 1e-5
    power = [torque(t) @ (joint_angles(sol(t + h), n) - joint_angles(sol(t - h), n)) / (2 * h)
             for t in ts]
    work = np.concatenate(([0.0], np.cumsum(0.5 * (np.array(power[1:]) + power[:-1])
                                             * np.diff(ts))))
    E0, H0, _ = invariants(sol, ts[0], *args)
    for i in (500, 1200, 2000):
        E, H, _ = invariants(sol, ts[i], *args)
        assert abs((E - E0) - work[i]) < 1e-7 + 1e-5 * abs(work[i]), (E - E0, work[i])
        assert np.allclose(H, H0, atol=1e-8 + 1e-6 * np.abs(H0).max())
    assert abs(work[-1]) > 1e-5  # the torques did measurable work: the check has teeth
