"""The compiled fast path (snake_glider_sim.model.kernels) against the NumPy reference and scipy.

* the right-hand side equals the reference implementation to round-off on random states;
* the integrator is scipy's RK45 algorithm: same tableau, and on the same right-hand side the
  same steps (same number of calls) and the same numbers, events included;
* trajectories and stable/diverged outcomes agree with the reference (scipy + NumPy) on a
  sample of the figure 4 grid (the 722-cell comparison is benchmarks/accuracy_fast.py);
* bad input to the batch API gets a ModelInputError naming the problem.
"""
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from scipy.integrate import RK45
from tolerances import divergence_time_bound

from snake_glider_sim.model import (ChainModel, ModelInputError, TravellingWaveGait,
                                    initial_state, lqr_controller, simulate,
                                    torque_undulation_controller)
from snake_glider_sim.model import kernels as fast
from snake_glider_sim.model.kernels import dopri
from snake_glider_sim.model.batch import simulate_batch
from snake_glider_sim.model.simulate import passive_initial_state, rk4_period, rk4_step


def random_state(model, rng):
    n = model.n
    return model.make_state(position=rng.normal(0, 1, 3), euler=rng.uniform(-1.2, 1.2, 3),
                            velocity=rng.normal(0, 4, 3), omega=rng.normal(0, 2, 3),
                            theta=rng.uniform(-2, 2, n - 1), theta_dot=rng.normal(0, 3, n - 1))


@pytest.mark.parametrize("n", [2, 3, 4, 7, 20])
@pytest.mark.parametrize("aero", [True, False])
def test_fast_rhs_equals_reference(n, aero):
    ref = ChainModel(n, aerodynamics=aero, backend="reference")
    fst = ChainModel(n, aerodynamics=aero)
    rng = np.random.default_rng(100 + n)
    for _ in range(30):
        x = random_state(ref, rng)
        tau = rng.normal(0, 1e-3, n - 1)
        a, b = fst.derivatives(0.0, x, tau), ref.derivatives(0.0, x, tau)
        assert np.allclose(a, b, rtol=1e-11, atol=1e-11 * np.abs(b).max())
        thdd = rng.normal(0, 5, n - 1)
        a = fst.derivatives_prescribed(0.0, x, x[ref.slices["theta"]],
                                       x[ref.slices["theta_dot"]], thdd)
        b = ref.derivatives_prescribed(0.0, x, x[ref.slices["theta"]],
                                       x[ref.slices["theta_dot"]], thdd)
        assert np.allclose(a, b, rtol=1e-11, atol=1e-11 * np.abs(b).max())


def test_batched_kernel_equals_single_calls():
    model = ChainModel(4)
    rng = np.random.default_rng(1)
    X = np.array([random_state(model, rng) for _ in range(17)])
    T = rng.normal(0, 1e-3, (17, 3))
    batched = fast.rhs_torque_batch(model._plant, X, T)
    single = np.array([model.derivatives(0.0, x, t) for x, t in zip(X, T)])
    assert np.array_equal(batched, single)


@pytest.mark.parametrize("n", [3, 20])
def test_compiled_rk4_period_equals_rk4_steps(n):
    """The simulator's one-call period (n_sub RK4 substeps in the kernel) takes the very steps
    of rk4_step from Python (same numbers, bit for bit), in torque and prescribed-shape mode;
    the reference backend's period is rk4_step on the NumPy right-hand side."""
    model = ChainModel(n)
    ref = ChainModel(n, backend="reference")
    fp = model.fixed_point()
    rng = np.random.default_rng(n)
    x0 = initial_state(model, fp, 20.0, 10.0)
    tau = fp.torque + rng.normal(0, 1e-3, n - 1)
    dt, n_sub = 1e-3, 10
    x = x0
    for _ in range(n_sub):
        x = rk4_step(model, x, dt, tau=tau)
    got, done = rk4_period(model, x0, dt, n_sub, tau=tau)
    assert done == n_sub and np.array_equal(got, x)
    got_ref, done = rk4_period(ref, x0, dt, n_sub, tau=tau)
    assert done == n_sub and np.allclose(got_ref, x, rtol=1e-10, atol=1e-12)

    s = model.slices
    th, thd, thdd = x0[s["theta"]] + 0.1, rng.normal(0, 1, n - 1), rng.normal(0, 5, n - 1)
    x, shape = x0, (th, thd, thdd)
    for _ in range(n_sub):
        x = rk4_step(model, x, dt, shape=shape)
        shape = (x[s["theta"]], x[s["theta_dot"]], thdd)
    got, done = rk4_period(model, x0, dt, n_sub, shape=(th, thd, thdd))
    assert done == n_sub and np.array_equal(got, x)


def test_compiled_rk4_period_stops_at_a_non_finite_state():
    model = ChainModel(3)
    x0 = model.fixed_point().state
    got, done = rk4_period(model, x0, 1e-3, 5, tau=np.array([np.inf, 0.0]))
    assert done == 0 and np.array_equal(got, x0)


@pytest.mark.parametrize("n", [2, 3, 20])
@pytest.mark.parametrize("aero", [True, False])
def test_compiled_outputs_equal_reference_telemetry(n, aero):
    """The one-call message contents (fast.outputs) are the reference telemetry's numbers,
    and fast.prescribed_torque the reference inverse dynamics."""
    model = ChainModel(n, aerodynamics=aero)
    ref = ChainModel(n, aerodynamics=aero, backend="reference")
    layout = fast.output_layout(n)
    rng = np.random.default_rng(7 + n)
    states = [random_state(model, rng) for _ in range(20)]
    states.append(model.make_state(velocity=(0.0, 0.0, -3.0)))  # flat fall: x' = body x
    for x in states:
        tau = rng.normal(0, 1e-3, n - 1)
        out = np.empty(layout["aero_force"].stop)
        assert fast.outputs(model._plant, x, tau, out)
        tel = ref.telemetry(x)
        expected = {
            "head_position": x[0:3], "orientation": tel.quaternion, "euler": x[3:6],
            "roll_pitch_yaw": np.radians(tel.roll_pitch_yaw_deg), "head_velocity": x[6:9],
            "angular_velocity": x[9:12], "com_velocity": tel.com_velocity,
            "shape_angle": x[ref.slices["theta"]], "shape_rate": x[ref.slices["theta_dot"]],
            "joint_position": tel.joint_position, "joint_velocity": tel.joint_velocity,
            "joint_effort": tau, "link_points": tel.link_points.ravel(),
            "angle_of_attack": np.radians(tel.angle_of_attack_deg),
            "sweep": np.radians(tel.sweep_deg), "aero_force": tel.aero_force.ravel()}
        for name, want in expected.items():
            got = out[layout[name]]
            scale = max(1.0, np.abs(want).max())
            assert np.allclose(got, want, rtol=1e-9, atol=1e-9 * scale), name
        thdd = rng.normal(0, 5, n - 1)
        want = ref.prescribed_torque(x, thdd)
        got = fast.prescribed_torque(model._plant, x, thdd)
        assert np.allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
    bad = states[0].copy()
    bad[6] = np.inf
    assert not fast.outputs(model._plant, bad, np.zeros(n - 1), out)


@pytest.mark.parametrize("n", [2, 3, 20, 100])
def test_torque_map_solve_is_lapacks_bit_for_bit(n):
    """The inverse dynamics' last step (D tau = gen, D = L^T: back substitution in the kernel)
    gives LAPACK's numbers (numpy.linalg.solve, which it replaced) bit for bit, over many
    magnitudes and signs; and the matrix it assumes is the plant's."""
    from snake_glider_sim.model.kernels.dynamics import solve_torque_map
    from snake_glider_sim.model.plant import joint_matrix

    D = ChainModel(n)._plant.torque_map
    assert np.array_equal(D, joint_matrix(n).T)
    rng = np.random.default_rng(n)
    for _ in range(200):
        gen = rng.normal(size=n - 1) * 10.0 ** rng.integers(-8, 8, size=n - 1)
        tau = np.empty(n - 1)
        solve_torque_map(gen, tau)
        assert np.array_equal(tau.view(np.uint64), np.linalg.solve(D, gen).view(np.uint64))


def test_tableau_is_scipys_rk45():
    assert np.allclose(dopri._C, RK45.C, rtol=0, atol=1e-16)
    assert np.allclose(dopri._A, RK45.A[:, :5], rtol=0, atol=1e-15)
    assert np.allclose(dopri._B, RK45.B, rtol=0, atol=1e-16)
    assert np.allclose(dopri._E, RK45.E, rtol=0, atol=1e-16)
    assert np.allclose(dopri._P, RK45.P, rtol=0, atol=1e-15)


@pytest.mark.parametrize("n", [3, 5])
def test_integrator_takes_scipys_steps_on_the_same_rhs(n):
    """Vacuum chain tumbling (zero torque: the very same compiled, smooth right-hand side both
    ways): the compiled loop and solve_ivp take the same steps and give the same numbers.

    (With aerodynamics the right-hand side has kinks, from the piecewise-linear coefficient
    table and |u_c|; a step across one is accepted or rejected on an error norm that
    round-off can tip, so there the step sequences may part: see the next tests.)"""
    model = ChainModel(n, aerodynamics=False)
    x0 = model.make_state(velocity=(5.0, 0.0, -1.0), omega=(0.5, -0.3, 0.8),
                          theta=np.linspace(0.3, -0.5, n - 1),
                          theta_dot=np.linspace(1.0, -2.0, n - 1))
    a = simulate(model, x0, 3.0, integrator="compiled")
    b = simulate(model, x0, 3.0, integrator="scipy")
    assert a.nfev == b.nfev
    assert np.allclose(a.x, b.x, rtol=1e-10, atol=1e-10)


def test_divergence_event_matches_scipy():
    """Open loop the fixed point is unstable: the chain topples; both find the same time to
    within their global errors (tolerances.divergence_time_bound: 2 C rtol, C measured for
    this trajectory on two OpenBLAS core types) and stop exactly on the 80 deg line."""
    model = ChainModel(3)
    x0 = initial_state(model, model.fixed_point(), 20.0, 20.0, 0.02)
    a = simulate(model, x0, 15.0, integrator="compiled")
    b = simulate(model, x0, 15.0, integrator="scipy")
    assert a.diverged and b.diverged
    assert abs(a.divergence_time - b.divergence_time) <= divergence_time_bound(1e-6)
    assert np.degrees(max(abs(a.x[-1, 3]), abs(a.x[-1, 4]))) == pytest.approx(80.0, abs=1e-6)
    tight = dict(rtol=1e-10, atol=1e-12)
    c = simulate(model, x0, 15.0, integrator="compiled", **tight)
    d = simulate(model, x0, 15.0, integrator="scipy", **tight)
    assert abs(c.divergence_time - d.divergence_time) <= divergence_time_bound(tight["rtol"])
    # Starting past the limit: both say diverged at t = 0 (a crossing never happens).
    x85 = initial_state(model, model.fixed_point(), 85.0, 0.0, 0.02)
    for integrator in ("compiled", "scipy"):
        tr = simulate(model, x85, 15.0, integrator=integrator)
        assert tr.diverged and tr.divergence_time == 0.0 and tr.t.tolist() == [0.0]


def test_each_trajectory_stops_at_its_own_event():
    model = ChainModel(3)
    ctrl = lqr_controller(model)
    X0 = np.array([initial_state(model, ctrl.fixed_point, a, 10.0, 0.02)
                   for a in (0.0, 20.0, 60.0, 75.0, 85.0)])
    r = simulate_batch(model, X0, 15.0, ctrl, output_dt=0.1)
    # A start past the limit has reached it: diverged at t = 0, where it stands.
    assert r.diverged[4] and r.t_end[4] == 0.0 and r.divergence_time[4] == 0.0
    assert np.array_equal(r.x_final[4], X0[4]) and np.all(np.isnan(r.x[4, 1:]))
    r = simulate_batch(model, X0[:4], 15.0, ctrl, output_dt=0.1)
    assert list(r.diverged) == [False, False, True, True]
    assert np.all(r.t_end[:2] == 15.0) and np.all(r.t_end[2:] < 15.0)
    assert np.all(np.isnan(r.divergence_time[:2]))
    assert np.allclose(r.divergence_time[2:], r.t_end[2:])
    edge = np.degrees(np.max(np.abs(r.x_final[2:, 3:5]), axis=1))
    assert np.allclose(edge, 80.0, atol=1e-6)
    # Samples stop at the event (NaN after), and the peaks cover what was sampled.
    k = int(np.sum(r.t <= r.t_end[2]))
    assert np.all(np.isfinite(r.x[2, :k])) and np.all(np.isnan(r.x[2, k:]))
    assert np.all(np.degrees(r.peak_phi[:2]) >= np.degrees(np.nanmax(np.abs(r.x[:2, :, 3]),
                                                                      axis=1)) - 1e-6)


@pytest.mark.parametrize("n", [3, 4])
def test_closed_loop_trajectory_agrees_with_reference(n):
    """LQR + torque undulation from figure 3's start: compiled vs scipy + NumPy reference.

    At rtol 1e-10 the two agree to 1e-6 rad over 5 s (differences are round-off grown by the
    unstable open loop, not the method); at the default rtol 1e-6 both are within the same
    distance (5e-4 rad) of the tight reference, i.e. the fast path is as accurate as the
    reference integrator."""
    fst, ref = ChainModel(n), ChainModel(n, backend="reference")
    ctrl = torque_undulation_controller(fst, amplitude=0.5)
    x0 = initial_state(fst, ctrl.fixed_point, 30.0, 40.0, 0.02)
    tight = dict(rtol=1e-10, atol=1e-12)
    a = simulate(fst, x0, 5.0, controller=ctrl, **tight)
    b = simulate(ref, x0, 5.0, controller=ctrl, integrator="scipy", **tight)
    assert np.abs(a.x[:, 3:12] - b.x[:, 3:12]).max() < 1e-6
    c = simulate(fst, x0, 5.0, controller=ctrl)
    d = simulate(ref, x0, 5.0, controller=ctrl, integrator="scipy")
    err_fast = np.abs(c.x[:, 3:5] - b.x[:, 3:5]).max()
    err_ref = np.abs(d.x[:, 3:5] - b.x[:, 3:5]).max()
    assert err_fast < 5e-4 and err_ref < 5e-4, (err_fast, err_ref)


def _reference_outcome(args):
    x0, amp = args
    ref = ChainModel(3, backend="reference")
    fp = ChainModel(3).fixed_point()
    c = torque_undulation_controller(ref, fp, amplitude=amp)
    return simulate(ref, x0, 15.0, controller=c, integrator="scipy").diverged


def test_outcomes_equal_reference_on_a_grid_sample():
    """Stable/diverged as the paper defines it, compiled batch vs scipy + NumPy reference,
    on 12 cells of figure 4's n = 3 grid (LQR alone and with undulation)."""
    fst, ref = ChainModel(3), ChainModel(3, backend="reference")
    ctrl = torque_undulation_controller(fst, amplitude=0.0)
    cells = [(phi, psi, amp) for phi in (0.0, 50.0, 80.0) for psi in (20.0, 70.0)
             for amp in (0.0, 1.0)]
    X0 = np.array([initial_state(fst, ctrl.fixed_point, p, s, 0.02) for p, s, _ in cells])
    amps = np.array([c[2] for c in cells])
    r = simulate_batch(fst, X0, 15.0, ctrl, amplitude=amps)
    with ProcessPoolExecutor(2) as pool:
        expected = list(pool.map(_reference_outcome, [(x0, amp) for x0, amp in zip(X0, amps)]))
    assert list(r.diverged) == expected
    assert 0 < sum(expected) < len(expected)  # the sample holds both outcomes


def test_gait_mode_converges_to_the_reference():
    """Prescribed shape (equation 7), n = 6, 0.3 s: compiled vs scipy + NumPy reference.

    The gait drives the strips across the kinks of the coefficient table all the time, so the
    two step sequences part by round-off (above); what must hold is that both converge to the
    same solution: the difference shrinks with the tolerance, to below 1e-6 at rtol 1e-10."""
    fst, ref = ChainModel(6), ChainModel(6, backend="reference")
    gait = TravellingWaveGait(6, 1.6)
    x0 = passive_initial_state(fst, gait)
    diffs = []
    for rtol in (1e-7, 1e-10):
        a = simulate(fst, x0, 0.3, gait=gait, rtol=rtol, atol=rtol * 1e-2)
        b = simulate(ref, x0, 0.3, gait=gait, integrator="scipy", rtol=rtol, atol=rtol * 1e-2)
        diffs.append(np.abs(a.x - b.x).max())
    assert diffs[1] < 1e-6 and diffs[1] < diffs[0] / 50, diffs
    assert np.allclose(a.tau, b.tau, rtol=1e-5, atol=1e-8)


def test_batch_bad_input_is_named():
    model = ChainModel(3)
    ctrl = lqr_controller(model)
    x0 = ctrl.fixed_point.state
    with pytest.raises(ModelInputError, match=r"shape \(B, 16\)"):
        simulate_batch(model, np.zeros((2, 15)), 1.0, ctrl)
    bad = np.tile(x0, (3, 1))
    bad[1, 4] = np.nan
    with pytest.raises(ModelInputError, match="initial state 1 contains NaN"):
        simulate_batch(model, bad, 1.0, ctrl)
    with pytest.raises(ModelInputError, match="one entry per initial state"):
        simulate_batch(model, np.tile(x0, (3, 1)), 1.0, ctrl, amplitude=[0.1, 0.2])
    with pytest.raises(ModelInputError, match="amplitude must be finite and >= 0"):
        simulate_batch(model, x0, 1.0, ctrl, amplitude=-1.0)
    with pytest.raises(ModelInputError, match="use simulate"):
        simulate_batch(model, x0, 1.0, lambda t, x: np.zeros(2))
    with pytest.raises(ModelInputError, match="t_final must be a positive number"):
        simulate_batch(model, x0, -1.0, ctrl)
    with pytest.raises(ModelInputError, match="backend must be one of"):
        ChainModel(3, backend="gpu")
    with pytest.raises(ModelInputError, match="integrator must be one of"):
        simulate(model, x0, 1.0, integrator="euler")
    with pytest.raises(ModelInputError, match="compiled integrator runs RK45"):
        simulate(model, x0, 1.0, controller=lambda t, x: np.zeros(2), integrator="compiled")
