"""The paper's figure 3 (LQR and torque undulation) and figure 8D (kinematic undulation)."""
import numpy as np
import pytest

from snake_glider_sim.model import (ChainModel, TravellingWaveGait, initial_state,
                                    lqr_controller, simulate, torque_undulation_controller)
from snake_glider_sim.model.simulate import passive_initial_state


@pytest.mark.parametrize("n", [3, 4])
def test_figure3_lqr_converges_from_phi30_psi40(n):
    model = ChainModel(n)
    ctrl = lqr_controller(model)
    fp = ctrl.fixed_point
    x0 = initial_state(model, fp, phi_i_deg=30.0, psi_i_deg=40.0, velocity_deviation=0.02)
    assert np.degrees(x0[3]) == pytest.approx(30.0) and np.degrees(x0[4]) == pytest.approx(40.0)
    tr = simulate(model, x0, 15.0, controller=ctrl)
    assert not tr.diverged
    assert tr.t[-1] == pytest.approx(15.0)
    idx = model.reduced_indices
    final_dev = np.abs(tr.x[-1, idx] - fp.state[idx])
    assert final_dev.max() < 1e-2, dict(zip(range(idx.size), final_dev))
    # It really was far away: the start is 30/40 deg off and the joints worked.
    assert np.abs(tr.tau - fp.torque).max() > 1e-4


@pytest.mark.parametrize("n", [3, 4])
def test_figure3_torque_undulation_stays_bounded_about_fixed_point(n):
    model = ChainModel(n)
    ctrl = torque_undulation_controller(model, amplitude=0.5, frequency_hz=1.4)
    fp = ctrl.fixed_point
    tr = simulate(model, initial_state(model, fp, 30.0, 40.0, 0.02), 15.0, controller=ctrl)
    assert not tr.diverged
    late = tr.t > 10.0
    phi_psi = np.degrees(np.abs(tr.x[late][:, 3:5]))
    assert phi_psi.max() < 10.0  # oscillates about phi = psi = 0
    assert phi_psi.max() > 0.05  # ... and does oscillate (the periodic term is on)
    # The periodic term has the paper's form alpha_u h sin(Omega t), h = K_phi + K_psi.
    assert np.allclose(ctrl.h, ctrl.K[:, 0] + ctrl.K[:, 1])
    t = 0.123
    assert np.allclose(ctrl.periodic(t), ctrl.alpha_u * ctrl.h * np.sin(2 * np.pi * 1.4 * t))


def test_undulation_amplitude_normalised_by_control_effort():
    from snake_glider_sim.model import control_effort

    efforts = []
    for n in (3, 4):
        ctrl = torque_undulation_controller(ChainModel(n), amplitude=0.7)
        efforts.append(control_effort(ctrl.alpha_u * ctrl.h, n))
    assert efforts[0] == pytest.approx(efforts[1], rel=1e-12)
    assert efforts[0] == pytest.approx(0.7 * ctrl.max_effort, rel=1e-12)
    # Equation (A.3): a sine-shaped torque distribution has RMS tau_0 / sqrt(2) for any n.
    for n in (3, 7, 20):
        j = np.arange(1, n)
        assert control_effort(np.sin(np.pi * j / n), n) == pytest.approx(np.sqrt(0.5))


def test_figure8d_kinematic_undulation_n20_stays_upright():
    n = 20
    model = ChainModel(n)
    gait = TravellingWaveGait(n, frequency_hz=1.6)
    x0 = passive_initial_state(model, gait, forward_speed=8.0, sinking_speed=3.0)
    tel0 = model.telemetry(x0)
    assert np.allclose(tel0.com_velocity[2], -3.0) and np.hypot(*tel0.com_velocity[:2]) == \
        pytest.approx(8.0)
    tr = simulate(model, x0, 15.0, gait=gait)
    assert not tr.diverged and tr.t[-1] == pytest.approx(15.0)
    rpy = np.array([model.telemetry(x).roll_pitch_yaw_deg for x in tr.x])
    assert np.abs(rpy[:, :2]).max() < 80.0
    peak_roll, peak_pitch = np.abs(rpy[:, 0]).max(), np.abs(rpy[:, 1]).max()
    print(f"figure 8D: peak roll {peak_roll:.1f} deg, peak pitch {peak_pitch:.1f} deg "
          f"(paper ~25 and ~50)")
    # The shape followed equation (7) exactly.
    th, _, _ = gait(tr.t[-1])
    assert np.allclose(tr.x[-1, 12:12 + n - 1], th)
    # Roll returns to oscillate about zero in the last 5 s (paper: within 15 s).
    late = tr.t > 10.0
    assert abs(rpy[late, 0].mean()) < 10.0
