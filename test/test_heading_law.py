"""The heading definition, the yaw-rate measurement and the heading law (model/heading.py,
turn_calibration.py, heading_controller.py, zoh.py).

Bounds on turn times are the study's measured values (STUDIES.md,
docs/studies/heading_summary.txt) with a margin: undulation 90 deg in 5.34 s (n = 4) and
19.32 s (n = 3); yaw feedback 90 deg in 5.05 s (n = 3), 180 deg in 7.92 s and -90 deg in
4.32 s (n = 4).
"""
import math

import numpy as np
import pytest

from snake_glider_sim.model import ChainModel, ModelInputError, initial_state
from snake_glider_sim.model.heading import com_velocity, heading, mean_yaw_rate, mirror_state
from snake_glider_sim.model.heading_controller import HeadingController
from snake_glider_sim.model.turn_calibration import (TurnSetting, calibrate_turns, flipped_h,
                                                     measure_yaw_rates)
from snake_glider_sim.model.zoh import simulate_zoh
from snake_glider_sim.model.lqr import torque_undulation_controller


@pytest.fixture(scope="module")
def models():
    return {n: ChainModel(n) for n in (3, 4)}


@pytest.fixture(scope="module")
def undulation(models):
    return {n: HeadingController(m) for n, m in models.items()}


@pytest.fixture(scope="module")
def yaw_feedback(models):
    return {n: HeadingController(m, law="yaw_feedback") for n, m in models.items()}


def _random_state(model, seed):
    rng = np.random.default_rng(seed)
    x = model.fixed_point().state.copy()
    x += rng.normal(0.0, 0.3, x.size)
    return x


@pytest.mark.parametrize("n", [3, 4])
def test_heading_is_the_direction_of_the_horizontal_com_velocity(models, n):
    m = models[n]
    X = np.array([_random_state(m, s) for s in range(5)])
    V = com_velocity(m, X)
    for x, v in zip(X, V):
        ref = m.telemetry(x).com_velocity
        assert np.allclose(v, ref, rtol=1e-12, atol=1e-12)
    assert np.allclose(heading(m, X), np.arctan2(V[:, 1], V[:, 0]))
    # chi adds to the heading one for one (chi is cyclic).
    x = X[0].copy()
    h0 = heading(m, x)
    x[5] += 0.7
    assert math.isclose((heading(m, x) - h0 + math.pi) % (2 * math.pi) - math.pi, 0.7,
                        abs_tol=1e-12)


@pytest.mark.parametrize("n", [3, 4])
def test_mirror_image_maps_the_equations_onto_themselves(models, n):
    m = models[n]
    x = _random_state(m, 7)
    tau = np.random.default_rng(1).normal(0.0, 1e-3, m.n_joints)
    lhs = m.derivatives(0.0, mirror_state(m, x), -tau)
    rhs = mirror_state(m, m.derivatives(0.0, x, tau))
    assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-12)
    assert math.isclose(heading(m, mirror_state(m, x)), -heading(m, x), abs_tol=1e-12)


def test_mean_yaw_rate_fits_a_line_through_the_ripple():
    t = np.linspace(0.0, 20.0, 1001)
    h = np.array([0.3 * t + 0.05 * np.sin(2 * np.pi * 1.4 * t), -0.1 * t])
    h = (h + np.pi) % (2 * np.pi) - np.pi                       # wrapped, as measured
    r = mean_yaw_rate(t, h, 10.0)
    assert r[0] == pytest.approx(0.3, abs=2e-3) and r[1] == pytest.approx(-0.1, abs=1e-9)
    h[1, -3] = np.nan
    assert np.isnan(mean_yaw_rate(t, h, 10.0)[1])
    with pytest.raises(ModelInputError):
        mean_yaw_rate(t, h, 19.99)
    # A large ripple at the undulation frequency biases a plain line; line + harmonics not.
    ripple = 0.3 * t + 0.15 * np.sin(2 * np.pi * 0.4 * t + 1.0) + 0.05 * np.cos(
        2 * np.pi * 0.8 * t)
    plain = mean_yaw_rate(t, ripple, 10.0)
    fitted = mean_yaw_rate(t, ripple, 10.0, frequency_hz=0.4)
    assert abs(plain - 0.3) > 1e-3 and fitted == pytest.approx(0.3, abs=1e-9)


def test_yaw_rate_does_not_depend_on_the_sign_of_h(models):
    m = models[3]
    c = torque_undulation_controller(m, amplitude=0.0)
    a, f = [0.0, 1.0], [1.4, 1.4]
    plus = measure_yaw_rates(m, c, a, f, t_final=12.0)
    minus = measure_yaw_rates(m, flipped_h(c), a, f, t_final=12.0)
    assert abs(math.degrees(plus.yaw_rate_rad_s[0])) < 0.01    # LQR alone: no drift
    assert math.degrees(plus.yaw_rate_rad_s[1]) > 2.0          # undulation: left drift
    assert math.degrees(abs(plus.yaw_rate_rad_s[1] - minus.yaw_rate_rad_s[1])) < 0.3
    assert not plus.diverged.any()


def test_calibration_finds_both_directions_only_for_n4(models, undulation):
    t3, t4 = undulation[3].turns, undulation[4].turns
    assert t3[1] and not t3[-1]            # n = 3 turns left only (yaw-rate study)
    assert t4[1] and t4[-1]
    for sign, settings in t4.items():
        for s in settings:
            assert sign * s.yaw_rate_rad_s > 0
    assert abs(t4[1][0].yaw_rate_rad_s) >= abs(t4[1][-1].yaw_rate_rad_s)  # fastest first


def _turn(model, ctrl, goal_deg, t_final, phi_i=0.0, psi_i=0.0):
    x0 = initial_state(model, ctrl.fixed_point, phi_i, psi_i)
    ctrl.reset()
    ctrl.set_goal(float(heading(model, x0)) + math.radians(goal_deg))
    run = simulate_zoh(model, x0, t_final, ctrl)
    turned = np.degrees(run.heading_rad - run.heading_rad[0])
    return run, turned


def _time_within(run, turned, goal, band=5.0):
    out = np.flatnonzero(np.abs(turned - goal) >= band)
    if out.size and out[-1] == turned.size - 1:
        return math.inf
    return 0.0 if not out.size else run.t[out[-1] + 1]


@pytest.mark.parametrize("n, bound_s", [(4, 9.0), (3, 25.0)])
def test_undulation_law_reaches_a_90_deg_goal(models, undulation, n, bound_s):
    run, turned = _turn(models[n], undulation[n], 90.0, bound_s + 3.0)
    assert not run.diverged
    assert _time_within(run, turned, 90.0) <= bound_s
    assert turned.max() < 90.0 + 5.0                          # overshoot below 5 deg
    assert run.turning[:5].all() and not run.turning[-10:].any()


@pytest.mark.parametrize("n, goal, bound_s", [(3, 90.0, 6.5), (4, 180.0, 10.0),
                                              (4, -90.0, 6.0)])
def test_yaw_feedback_reaches_the_goal(models, yaw_feedback, n, goal, bound_s):
    run, turned = _turn(models[n], yaw_feedback[n], goal, bound_s + 3.0)
    assert not run.diverged
    # 180 deg may be reached either way round.
    err = (goal - turned + 180.0) % 360.0 - 180.0
    within = np.abs(err) < 5.0
    k = np.flatnonzero(~within)
    assert within[-1] and run.t[k[-1] + 1] <= bound_s
    assert abs(err[-1]) < 0.5


@pytest.mark.parametrize("law", ["undulation", "yaw_feedback"])
def test_holding_the_goal_keeps_the_heading(models, undulation, yaw_feedback, law):
    m = models[4]
    ctrl = (undulation if law == "undulation" else yaw_feedback)[4]
    run, turned = _turn(m, ctrl, 0.0, 10.0)
    assert not run.turning.any()
    # (the LQR's recovery from the 2 % velocity deviation alone turns it 1.2 deg)
    assert np.abs(turned).max() < 2.0
    # From a tilted start the LQR recovers and the law does not chatter.
    run, turned = _turn(m, ctrl, 0.0, 10.0, phi_i=20.0, psi_i=10.0)
    assert not run.diverged
    switches = np.count_nonzero(np.diff(run.turning.astype(int)))
    assert switches <= 4


def test_one_way_turner_goes_the_long_way_only_for_large_errors(models, undulation):
    m, c = models[3], undulation[3]
    x0 = initial_state(m, c.fixed_point)
    h0 = float(heading(m, x0))
    c.reset()
    c.set_goal(h0 - math.radians(20.0))      # inside long_way_band (45 deg): hold
    c(0.0, x0)
    assert not c.status().turning and c.status().direction == 0
    c.reset()
    c.set_goal(h0 - math.radians(90.0))      # no right turn: 270 deg to the left
    tau = c(0.0, x0)
    st = c.status()
    assert st.turning and st.direction == 1 and st.amplitude > 0
    assert st.heading_error_rad == pytest.approx(-math.pi / 2, abs=1e-6)
    assert np.allclose(tau, c.lqr.feedback(x0))   # the sine starts at zero


def test_status_and_set_goal(models, yaw_feedback):
    m, c = models[4], yaw_feedback[4]
    x0 = initial_state(m, c.fixed_point)
    h0 = float(heading(m, x0))
    c.reset()
    c.set_goal(h0 + 1.0)
    c(0.0, x0)
    assert c.status().turning and c.status().heading_error_rad == pytest.approx(1.0)
    c.set_goal(h0 + 2 * math.pi)              # wrapped: the current heading
    c(0.01, x0)
    assert not c.status().turning and abs(c.status().heading_error_rad) < 1e-9
    assert c.status(x=x0).heading_rad == pytest.approx(h0)


@pytest.mark.parametrize("kwargs, message", [
    ({"law": "pid"}, "law must be one of"),
    ({"goal_heading_rad": float("nan")}, "goal_heading_rad must be finite"),
    ({"goal_heading_rad": "north"}, "goal_heading_rad must be a number"),
    ({"on_band_rad": -0.1}, "on_band_rad must be a positive number"),
    ({"on_band_rad": 4.0}, "below pi"),
    ({"settle_s": 0}, "settle_s must be a positive number"),
    ({"predict": "guess"}, "predict must be one of"),
    ({"turns": {1: TurnSetting(1.0, 1.4, -0.1)}}, "does not turn that way"),
    ({"turns": {2: TurnSetting(1.0, 1.4, 0.1)}}, "turns must be a dict"),
    ({"turns": {1: "fast"}}, "must hold TurnSetting"),
    ({"turns": {1: None, -1: None}}, "no torque-undulation input turns"),
    ({"lqr_max_torque": 0.0}, "lqr_max_torque must be a positive number"),
])
def test_bad_inputs_raise(models, kwargs, message):
    with pytest.raises(ModelInputError, match=message):
        HeadingController(models[3], **{"turns": {1: TurnSetting(1.0, 1.2, 0.07)}, **kwargs})


def test_bad_calls_raise(models, yaw_feedback):
    m, c = models[4], yaw_feedback[4]
    x0 = initial_state(m, c.fixed_point)
    c.reset()
    c(1.0, x0)
    with pytest.raises(ModelInputError, match="went back"):
        c(0.5, x0)
    with pytest.raises(ModelInputError, match="must have"):
        c(2.0, x0[:-1])
    with pytest.raises(ModelInputError, match="NaN"):
        c(2.0, np.full_like(x0, np.nan))
    with pytest.raises(ModelInputError, match="goal_heading_rad"):
        c.set_goal(None)
    with pytest.raises(ModelInputError, match="t_final"):
        simulate_zoh(m, x0, -1.0, c)
    with pytest.raises(ModelInputError, match="LQRController"):
        measure_yaw_rates(m, c, [1.0], [1.4])
    with pytest.raises(ModelInputError, match="same length"):
        measure_yaw_rates(m, c.lqr, [1.0, 0.5], [1.4])
    with pytest.raises(ModelInputError, match="last dimension"):
        heading(m, np.zeros(3))


def test_calibrate_turns_direct_call_is_consistent(models):
    m = models[4]
    c = torque_undulation_controller(m, amplitude=0.0)
    turns = calibrate_turns(m, c, amplitudes=(1.0,), frequencies_hz=(1.4, 0.8),
                            t_final=12.0, fine_scale=0.0)
    assert len(turns[1]) == 1 and turns[1][0].frequency_hz == 1.4
    assert len(turns[-1]) == 1 and turns[-1][0].frequency_hz == 0.8


def test_zoh_loop_flies_the_wind_of_each_period(models):
    """simulate_zoh integrates each period at its own time: a gust starting at 2 s changes the
    motion from then on, and not before (a loop that integrates every period as if it started
    at t = 0 never meets a gust that starts later). Checked against rk4_period stepped here."""
    from snake_glider_sim.model import Gust, Wind
    from snake_glider_sim.model.lqr import lqr_controller
    from snake_glider_sim.model.simulate import rk4_period

    still = models[3]
    fp = still.fixed_point()
    gusty = ChainModel(3, wind=Wind(gusts=[Gust(2.0, 1.0, 10.0, direction=(0, 1, 0))]))
    lqr = lqr_controller(still, fp)
    x0 = initial_state(still, fp, 0.0, 0.0, 0.0)
    a = simulate_zoh(still, x0, 4.0, lqr)
    b = simulate_zoh(gusty, x0, 4.0, lqr)
    before = a.t <= 2.0
    assert np.array_equal(a.x[before], b.x[before])
    assert np.max(np.abs(a.x[-1, 3:5] - b.x[-1, 3:5])) > 1e-3
    # the same periods stepped by hand, the controller fed the air-relative state
    x = x0.copy()
    for k in range(400):
        t = k * 0.01
        x, _ = rk4_period(gusty, x, 0.001, 10, tau=lqr(t, gusty.air_relative_state(t, x)),
                          t0=t)
    assert np.allclose(x, b.x[-1], rtol=0, atol=1e-12)
