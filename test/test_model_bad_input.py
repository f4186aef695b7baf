"""Bad input to the model library: a clear ModelInputError naming the problem."""
import numpy as np
import pytest

from snake_glider_sim.model import (ChainModel, CoefficientTable, ModelInputError, Parameters,
                                    lqr_controller, simulate, torque_undulation_controller)


def test_too_few_links():
    with pytest.raises(ModelInputError, match="n_links must be >= 2"):
        ChainModel(1)
    with pytest.raises(ModelInputError, match="n_links must be an integer"):
        ChainModel(3.5)


def test_lqr_needs_three_links():
    with pytest.raises(ModelInputError, match="LQR needs n_links >= 3"):
        lqr_controller(ChainModel(2))


def test_wrong_torque_length_and_non_finite():
    model = ChainModel(3)
    x = model.fixed_point().state
    with pytest.raises(ModelInputError, match="joint torque must have n_links-1 = 2"):
        model.derivatives(0, x, [0.0, 0.0, 0.0])
    with pytest.raises(ModelInputError, match="NaN or infinite"):
        model.derivatives(0, x, [np.nan, 0.0])
    bad = x.copy()
    bad[7] = np.inf
    with pytest.raises(ModelInputError, match=r"state contains NaN or infinite values \(in velocity\)"):
        model.derivatives(0, bad)
    with pytest.raises(ModelInputError, match="state must have 16 elements"):
        model.derivatives(0, x[:-1])


def test_controller_returning_wrong_torque_is_caught():
    model = ChainModel(3)
    x = model.fixed_point().state
    with pytest.raises(ModelInputError, match="joint torque"):
        simulate(model, x, 0.1, controller=lambda t, x: np.zeros(3))


def test_non_monotonic_table():
    with pytest.raises(ModelInputError, match="strictly increasing"):
        CoefficientTable([0, 10, 5], [0, 1, 1], [1, 1, 1])


def test_table_csv_errors(tmp_path):
    with pytest.raises(ModelInputError, match="file not found"):
        CoefficientTable.from_csv(str(tmp_path / "missing.csv"))
    p = tmp_path / "bad.csv"
    p.write_text("aoa_deg,cl,cd\n0,1,1\n5,x,1\n")
    with pytest.raises(ModelInputError, match="row 3 is not three numbers"):
        CoefficientTable.from_csv(str(p))


def test_bad_parameters():
    with pytest.raises(ModelInputError, match="total_mass must be a positive"):
        Parameters(total_mass=-1.0)
    with pytest.raises(ModelInputError, match="unknown parameter"):
        Parameters.from_dict({"mass": 1.0})


def test_make_state_wrong_sizes():
    model = ChainModel(4)
    with pytest.raises(ModelInputError, match="theta must have 3 elements"):
        model.make_state(theta=[0.0, 0.0])


def test_undulation_arguments():
    model = ChainModel(3)
    with pytest.raises(ModelInputError, match="amplitude"):
        torque_undulation_controller(model, amplitude=-1.0)
    with pytest.raises(ModelInputError, match="frequency_hz"):
        torque_undulation_controller(model, frequency_hz=float("nan"))


def test_simulate_exclusive_modes():
    from snake_glider_sim.model import TravellingWaveGait

    model = ChainModel(3)
    with pytest.raises(ModelInputError, match="either a controller"):
        simulate(model, model.fixed_point().state, 1.0, controller=lambda t, x: np.zeros(2),
                 gait=TravellingWaveGait(3))


def test_parameters_from_yaml_with_swapped_table(tmp_path):
    (tmp_path / "table.csv").write_text("aoa_deg,cl,cd\n-10,0.0,1.0\n0,0.5,0.5\n60,1.0,1.5\n")
    (tmp_path / "p.yaml").write_text("total_mass: 0.05\nn_strips: 4\ncoefficient_table: table.csv\n")
    p = Parameters.from_yaml(str(tmp_path / "p.yaml"))
    assert p.total_mass == 0.05 and p.n_strips == 4
    assert p.coefficient_table.coefficients_deg(0.0) == pytest.approx((0.5, 0.5))
    model = ChainModel(3, p)
    assert model.link_mass == pytest.approx(0.05 / 3)
    with pytest.raises(ModelInputError, match="parameter file not found"):
        Parameters.from_yaml(str(tmp_path / "missing.yaml"))
