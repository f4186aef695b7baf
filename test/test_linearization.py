"""A, B about the fixed point against central differences; open loop unstable, LQR stable."""
import numpy as np
import pytest
from scipy.linalg import expm

from snake_glider_sim.model import ChainModel, linearize, lqr_controller, simulate


def central_difference(model, fp, h=1e-6):
    idx = model.reduced_indices
    x_e, tau_e = fp.state, fp.torque
    A = np.empty((idx.size, idx.size))
    for k, i in enumerate(idx):
        dp, dm = x_e.copy(), x_e.copy()
        dp[i] += h
        dm[i] -= h
        A[:, k] = (model.derivatives(0, dp, tau_e)[idx] - model.derivatives(0, dm, tau_e)[idx]) / (2 * h)
    B = np.empty((idx.size, model.n_joints))
    for k in range(model.n_joints):
        d = np.zeros(model.n_joints)
        d[k] = 1e-5
        B[:, k] = (model.derivatives(0, x_e, tau_e + d)[idx]
                   - model.derivatives(0, x_e, tau_e - d)[idx]) / 2e-5
    return A, B


@pytest.mark.parametrize("n", [3, 4])
def test_A_B_match_central_differences(n):
    model = ChainModel(n)
    fp = model.fixed_point()
    A, B = linearize(model, fp)
    A_fd, B_fd = central_difference(model, fp)
    assert A.shape == (8 + 2 * (n - 1),) * 2 and B.shape == (8 + 2 * (n - 1), n - 1)
    assert np.allclose(A, A_fd, rtol=1e-5, atol=1e-5 * np.abs(A).max())
    assert np.allclose(B, B_fd, rtol=1e-5, atol=1e-5 * np.abs(B).max())


@pytest.mark.parametrize("n", [3, 4])
def test_linear_model_predicts_small_nonlinear_response(n):
    model = ChainModel(n)
    fp = model.fixed_point()
    A, _ = linearize(model, fp)
    idx = model.reduced_indices
    dx0 = np.zeros(idx.size)
    dx0[0], dx0[1] = 1e-5, -1e-5  # phi, psi
    x0 = fp.state.copy()
    x0[idx] += dx0
    tr = simulate(model, x0, 0.3, controller=lambda t, x: fp.torque, rtol=1e-10, atol=1e-13)
    lin = expm(A * tr.t[-1]) @ dx0
    nonlin = tr.x[-1][idx] - fp.state[idx]
    assert np.linalg.norm(nonlin - lin) < 1e-3 * np.linalg.norm(lin)


@pytest.mark.parametrize("n", [3, 4])
def test_open_loop_unstable_lqr_closed_loop_stable(n):
    model = ChainModel(n)
    ctrl = lqr_controller(model)
    assert np.max(np.linalg.eigvals(ctrl.A).real) > 0.1
    assert np.max(ctrl.closed_loop_poles.real) < -1e-3
    assert ctrl.K.shape == (n - 1, 8 + 2 * (n - 1))


@pytest.mark.parametrize("n", [3, 4, 7])
def test_lqr_gain_is_python_controls(n):
    """The gain is the field's: python-control's ``lqr`` on the same A, B, Q, R gives K, the
    Riccati solution and the closed-loop poles (our design calls scipy's CARE directly, to
    spare a controller node python-control's import). Bound: both solve the same CARE with
    the same LAPACK; they differ by round-off amplified by the Riccati solution's condition
    (3e3 to 2e4 here): 1e-8 relative. (On this machine they agree to the bit.)"""
    import control

    model = ChainModel(n)
    c = lqr_controller(model)
    K, S, E = control.lqr(c.A, c.B, c.Q, c.R)
    np.testing.assert_allclose(c.K, K, rtol=1e-8, atol=1e-8 * np.abs(K).max())
    poles = np.linalg.eigvals(c.A - c.B @ c.K)
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(E), rtol=1e-7)
    assert np.all(E.real < 0)


@pytest.mark.parametrize("n", [3, 4])
def test_state_space_is_the_linearisation_as_python_controls_system(n):
    """model.state_space: python-control's StateSpace of the same A and B (the same bits:
    one function computes both), the reduced state's names; its control.lqr gain is the
    LQR's (bound as in test_lqr_gain_is_python_controls)."""
    import control

    from snake_glider_sim.model import state_space
    from snake_glider_sim.model.linearization import reduced_state_names

    model = ChainModel(n)
    c = lqr_controller(model)
    sys_ = state_space(model)
    assert isinstance(sys_, control.StateSpace)
    np.testing.assert_array_equal(sys_.A, c.A)
    np.testing.assert_array_equal(sys_.B, c.B)
    assert sys_.state_labels == reduced_state_names(model)
    assert sys_.input_labels == [f"tau_{j}" for j in range(2, n + 1)]
    K, _, _ = control.lqr(sys_, c.Q, c.R)
    np.testing.assert_allclose(c.K, K, rtol=1e-8, atol=1e-8 * np.abs(K).max())
    # The open loop's unstable pole, seen by python-control's own pole computation.
    assert np.max(control.poles(sys_).real) > 0.1


def test_state_space_refuses_what_is_not_a_model_or_its_fixed_point():
    from snake_glider_sim.model import ModelInputError, state_space

    with pytest.raises(ModelInputError, match="must be a ChainModel"):
        state_space("ChainModel(3)")
    with pytest.raises(ModelInputError, match="not a fixed point of this model"):
        state_space(ChainModel(3), ChainModel(4).fixed_point())
