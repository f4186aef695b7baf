"""The batched right-hand side (compiled) equals the NumPy reference (to round-off), and the
reference backend of the batch API is the reference itself."""
import numpy as np
import pytest

from snake_glider_sim.model import ChainModel, ModelInputError
from snake_glider_sim.model.batch import batch_derivatives


@pytest.mark.parametrize("n,aero", [(3, True), (4, True), (7, False), (20, True)])
def test_batch_matches_reference(n, aero):
    model = ChainModel(n, aerodynamics=aero)
    rng = np.random.default_rng(n)
    B = 16
    X = np.stack([model.make_state(position=rng.normal(0, 1, 3),
                                   euler=rng.uniform(-0.7, 0.7, 3),
                                   velocity=rng.normal(0, 4, 3), omega=rng.normal(0, 2, 3),
                                   theta=rng.uniform(-2, 2, n - 1),
                                   theta_dot=rng.normal(0, 2, n - 1)) for _ in range(B)])
    T = rng.normal(0, 1e-3, (B, n - 1))
    oracle = ChainModel(n, aerodynamics=aero, backend="reference")
    ref = np.stack([oracle.derivatives(0, X[i], T[i]) for i in range(B)])
    got = batch_derivatives(model, X, T)
    assert np.allclose(got, ref, rtol=1e-11, atol=1e-11 * np.abs(ref).max())
    assert np.array_equal(batch_derivatives(oracle, X, T), ref)


def test_batch_bad_input():
    model = ChainModel(3)
    with pytest.raises(ModelInputError, match=r"shape \(B, 16\)"):
        batch_derivatives(model, np.zeros((2, 15)))
    with pytest.raises(ModelInputError, match="torques must have shape"):
        batch_derivatives(model, np.zeros((2, 16)), np.zeros((2, 3)))
