"""Aerodynamics checks independent of the fixed point: mirror symmetry of the whole model,
sweep theory, and the coefficient table's extension."""
import numpy as np
import pytest

from snake_glider_sim.model import ChainModel, CoefficientTable


def mirror(model, x):
    """Reflect a state through the inertial X-Z plane (body x-z plane): Y -> -Y."""
    s = model.slices
    y = x.copy()
    y[1] *= -1                        # head position Y
    y[3] *= -1                        # phi
    y[5] *= -1                        # chi
    y[7] *= -1                        # v_y (polar vector)
    y[9] *= -1                        # omega_x (axial vector)
    y[11] *= -1                       # omega_z
    y[s["theta"]] *= -1
    y[s["theta_dot"]] *= -1
    return y


@pytest.mark.parametrize("n", [3, 5])
def test_mirror_symmetry_of_the_full_model(n):
    # The snake cross-section is left/right symmetric, so the mirrored state must evolve as
    # the mirror image (with mirrored joint torques). This exercises the angle-of-attack fold
    # and the lift direction for flow from either side of the chord.
    model = ChainModel(n)
    rng = np.random.default_rng(n)
    for _ in range(5):
        x = model.make_state(position=rng.normal(0, 1, 3), euler=rng.uniform(-0.7, 0.7, 3),
                             velocity=rng.normal(0, 4, 3), omega=rng.normal(0, 2, 3),
                             theta=rng.uniform(-2, 2, n - 1), theta_dot=rng.normal(0, 2, n - 1))
        tau = rng.normal(0, 1e-3, n - 1)
        dx = model.derivatives(0, x, tau)
        dxm = model.derivatives(0, mirror(model, x), -tau)
        assert np.allclose(dxm, mirror(model, dx), rtol=1e-9, atol=1e-9)


def test_span_wise_flow_makes_no_force():
    # Simple sweep theory: a straight chain moving along its own span feels no air force.
    model = ChainModel(3)
    x = model.make_state(velocity=(7.0, 0.0, 0.0))
    tel = model.telemetry(x)
    assert np.allclose(tel.aero_force, 0.0, atol=1e-12)
    assert np.allclose(tel.sweep_deg, 90.0)


def test_force_scales_with_normal_speed_squared():
    # F = F_perp cos^2(sweep): adding span-wise speed leaves the force unchanged, and doubling
    # the span-normal speed multiplies it by four.
    model = ChainModel(3)
    base = model.make_state(velocity=(0.0, 5.0, -2.0))
    f0 = model.telemetry(base).aero_force
    swept = model.telemetry(model.make_state(velocity=(3.0, 5.0, -2.0))).aero_force
    double = model.telemetry(model.make_state(velocity=(0.0, 10.0, -4.0))).aero_force
    assert np.allclose(f0, swept, rtol=1e-12)
    assert np.allclose(double, 4 * f0, rtol=1e-12)


def test_table_extension_is_continuous_and_meets_its_end_values():
    t = CoefficientTable.default()
    for edge in (-10.0, 60.0):
        lo, hi = t.coefficients_deg(edge - 1e-6), t.coefficients_deg(edge + 1e-6)
        assert np.allclose(lo, hi, atol=1e-5)
    cl90, cd90 = t.coefficients_deg(90.0)
    clm90, cdm90 = t.coefficients_deg(-90.0)
    assert cl90 == pytest.approx(0.0) and cd90 == pytest.approx(2.1)
    assert clm90 == pytest.approx(0.0) and cdm90 == pytest.approx(2.0)
    # Measured points are reproduced exactly (linear interpolation of the Re = 13000 column).
    cl, cd = t.coefficients_deg(35.0)
    assert (cl, cd) == pytest.approx((1.800363, 0.660938))
    assert cl / cd == pytest.approx(2.72, abs=0.01)  # Holden et al.: L/D 2.7 at 35 deg
