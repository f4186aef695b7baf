"""The simulator node's core without ROS (issue #20 item 1): the held command
(model/command_hold.py), the wind schedule (model/wind_schedule.py) and the run
(model/simulator.py) that the node hosts. The node's own tests keep what is ROS (messages,
services, DDS); the rules of the command and the run are checked here, directly.

Oracles independent of the code under test: a ChainSimulator driven by hand with the same
torques (test_stepper checks that one against the NumPy reference), the shape maps of the
model, the wind's own velocity(t).
"""
import math

import numpy as np
import pytest

from snake_glider_sim.model import ChainModel, Gust, ModelInputError, Parameters
from snake_glider_sim.model.command_hold import CommandHold, CommandRefused
from snake_glider_sim.model.simulator import Simulator
from snake_glider_sim.model.stepper import DIVERGED, FAILED, RUNNING, ChainSimulator
from snake_glider_sim.model.wind_schedule import MAX_GUSTS, WindSchedule

#: The simulator's parameters a Simulator reads (the node's defaults, sim_parameters).
CFG = dict(n_links=3, initial_condition="perturbed", command_mode="effort", rate_hz=100.0,
           step_dt=0.001, divergence_deg=80.0, on_divergence="freeze", end_time_s=0.0,
           lockstep=False, wait_for_command=True, wind_x_m_s=0.0, wind_y_m_s=0.0,
           wind_z_m_s=0.0, phi_i_deg=30.0, psi_i_deg=40.0, velocity_deviation=0.02,
           passive_frequency_hz=1.6)


def _hold(mode="effort", n=3):
    model = ChainModel(n)
    return model, CommandHold(model, mode, model.fixed_point().state)


def test_joints_are_taken_by_name_in_any_order_and_torques_clamped():
    model, hold = _hold(n=4)
    names = list(model.joint_names)
    clamped = hold.take_command(names[::-1], "effort", ([0.01, -0.02, 0.5],), 0.0, 0.05)
    np.testing.assert_array_equal(hold.effort, [0.05, -0.02, 0.01])
    assert clamped == "|effort| above max_effort = 0.05 N m"
    assert hold.take_command(names, "effort", ([0.0, 0.01, 0.0],), 0.0, 0.05) is None


def test_a_trajectory_is_taken_by_joint_name_in_any_order_as_points_or_as_arrays():
    """The same trajectory in the model's joint order and reversed, as points (the general
    path) and as arrays (take_trajectory_values, the fast path): the same samples."""
    model, hold = _hold("position", n=4)
    names = list(model.joint_names)
    rng = np.random.default_rng(3)
    values = rng.normal(size=(3, 2, 3))  # (positions, velocities, accelerations) x 2 points
    times = [0.0, 0.05]
    got = []
    for order in (slice(None), slice(None, None, -1)):
        for as_arrays in (False, True):
            _, hold = _hold("position", n=4)
            v = values[:, :, order]
            if as_arrays:
                hold.take_trajectory_values(names[order], times, v.copy(), 1.0, 1.0)
            else:
                points = [(v[0, k], v[1, k], v[2, k], times[k]) for k in range(2)]
                hold.take_trajectory(names[order], points, 1.0, 1.0)
            got.append(np.concatenate(hold.trajectory.sample(1.02)))
    for other in got[1:]:
        np.testing.assert_array_equal(other, got[0])
    np.testing.assert_array_equal(hold.trajectory.sample(1.05)[0], values[0, 1])
    with pytest.raises(CommandRefused) as exc:  # (one value short per point)
        hold.take_trajectory_values(names, times, values[:, :, :2], 2.0, 2.0)
    assert exc.value.kind == "wrong_joint_count"


@pytest.mark.parametrize("names, mode, arrays, kind", [
    (["joint_1"], "effort", ([0.0],), "wrong_joint_count"),
    (["joint_1", "joint_9"], "effort", ([0.0, 0.0],), "unknown_joint_names"),
    (["joint_1", "joint_2"], "position", ([0.0] * 2,) * 3, "wrong_mode"),
    (["joint_1", "joint_2"], None, ([0.0] * 2,) * 3, "wrong_mode"),
    (["joint_1", "joint_2"], "effort", ([0.0, 0.0, 0.0],), "wrong_joint_count"),
    (["joint_1", "joint_2"], "effort", ([0.0, math.nan],), "non_finite"),
    (["joint_1", "joint_2"], "effort", ([0.0, -math.inf],), "non_finite"),
])
def test_a_command_that_cannot_be_taken_is_refused_and_the_hold_unchanged(names, mode,
                                                                          arrays, kind):
    _, hold = _hold()
    before = hold.effort.copy()
    with pytest.raises(CommandRefused) as exc:
        hold.take_command(names, mode, arrays, 0.0, 0.05, mode_label=7)
    assert exc.value.kind == kind
    np.testing.assert_array_equal(hold.effort, before)


def test_stamps_must_not_go_back_and_are_capped_at_the_sim_time():
    _, hold = _hold()
    names = ["joint_1", "joint_2"]
    hold.book(5.0, t=2.0)  # (a command from before a reset, stamped ahead of the clock)
    assert hold.last_stamp_s == 2.0 and hold.answered(2.0) and not hold.answered(2.01)
    with pytest.raises(CommandRefused, match="older than the last accepted") as exc:
        hold.take_command(names, "effort", ([0.0, 0.0],), 1.0, 0.05)
    assert exc.value.kind == "out_of_order_stamp"
    hold.take_command(names, "effort", ([0.0, 0.0],), 2.0 - 1e-10, 0.05)  # (within slack)


def test_a_position_command_sets_the_shape_and_the_period_keeps_the_shape_reached():
    model, hold = _hold("position")
    q = np.array([0.1, -0.2])
    hold.take_command(model.joint_names, "position", (q, [0.0, 0.0], [0.0, 0.0]), 0.0, 0.05)
    np.testing.assert_array_equal(hold.shape[0], model.shape_from_joint_positions(q))
    core = ChainSimulator(model, model.fixed_point().state)
    assert hold.advance(core, 0.01, 0.001, 80.0) == "stepped"
    s = model.slices
    np.testing.assert_array_equal(hold.shape[0], core.x[s["theta"]])
    np.testing.assert_array_equal(hold.shape[1], core.x[s["theta_dot"]])


def test_a_trajectory_is_sampled_at_each_period_start_and_a_zero_stamp_starts_now():
    model, hold = _hold("position")
    names = list(model.joint_names)
    points = [([0.0, 0.0], [0.0, 0.0], [0.0, 0.0], 0.0),
              ([0.2, -0.2], [0.0, 0.0], [0.0, 0.0], 0.5)]
    hold.take_trajectory(names, points, 0.0, t=1.0)
    assert hold.trajectory.end_s == 1.5
    with pytest.raises(CommandRefused) as exc:
        _, effort_hold = _hold("effort")
        effort_hold.take_trajectory(names, points, 0.0, t=0.0)
    assert exc.value.kind == "wrong_mode"
    for bad, kind in (([], "bad_trajectory"),
                      ([([0.0], [0.0, 0.0], [0.0, 0.0], 0.0)], "wrong_joint_count"),
                      ([([math.nan, 0.0], [0.0, 0.0], [0.0, 0.0], 0.0)], "non_finite")):
        with pytest.raises(CommandRefused) as exc:
            hold.take_trajectory(names, bad, 0.0, t=1.0)
        assert exc.value.kind == kind
    assert hold.trajectory.end_s == 1.5  # (the refused ones changed nothing)


def test_the_safe_state_is_limp_joints_or_the_shape_held_still():
    model, hold = _hold("position")
    hold.take_command(model.joint_names, "position", ([0.1, 0.1], [1.0, 1.0], [2.0, 2.0]),
                      0.0, 0.05)
    theta = hold.shape[0].copy()
    hold.safe_state()
    np.testing.assert_array_equal(hold.shape[0], theta)
    assert not hold.shape[1].any() and not hold.shape[2].any() and not hold.effort.any()
    assert hold.trajectory is None


def test_started_gusts_drop_the_ended_ones_and_are_bounded():
    schedule = WindSchedule((1.0, 0.0, 0.0), [Gust(0.0, 2.0, 9.0, (0.0, 0.0, 1.0))])
    g = schedule.start(10.0, 0.5, 3.0, 9.0, (0.0, 1.0, 0.0))
    assert g.start_s == 10.5
    wind = schedule.wind()
    np.testing.assert_allclose(wind.velocity(11.0), [1.0, 3.0, 0.0], atol=1e-12)
    schedule.start(100.0, 0.0, 1.0, 9.0, (0.0, 1.0, 0.0))
    assert len(schedule.started) == 1  # (the first had ended by t = 100 s)
    for bad in (-1.0, math.inf, 2e6):
        with pytest.raises(ModelInputError, match="delay_s"):
            schedule.start(0.0, bad, 1.0, 9.0, (0.0, 1.0, 0.0))
    full = WindSchedule((0.0, 0.0, 0.0), [Gust(0.0, 1.0, 9.0)] * (MAX_GUSTS - 1))
    full.start(0.0, 0.0, 1.0, 9.0, (0.0, 1.0, 0.0))
    with pytest.raises(ModelInputError, match=f"at most {MAX_GUSTS} gusts"):
        full.start(0.0, 0.0, 1.0, 9.0, (0.0, 1.0, 0.0))
    assert len(full.started) == 1


def _sim(**cfg):
    return Simulator(dict(CFG, **cfg), Parameters(), lambda heading_rad: [])


def test_a_run_integrates_the_held_command_as_the_core_does():
    """Ten periods of the run with a held torque equal ten ChainSimulator periods driven by
    hand from the same initial state, bit for bit (the run adds rules, not physics)."""
    sim = _sim()
    core = ChainSimulator(sim.model, sim.x.copy())
    sim.hold.take_command(sim.model.joint_names, "effort", ([2e-3, -1e-3],), 0.0, 0.05)
    for _ in range(10):
        assert sim.advance() == "stepped"
        core.advance(0.01, 0.001, 80.0, tau=np.array([2e-3, -1e-3]))
    np.testing.assert_array_equal(sim.x, core.x)
    assert sim.t == core.t and sim.steps == 10


def test_waiting_pause_and_the_end_of_a_run():
    sim = _sim(lockstep=True, end_time_s=0.02)
    assert sim.waiting(commanded=False) and sim.flying() and not sim.at_end()
    sim.hold.book(0.0, sim.t)
    assert not sim.waiting(commanded=True)
    sim.advance()
    assert sim.waiting(commanded=True)  # (lockstep: no command for t = 0.01 yet)
    sim.paused = True
    assert not sim.flying() and sim.status_now() == 2
    sim.paused = False
    sim.hold.book(sim.t, sim.t)
    sim.advance()
    assert sim.at_end()


def test_a_state_that_cannot_be_published_freezes_the_chain_at_the_last_good_one():
    """No non-finite number is ever published: the state values of a NaN state are those of
    the last state that gave finite ones, with status FAILED."""
    sim = _sim()
    good, _, _ = sim.state_values()
    good = good.copy()
    x_good = sim.x.copy()
    bad = sim.x.copy()
    bad[0] = math.nan
    sim.x = bad
    values, status, failed_now = sim.state_values()
    assert failed_now and status == FAILED and sim.status == FAILED
    np.testing.assert_array_equal(sim.x, x_good)
    np.testing.assert_array_equal(values, good)
    assert np.all(np.isfinite(values))


def test_a_reset_makes_a_new_chain_and_clears_the_started_gusts():
    sim = _sim(on_divergence="reset")
    sim.start_gust(0.0, 2.0, 9.0, (0.0, 1.0, 0.0))
    assert len(sim.model.wind.gusts) == 1
    sim.reset(5, "fixed_point")
    assert sim.model.n == 5 and sim.t == 0.0 and sim.status == RUNNING
    assert len(sim.model.wind.gusts) == 0
    np.testing.assert_array_equal(sim.x, sim.model.fixed_point().state)
    with pytest.raises(ModelInputError):
        sim.reset(1, "fixed_point")
    assert sim.model.n == 5  # (refused: nothing changed)


def test_a_topple_is_reported_and_the_chain_frozen():
    sim = _sim(phi_i_deg=70.0, psi_i_deg=70.0)
    outcome, k = "stepped", 0
    while outcome == "stepped" and k < 1000:
        outcome, k = sim.advance(), k + 1
    assert outcome == "diverged" and sim.status == DIVERGED
    x, t = sim.x.copy(), sim.t
    sim.tick_frozen()  # (the clock goes on, the state stays)
    assert sim.t == pytest.approx(t + 0.01) and np.array_equal(sim.x, x)
    assert not sim.flying()


@pytest.mark.parametrize("integrator", ["zoh", "dopri"])
def test_glide_offline_flies_the_core_by_default(capsys, integrator):
    """The library's main job without ROS flies the sim node's core (zero-order hold, as a
    lockstep glide does) unless asked for the paper's continuous feedback; its summary is
    that run's final state."""
    from snake_glider_sim import glide_offline
    from snake_glider_sim.model import initial_state, lqr_controller, simulate
    from snake_glider_sim.model.zoh import simulate_zoh

    assert glide_offline.main(["--duration", "1", "--integrator", integrator]) == 0
    out = capsys.readouterr().out
    model = ChainModel(3)
    ctrl = lqr_controller(model)
    x0 = initial_state(model, ctrl.fixed_point, 30.0, 40.0, 0.02)
    tr = simulate_zoh(model, x0, 1.0, ctrl) if integrator == "zoh" else \
        simulate(model, x0, 1.0, controller=ctrl)
    assert f"({integrator})" in out
    assert f"phi = {np.degrees(tr.x[-1, 3]):.3f} deg" in out, out
