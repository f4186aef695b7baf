"""The simulator's core without ROS (model/stepper.py, issue #20 item 1): one publish period at
a time, the time grid, divergence and failure, the gust at its time, the message's numbers.

The oracles are independent of the core: the NumPy reference model (``backend="reference"``)
stepped by :func:`simulate.rk4_step` for the integration, its ``telemetry`` for the numbers,
the wind's own ``velocity(t)`` for the wind slot.
"""
import math

import numpy as np
import pytest

from snake_glider_sim.model import ChainModel, Gust, ModelInputError, Wind, initial_state
from snake_glider_sim.model.simulate import rk4_step
from snake_glider_sim.model.stepper import (DIVERGED, FAILED, RUNNING, ChainSimulator,
                                            output_layout, output_size)

PERIOD_S, STEP_DT_S = 0.01, 0.001


def _start(n=3, wind=None, phi=20.0, psi=20.0):
    model = ChainModel(n, wind=wind)
    return model, initial_state(model, model.fixed_point(), phi, psi, 0.02)


def test_periods_are_ten_rk4_steps_of_the_reference_and_on_the_time_grid():
    """Ten periods of the core (compiled RK4, one call per period) equal 100 RK4 steps of the
    NumPy reference within round-off (the two right-hand sides agree to ~1e-12 relative:
    test_fast_path), t is a whole number of periods and steps counts them."""
    model, x0 = _start()
    ref = ChainModel(3, backend="reference")
    core = ChainSimulator(model, x0)
    tau = np.array([2e-4, -1e-4])
    x = x0.copy()
    for k in range(10):
        assert core.advance(PERIOD_S, STEP_DT_S, 80.0, tau=tau) == "stepped"
        for j in range(10):
            x = rk4_step(ref, x, STEP_DT_S, tau=tau, t0=k * PERIOD_S + j * STEP_DT_S)
    np.testing.assert_allclose(core.x, x, rtol=1e-9, atol=1e-11)
    assert core.t == 10 * PERIOD_S and core.steps == 10 and core.status == RUNNING


def test_time_stays_on_the_grid_of_periods():
    """100000 periods of 1 ms land on 100 s exactly (repeated addition misses it)."""
    t, naive = 0.0, 0.0
    for _ in range(100000):
        t = ChainSimulator.next_time(t, 1e-3)
        naive += 1e-3
    assert t == 100.0 and naive != 100.0
    assert ChainSimulator.substeps(0.01, 0.001) == (10, 0.001)
    assert ChainSimulator.substeps(0.01, 0.003) == (3, 0.01 / 3)
    assert ChainSimulator.substeps(0.001, 0.01) == (1, 0.001)


def test_a_topple_stops_the_chain_and_a_stopped_chain_refuses_to_advance():
    model, x0 = _start(phi=70.0, psi=70.0)
    core = ChainSimulator(model, x0)
    outcome, k = "stepped", 0
    while outcome == "stepped" and k < 1000:
        outcome = core.advance(PERIOD_S, STEP_DT_S, 80.0, tau=np.zeros(2))
        k += 1
    assert outcome == "diverged" and core.status == DIVERGED
    assert max(abs(core.x[3]), abs(core.x[4])) >= math.radians(80.0)
    assert core.steps == k and core.t == pytest.approx(k * PERIOD_S, abs=1e-12)
    t, x = core.t, core.x.copy()
    core.tick_frozen(PERIOD_S)  # the clock goes on, the state stays
    assert core.t == pytest.approx(t + PERIOD_S) and np.array_equal(core.x, x)
    with pytest.raises(ModelInputError, match="stopped"):
        core.advance(PERIOD_S, STEP_DT_S, 80.0, tau=np.zeros(2))


def test_a_non_finite_step_fails_and_keeps_the_last_state():
    model, x0 = _start()
    core = ChainSimulator(model, x0)
    core.advance(PERIOD_S, STEP_DT_S, 80.0, tau=np.zeros(2))
    t, x = core.t, core.x.copy()
    assert core.advance(PERIOD_S, STEP_DT_S, 80.0, tau=np.array([1e300, -1e300])) == "failed"
    assert core.status == FAILED and core.t == t and np.array_equal(core.x, x)
    assert np.all(np.isfinite(core.failed_state))


def test_a_gust_is_felt_from_its_start_time_on():
    """A gust starting at 0.5 s: the periods before it are the still-air ones, bit for bit
    (the wind array with nothing blowing gives the windless numbers), the ones after differ."""
    gust = Wind((0.0, 0.0, 0.0), [Gust(start_s=0.5, peak_m_s=3.0, length_m=9.0,
                                       direction=(0.0, 1.0, 0.0))])
    model, x0 = _start()
    still, gusty = ChainSimulator(model, x0), ChainSimulator(ChainModel(3, wind=gust), x0)
    tau = np.zeros(2)
    for k in range(60):
        still.advance(PERIOD_S, STEP_DT_S, 80.0, tau=tau)
        gusty.advance(PERIOD_S, STEP_DT_S, 80.0, tau=tau)
        if still.t <= 0.5 + 1e-12:
            assert np.array_equal(still.x, gusty.x), still.t
    assert not np.allclose(still.x, gusty.x, rtol=1e-6, atol=1e-9)
    # set_wind changes the wind from now on
    still.set_wind(gust)
    assert still.model.wind == gust


@pytest.mark.parametrize("wind", [None, Wind((1.0, -2.0, 0.5), [])], ids=["still", "steady"])
def test_outputs_are_the_reference_telemetry(wind):
    model, x0 = _start(wind=wind)
    ref = ChainModel(3, backend="reference", wind=wind)
    core = ChainSimulator(model, x0)
    for _ in range(5):
        core.advance(PERIOD_S, STEP_DT_S, 80.0, tau=np.array([1e-4, 2e-4]))
    effort = np.array([1e-4, 2e-4])
    out = np.full(output_size(3), np.nan)
    assert core.outputs(core.x, effort, out)
    layout = output_layout(3)
    tel = ref.telemetry(core.x, core.t)
    np.testing.assert_allclose(out[layout["link_points"]].reshape(-1, 3), tel.link_points,
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out[layout["angle_of_attack"]], np.radians(tel.angle_of_attack_deg),
                               rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(out[layout["aero_force"]].reshape(-1, 3), tel.aero_force,
                               rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(out[layout["joint_effort"]], effort)
    want_wind = np.zeros(3) if wind is None else wind.velocity(core.t)
    np.testing.assert_array_equal(out[-3:], want_wind)
    # the torque realising a shape acceleration: the reference's inverse dynamics
    thdd = np.array([0.3, -0.2])
    np.testing.assert_allclose(core.prescribed_torque(core.x, thdd),
                               ref.prescribed_torque(core.x, thdd, core.t),
                               rtol=1e-8, atol=1e-14)


def test_outputs_say_when_a_number_is_not_finite():
    model, x0 = _start()
    core = ChainSimulator(model, x0)
    x = x0.copy()
    x[6] = np.inf
    assert not core.outputs(x, np.zeros(2), np.empty(output_size(3)))
    core.load_kernels()  # (loads both wind specialisations; raises nothing)


def test_status_values_are_the_messages():
    msg = pytest.importorskip("snake_glider_msgs.msg")
    assert (RUNNING, DIVERGED, FAILED) == (msg.ChainState.STATUS_RUNNING,
                                           msg.ChainState.STATUS_DIVERGED,
                                           msg.ChainState.STATUS_FAILED)
