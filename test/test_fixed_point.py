"""Fixed point (section 2.3 and 3): alpha = 27.4 deg on every link, same v_y, v_z for n = 3, 4."""
import numpy as np
import pytest

from snake_glider_sim.model import (DEFAULT_FAMILY_MEMBER, ChainModel, find_fixed_points,
                                    glide_angle_of_attack)
from snake_glider_sim.model.fixed_point import non_folding_patterns


@pytest.mark.parametrize("n", [3, 4])
def test_default_fixed_point_angle_of_attack_is_27_4_on_every_link(n):
    model = ChainModel(n)
    fp = model.fixed_point()
    assert fp.angle_of_attack_deg.shape == (n,)
    assert np.all(np.abs(fp.angle_of_attack_deg - 27.40) <= 0.05), fp.angle_of_attack_deg
    # phi = psi = 0, shape frozen, and the state is an equilibrium: accelerations vanish.
    assert np.allclose(fp.state[3:5], 0) and np.allclose(fp.state[12 + n - 1:], 0)
    dx = model.derivatives(0.0, fp.state, fp.torque)
    assert np.max(np.abs(dx[6:12])) < 1e-10, dx[6:12]
    assert np.max(np.abs(dx[3:6])) < 1e-12  # no rotation
    assert fp.torque.shape == (n - 1,)


def test_velocity_components_equal_for_n3_and_n4():
    v3 = ChainModel(3).fixed_point().velocity
    v4 = ChainModel(4).fixed_point().velocity
    # v_y (along the chord of link 1, in-plane) and v_z (normal to the plane) are equal.
    assert np.allclose(np.abs(v3[1:]), np.abs(v4[1:]), rtol=1e-9)
    assert v3[2] < 0  # sinking (z up)


def test_glide_angle_matches_model_notes():
    from snake_glider_sim.model import Parameters

    alpha = np.degrees(glide_angle_of_attack(Parameters().coefficient_table))
    assert abs(alpha - 27.400) < 0.001


def test_whole_family_has_the_glide_angle_and_zero_torque():
    model = ChainModel(4)
    for sweep in (5.0, 30.0, 60.0):
        for pattern in non_folding_patterns(4)[::7]:
            fp = model.fixed_point(sweep, pattern)
            assert fp.residual < 1e-12
            assert np.allclose(fp.angle_of_attack_deg, 27.4, atol=0.05)
            assert np.allclose(fp.sweep_deg, sweep, atol=1e-9)
            assert np.max(np.abs(fp.torque)) < 1e-12


def test_search_from_random_guesses_finds_valid_solutions():
    model = ChainModel(3)
    sols = find_fixed_points(model, n_starts=4, seed=1)
    assert sols, "no fixed point found"
    for s in sols:
        assert s.residual < 1e-9
        assert np.all((s.angle_of_attack_deg > 0) & (s.angle_of_attack_deg <= 60))
        dx = model.derivatives(0.0, s.state, s.torque)
        assert np.max(np.abs(dx[6:])) < 1e-7


@pytest.mark.parametrize("n", [3, 4])
def test_default_member_is_what_the_selection_rule_picks(n):
    from snake_glider_sim.model import select_fixed_point

    best, table = select_fixed_point(ChainModel(n))
    assert best.family == DEFAULT_FAMILY_MEMBER[n]
    assert len(table) > 10
