"""The right-hand side of :class:`ChainModel` for a batch of states.

:func:`batch_derivatives` validates once at the boundary and evaluates with the model's
backend: the compiled kernel (:mod:`.fast`, one call for the whole batch) or, for
``backend="reference"``, the NumPy reference of :mod:`.chain` row by row. No equation is
written here: the two statements of the physics are chain.py (reference) and kernels/
(compiled).
"""
from __future__ import annotations

import numpy as np

from .errors import ModelInputError


def batch_derivatives(model, X, T=None, t=0.0):
    """dX/dt for a batch of states X (B, state_size) and torques T (B, n-1) (None: zero), all
    at time ``t`` (s) in ``model.wind``."""
    t = model._check_time(t)
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != model.state_size:
        raise ModelInputError(f"batch of states must have shape (B, {model.state_size}), "
                              f"got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ModelInputError("batch of states contains NaN or infinite values")
    if T is None:
        T = np.zeros((X.shape[0], model.n_joints))
    T = np.asarray(T, dtype=float)
    if T.shape != (X.shape[0], model.n_joints):
        raise ModelInputError(f"batch of torques must have shape ({X.shape[0]}, "
                              f"{model.n_joints}), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ModelInputError("batch of torques contains NaN or infinite values")
    wind = None if model.wind.is_still else model.wind
    if model.backend == "fast":
        from .kernels import rhs_torque_batch, rhs_torque_batch_wind

        if wind is None:
            return rhs_torque_batch(model._plant, np.ascontiguousarray(X),
                                    np.ascontiguousarray(T))
        return rhs_torque_batch_wind(model._plant, np.ascontiguousarray(X),
                                     np.ascontiguousarray(T), t, wind._array)
    return np.stack([model._derivatives_reference(x, tau, t, wind) for x, tau in zip(X, T)])
