"""Wind in the model library (issue 13, part 1): the gust profile, input checks, the two
statements of the equations in wind, and the invariant of a uniform steady wind.

The invariant (Galilean): in a steady wind W the motion relative to the air mass is the
still-air motion. Starting from the still-air initial state with C W added to the body
velocity, the windy trajectory has r(t) = r_still(t) + W t, v(t) = v_still(t) + C(t) W and
every other entry equal; checked for n = 3 (LQR, torque mode) on the compiled batch
integrator and on scipy with the NumPy reference, for n = 20 (kinematic gait, prescribed
shape) and through the fixed-step RK4.
"""
import numpy as np
import pytest
from scipy.integrate import quad

from snake_glider_sim.model import (ChainModel, Gust, ModelInputError, TravellingWaveGait, Wind,
                                    initial_state, lqr_controller, simulate, simulate_batch)
from snake_glider_sim.model import kernels as fast
from snake_glider_sim.model.batch import batch_derivatives
from snake_glider_sim.model.simulate import passive_initial_state, rk4_period, rk4_step

STEADY = np.array([3.0, -2.0, 1.5])  # m/s, inertial: a wind with all three components


def dcm(phi, psi, chi):
    """C = Rx(phi) Ry(psi) Rz(chi), inertial -> body, built from elementary rotations here
    (independently of the code under test)."""
    def rx(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0], [0, c, s], [0, -s, c]])

    def ry(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])

    def rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])

    return rx(phi) @ ry(psi) @ rz(chi)


def windy_start(model, x0, W):
    """x0 with C W added to the body velocity (same motion relative to the air)."""
    x = np.array(x0, dtype=float)
    x[6:9] += dcm(*x[3:6]) @ W
    return x


def assert_air_relative_equal(model, t, x_still, x_wind, W, tol_pos, tol):
    """r_wind - W t = r_still, v_wind - C W = v_still, all else equal (row per time)."""
    assert x_still.shape == x_wind.shape and len(t) == len(x_still) > 2
    pos_err = np.abs(x_wind[:, 0:3] - np.outer(t, W) - x_still[:, 0:3]).max()
    v_air = np.array([x[6:9] - dcm(*x[3:6]) @ W for x in x_wind])
    vel_err = np.abs(v_air - x_still[:, 6:9]).max()
    rest_err = np.abs(x_wind[:, 3:6] - x_still[:, 3:6]).max()
    rest_err = max(rest_err, np.abs(x_wind[:, 9:] - x_still[:, 9:]).max())
    assert pos_err < tol_pos, pos_err
    assert vel_err < tol, vel_err
    assert rest_err < tol, rest_err
    # And the wind did change the inertial motion (the check is not vacuous).
    assert np.abs(x_wind[-1, 0:3] - x_still[-1, 0:3]).max() > 0.5 * np.abs(W).max() * t[-1]


# ------------------------------------------------------------------ the gust profile
def test_gust_profile_zero_outside_peak_at_middle_integral():
    g = Gust(start_s=1.25, peak_m_s=6.0, length_m=18.0, direction=(0.0, 3.0, 4.0),
             encounter_speed_m_s=9.0)
    T = 18.0 / 9.0
    assert g.duration_s == pytest.approx(T)
    np.testing.assert_allclose(g.direction, [0.0, 0.6, 0.8], rtol=0, atol=1e-15)
    assert np.linalg.norm(g.direction) == pytest.approx(1.0, abs=1e-15)
    before = np.linspace(-5.0, 1.25, 50)
    after = np.linspace(1.25 + T, 20.0, 50)
    assert np.all(g.speed(before) == 0.0) and np.all(g.speed(after) == 0.0)
    assert np.all(g.velocity(before) == 0.0)
    assert g.speed(1.25 + T / 2) == pytest.approx(6.0, rel=1e-14)
    np.testing.assert_allclose(g.velocity(1.25 + T / 2), [0.0, 3.6, 4.8], rtol=1e-14)
    inside = np.linspace(1.25, 1.25 + T, 401)
    s = g.speed(inside)
    assert np.all(s >= 0.0) and s.max() == pytest.approx(6.0)
    assert np.all(np.diff(s[:200]) > 0) and np.all(np.diff(s[201:]) < 0)  # up, then down
    integral, _ = quad(lambda t: float(g.speed(t)), 0.0, 5.0, points=[1.25, 1.25 + T],
                       epsabs=1e-12)
    assert integral == pytest.approx(6.0 * T / 2.0, rel=1e-10)
    # Vectorised velocity: (k, 3).
    assert g.velocity(inside).shape == (401, 3)


def test_wind_sums_steady_and_gusts_and_kernel_agrees():
    g1 = Gust(0.5, 4.0, 9.0, direction=(0.0, 0.0, -2.0))
    g2 = Gust(0.8, 2.0, 27.0, direction=(1.0, 1.0, 0.0), encounter_speed_m_s=10.0)
    w = Wind(STEADY, [g1, g2])
    assert not w.is_still and not w.is_steady
    assert Wind.still().is_still and Wind(STEADY).is_steady
    assert Wind(gusts=[Gust(0.0, 0.0, 5.0)]).is_still   # a zero-peak gust moves no air
    rng = np.random.default_rng(3)
    ts = np.concatenate([rng.uniform(-1.0, 5.0, 40), [0.5, 1.0, 1.5, 0.8, 3.5]])
    arr = w.to_array()
    assert arr.dtype == np.float64 and arr.shape == (3 + 8 * 2,)
    for t in ts:
        want = STEADY + g1.velocity(t) + g2.velocity(t)
        np.testing.assert_allclose(w.velocity(t), want, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(fast.wind_velocity(arr, float(t)), want, rtol=1e-13,
                                   atol=1e-13)
    np.testing.assert_array_equal(w.velocity(ts)[3], w.velocity(ts[3]))
    # Zero rows appended are inert (the batch's padding).
    padded = np.concatenate([arr, np.zeros(16)])
    np.testing.assert_array_equal(fast.wind_velocity(padded, 0.9), fast.wind_velocity(arr, 0.9))
    assert w.with_gust(Gust(2.0, 1.0, 9.0)).to_array().size == 3 + 8 * 3
    assert ChainModel(3).wind == Wind.still() and ChainModel(3, wind=None).wind.is_still


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("kwargs, field", [
    (dict(start_s=np.nan, peak_m_s=1.0, length_m=9.0), "start_s"),
    (dict(start_s=1e300, peak_m_s=1.0, length_m=9.0), "start_s"),
    (dict(start_s="soon", peak_m_s=1.0, length_m=9.0), "start_s"),
    (dict(start_s=0.0, peak_m_s=np.inf, length_m=9.0), "peak_m_s"),
    (dict(start_s=0.0, peak_m_s=-1.0, length_m=9.0), "peak_m_s"),
    (dict(start_s=0.0, peak_m_s=250.0, length_m=9.0), "peak_m_s"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=-9.0), "length_m"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=0.0), "length_m"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=1e12), "length_m"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=np.nan), "length_m"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=1e-6), "duration"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=9.0, encounter_speed_m_s=0.0),
     "encounter_speed_m_s"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=9.0, encounter_speed_m_s=1e5),
     "encounter_speed_m_s"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=9.0, direction=(0.0, 0.0, 0.0)), "direction"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=9.0, direction=(1.0, np.nan, 0.0)),
     "direction"),
    (dict(start_s=0.0, peak_m_s=1.0, length_m=9.0, direction=(1.0, 0.0)), "direction"),
])
def test_bad_gust_names_the_field(kwargs, field):
    with pytest.raises(ModelInputError, match=field):
        Gust(**kwargs)


def test_extreme_finite_direction_is_normalised():
    for d in ((1e308, 1e308, 0.0), (1e-320, 0.0, 0.0), (-5e-300, 5e-300, 5e-300)):
        g = Gust(0.0, 1.0, 9.0, direction=d)
        assert np.all(np.isfinite(g.direction))
        assert np.linalg.norm(g.direction) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("make, field", [
    (lambda: Wind(steady_m_s=(np.nan, 0, 0)), "steady_m_s"),
    (lambda: Wind(steady_m_s=(1e200, 0, 0)), "steady_m_s"),
    (lambda: Wind(steady_m_s=(80.0, 80.0, 0.0)), "steady_m_s"),
    (lambda: Wind(steady_m_s=(1.0, 2.0)), "steady_m_s"),
    (lambda: Wind(gusts=[1.0]), "gusts"),
    (lambda: Wind(gusts=5), "gusts"),
    (lambda: ChainModel(3, wind=(1.0, 0.0, 0.0)), "wind"),
    (lambda: ChainModel(3, wind=Wind(STEADY)).derivatives(np.nan, ChainModel(3).make_state(
        velocity=(8, 0, -3))), "time"),
    (lambda: rk4_step(ChainModel(3), ChainModel(3).make_state(velocity=(8, 0, -3)), 1e-3,
                      t0=np.inf), "time"),
    (lambda: simulate_batch(ChainModel(3), np.tile(ChainModel(3).make_state(), (2, 1)), 0.1,
                            winds=[None]), "winds"),
    (lambda: simulate_batch(ChainModel(3), np.tile(ChainModel(3).make_state(), (2, 1)), 0.1,
                            winds=[None, "calm"]), r"winds\[1\]"),
    (lambda: simulate_batch(ChainModel(3), ChainModel(3).make_state()[None, :], 0.1,
                            feedback="gps"), "feedback"),
])
def test_bad_wind_input_names_the_field(make, field):
    with pytest.raises(ModelInputError, match=field):
        make()


# ------------------------------------------------------------------ both statements agree
def random_state(model, rng):
    n = model.n
    return model.make_state(position=rng.normal(0, 5, 3), euler=rng.uniform(-0.6, 0.6, 3),
                            velocity=(8.0, 0.5, -3.0) + rng.normal(0, 1.0, 3),
                            omega=rng.normal(0, 0.8, 3), theta=rng.uniform(-1.0, 1.0, n - 1),
                            theta_dot=rng.normal(0, 1.5, n - 1))


GUSTY = Wind(STEADY, [Gust(0.0, 7.0, 18.0, direction=(0.3, 1.0, 0.5)),
                      Gust(0.4, 3.0, 9.0, direction=(0.0, 0.0, 1.0))])


@pytest.mark.parametrize("n", [3, 4, 20])
def test_reference_and_compiled_agree_in_wind(n):
    ref = ChainModel(n, backend="reference", wind=GUSTY)
    fst = ChainModel(n, wind=GUSTY)
    still = ChainModel(n)
    rng = np.random.default_rng(n)
    for _ in range(5):
        x = random_state(ref, rng)
        t = rng.uniform(0.1, 1.9)           # the first gust is blowing (and the second, often)
        tau = rng.normal(0, 0.05, n - 1)
        thdd = rng.normal(0, 2.0, n - 1)
        th, thd = x[12:12 + n - 1], x[12 + n - 1:]
        want = ref.derivatives(t, x, tau)
        sc = 1e-11 * np.abs(want).max()
        np.testing.assert_allclose(fst.derivatives(t, x, tau), want, rtol=1e-11, atol=sc)
        want_p = ref.derivatives_prescribed(t, x, th, thd, thdd)
        sc_p = 1e-11 * np.abs(want_p).max()
        np.testing.assert_allclose(fst.derivatives_prescribed(t, x, th, thd, thdd), want_p,
                                   rtol=1e-11, atol=sc_p)
        want_tau = ref.prescribed_torque(x, thdd, t=t)
        np.testing.assert_allclose(
            fast.prescribed_torque_wind(fst._plant, x, thdd, t, GUSTY.to_array()),
            want_tau, rtol=1e-9, atol=1e-9 * np.abs(want_tau).max())
        # The wind matters: the still-air derivatives differ.
        assert np.abs(still.derivatives(t, x, tau) - want).max() > 1e-3
        # Batch at one time, both backends.
        X, T = np.stack([x, x]), np.stack([tau, tau])
        np.testing.assert_allclose(batch_derivatives(fst, X, T, t=t)[1], want, rtol=1e-11,
                                   atol=sc)
        np.testing.assert_allclose(batch_derivatives(ref, X, T, t=t)[0], want, rtol=1e-13,
                                   atol=1e-13)


def test_derivatives_equal_the_still_air_ones_on_the_air_relative_state():
    """An independent statement of the physics at one state: the drift of the aerodynamic
    part depends on the velocity relative to the air only, so moving the state's body velocity
    by C w leaves the accelerations of a windless chain at the air-relative state, up to the
    velocity-product terms (omega x v), which use the inertial velocity."""
    n = 4
    rng = np.random.default_rng(11)
    wind = Wind(STEADY)
    windy = ChainModel(n, backend="reference", wind=wind)
    still = ChainModel(n, backend="reference")
    for _ in range(3):
        x = random_state(still, rng)
        Cw = dcm(*x[3:6]) @ STEADY
        x_w = x.copy()
        x_w[6:9] += Cw
        d_w, d_s = windy.derivatives(0.7, x_w, None), still.derivatives(0.7, x, None)
        # dv/dt (body) of the windy state = dv_still/dt - omega x (C W): the body components
        # of a constant inertial vector rotate with the body.
        np.testing.assert_allclose(d_w[6:9], d_s[6:9] - np.cross(x[9:12], Cw), rtol=1e-10,
                                   atol=1e-10)
        np.testing.assert_allclose(d_w[9:], d_s[9:], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(d_w[0:3], d_s[0:3] + STEADY, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d_w[3:6], d_s[3:6], rtol=1e-13, atol=1e-13)


def test_outputs_and_telemetry_use_the_air_velocity():
    n = 3
    ref = ChainModel(n, backend="reference", wind=GUSTY)
    fst = ChainModel(n, wind=GUSTY)
    rng = np.random.default_rng(5)
    layout = fast.output_layout(n)
    size = max(s.stop for s in layout.values())
    for _ in range(3):
        x = random_state(ref, rng)
        t = rng.uniform(0.1, 1.5)
        out = np.zeros(size)
        assert fast.outputs_wind(fst._plant, x, np.zeros(n - 1), out, t, GUSTY.to_array())
        tel = ref.telemetry(x, t=t)
        np.testing.assert_allclose(out[layout["angle_of_attack"]],
                                   np.radians(tel.angle_of_attack_deg), atol=1e-11)
        np.testing.assert_allclose(out[layout["sweep"]], np.radians(tel.sweep_deg), atol=1e-7)
        np.testing.assert_allclose(out[layout["aero_force"]], tel.aero_force.ravel(),
                                   rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(out[layout["com_velocity"]], tel.com_velocity, atol=1e-12)
        np.testing.assert_allclose(tel.wind_velocity, GUSTY.velocity(t), rtol=1e-15)
        np.testing.assert_allclose(tel.com_air_velocity, tel.com_velocity - GUSTY.velocity(t))
        # Angle of attack from the air-relative centre velocity of link 1, computed here.
        still_tel = ChainModel(n, backend="reference").telemetry(
            ref.air_relative_state(t, x))
        np.testing.assert_allclose(tel.angle_of_attack_deg, still_tel.angle_of_attack_deg,
                                   atol=1e-10)
        np.testing.assert_allclose(tel.aero_force, still_tel.aero_force, rtol=1e-10,
                                   atol=1e-12)


# ------------------------------------------------------------------ the invariant
TOL = dict(rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module")
def lqr3():
    still = ChainModel(3)
    ctrl = lqr_controller(still)
    x0 = initial_state(still, ctrl.fixed_point, 15.0, 10.0, 0.02)
    return still, ctrl, x0


def test_invariant_n3_lqr_compiled_batch(lqr3):
    still, ctrl, x0 = lqr3
    windy = ChainModel(3, wind=Wind(STEADY))
    t_final = 3.0
    r_s = simulate_batch(still, x0[None, :], t_final, ctrl, output_dt=0.05, **TOL)
    r_w = simulate_batch(windy, windy_start(windy, x0, STEADY)[None, :], t_final, ctrl,
                         output_dt=0.05, **TOL)
    assert not r_s.diverged[0] and not r_w.diverged[0]
    assert_air_relative_equal(windy, r_s.t, r_s.x[0], r_w.x[0], STEADY, 1e-6, 1e-7)
    # The same through per-trajectory winds, next to a still-air row in one batch.
    X0 = np.stack([x0, windy_start(windy, x0, STEADY)])
    r_b = simulate_batch(still, X0, t_final, ctrl, output_dt=0.05, winds=[None, Wind(STEADY)],
                         **TOL)
    np.testing.assert_allclose(r_b.x[0], r_s.x[0], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(r_b.x[1], r_w.x[0], rtol=1e-13, atol=1e-13)
    # Fed the inertial velocity, the LQR fights the wind and the invariant breaks (so the
    # check above is sensitive to what the controller sees).
    r_i = simulate_batch(windy, windy_start(windy, x0, STEADY)[None, :], t_final, ctrl,
                         output_dt=0.05, feedback="inertial", **TOL)
    assert np.abs(r_i.x[0, -1, 3:6] - r_s.x[0, -1, 3:6]).max() > 1e-3


def test_invariant_n3_lqr_scipy_reference(lqr3):
    _, ctrl, x0 = lqr3
    still = ChainModel(3, backend="reference")
    windy = ChainModel(3, backend="reference", wind=Wind(STEADY))
    t_final = 1.0
    kw = dict(output_dt=0.05, integrator="scipy", rtol=1e-9, atol=1e-11)
    tr_s = simulate(still, x0, t_final, controller=ctrl, **kw)
    tr_w = simulate(windy, windy_start(windy, x0, STEADY), t_final, controller=ctrl, **kw)
    np.testing.assert_array_equal(tr_s.t, tr_w.t)
    assert_air_relative_equal(windy, tr_s.t, tr_s.x, tr_w.x, STEADY, 1e-6, 1e-6)
    np.testing.assert_allclose(tr_w.tau, tr_s.tau, rtol=1e-6, atol=1e-7)
    # And simulate's compiled path (same model wind, same controller) agrees with scipy's.
    fst = ChainModel(3, wind=Wind(STEADY))
    tr_c = simulate(fst, windy_start(fst, x0, STEADY), t_final, controller=ctrl,
                    output_dt=0.05, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(tr_c.x, tr_w.x, rtol=1e-6, atol=1e-6)


def test_invariant_n20_gait_compiled_batch():
    n = 20
    gait = TravellingWaveGait(n, 1.6)
    still = ChainModel(n)
    windy = ChainModel(n, wind=Wind(STEADY))
    x0 = passive_initial_state(still, gait)
    t_final = 1.5
    r_s = simulate_batch(still, x0[None, :], t_final, gait=gait, output_dt=0.05, **TOL)
    r_w = simulate_batch(windy, windy_start(windy, x0, STEADY)[None, :], t_final, gait=gait,
                         output_dt=0.05, **TOL)
    assert_air_relative_equal(windy, r_s.t, r_s.x[0], r_w.x[0], STEADY, 1e-6, 1e-6)


def test_invariant_through_rk4_period():
    still = ChainModel(3)
    fp = still.fixed_point()
    windy = ChainModel(3, wind=Wind(STEADY))
    x0 = initial_state(still, fp, 5.0, 5.0, 0.0)
    tau = np.asarray(fp.torque)
    dt, n_sub, t0 = 1e-3, 100, 2.5
    xs, xw = x0.copy(), windy_start(windy, x0, STEADY)
    ts, rows_s, rows_w = [0.0], [xs], [xw]
    for k in range(4):   # four publish periods, the sim node's way
        xs, done_s = rk4_period(still, xs, dt, n_sub, tau=tau, t0=t0 + k * n_sub * dt)
        xw, done_w = rk4_period(windy, xw, dt, n_sub, tau=tau, t0=t0 + k * n_sub * dt)
        assert done_s == done_w == n_sub
        ts.append((k + 1) * n_sub * dt)
        rows_s.append(xs)
        rows_w.append(xw)
    # (positions: the windy run starts at t0 but W t counts from the start of the run)
    assert_air_relative_equal(windy, np.array(ts), np.array(rows_s), np.array(rows_w),
                              STEADY, 1e-9, 1e-9)
    # Prescribed shape through rk4_period too.
    thdd = np.array([0.3, -0.2])
    shape = (x0[12:14], x0[14:16], thdd)
    ys, _ = rk4_period(still, x0, dt, 200, shape=shape, t0=1.0)
    yw, _ = rk4_period(windy, windy_start(windy, x0, STEADY), dt, 200, shape=shape, t0=1.0)
    assert_air_relative_equal(windy, np.array([0.0, 0.0, 0.2]), np.array([x0, x0, ys]),
                              np.array([windy_start(windy, x0, STEADY)] * 2 + [yw]), STEADY,
                              1e-9, 1e-9)


def test_rk4_period_follows_the_gust_in_time():
    """t0 reaches the wind: compiled period = rk4_step loop on the reference (to round-off),
    and a gust changes the result only while it blows."""
    gust = Wind(gusts=[Gust(0.3, 8.0, 2.7, direction=(0.0, 0.0, 1.0))])   # 0.3 s long
    fst, ref = ChainModel(3, wind=gust), ChainModel(3, backend="reference", wind=gust)
    still = ChainModel(3)
    fp = still.fixed_point()
    x0, tau = np.asarray(fp.state), np.asarray(fp.torque)
    dt, n_sub = 2e-3, 50
    for t0, blows in ((0.35, True), (0.25, True), (0.7, False), (0.2, False), (-0.5, False)):
        got, _ = rk4_period(fst, x0, dt, n_sub, tau=tau, t0=t0)
        x = x0.copy()
        for k in range(n_sub):
            x = rk4_step(ref, x, dt, tau=tau, t0=t0 + k * dt)
        np.testing.assert_allclose(got, x, rtol=1e-11, atol=1e-12)
        calm, _ = rk4_period(still, x0, dt, n_sub, tau=tau, t0=t0)
        assert (np.abs(got - calm).max() > 1e-3) == blows


def test_still_air_specialisation_equals_the_wind_code_with_zero_wind():
    """Still air runs a compiled specialisation with the wind code pruned (wind=None); the
    wind code fed an all-zero wind gives the same numbers, bit for bit."""
    n = 4
    m = ChainModel(n)
    rng = np.random.default_rng(2)
    x, tau = random_state(m, rng), rng.normal(0, 0.05, n - 1)
    zero = np.zeros(3)
    np.testing.assert_array_equal(fast.rhs_torque(m._plant, x, tau, 0.3, None),
                                  fast.rhs_torque(m._plant, x, tau, 0.3, zero))
    np.testing.assert_array_equal(fast.rhs_prescribed(m._plant, x, tau, 0.3, None),
                                  fast.rhs_prescribed(m._plant, x, tau, 0.3, zero))
    ctrl = lqr_controller(ChainModel(3))
    x0 = initial_state(ctrl.model, ctrl.fixed_point, 20.0, 20.0, 0.02)
    calm_gust = Wind(gusts=[Gust(0.5, 0.0, 9.0)])           # array path, no air moves
    r_none = simulate_batch(ctrl.model, x0[None, :], 1.0, ctrl, output_dt=0.1)
    r_zero = simulate_batch(ctrl.model, x0[None, :], 1.0, ctrl, output_dt=0.1,
                            winds=[calm_gust])
    np.testing.assert_array_equal(r_none.x, r_zero.x)


def test_telemetry_still_air_switch():
    x = ChainModel(3).fixed_point().state
    windy = ChainModel(3, wind=Wind(STEADY))
    a = windy.telemetry(x, still_air=True)
    b = ChainModel(3).telemetry(x)
    np.testing.assert_array_equal(a.angle_of_attack_deg, b.angle_of_attack_deg)
    assert np.all(a.wind_velocity == 0.0)
    assert np.abs(windy.telemetry(x).angle_of_attack_deg - b.angle_of_attack_deg).max() > 1.0
