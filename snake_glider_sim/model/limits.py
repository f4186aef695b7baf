"""The limits of a run and the checks of the integrators' arguments at the library's boundary.

What :func:`~.simulate.simulate`, :func:`~.batch.simulate_batch` and
:func:`~.zoh.simulate_zoh` share: the paper's divergence criterion (section 3) and horizon,
the longest horizon and the most samples a run may ask for (bounded before anything is
allocated), and the checks that raise :class:`~.errors.ModelInputError` with a one-line
message naming the argument.
"""
from __future__ import annotations

import numpy as np

from .errors import ModelInputError

#: Stability criterion of the paper: diverged if |phi| or |psi| reaches this (deg).
DIVERGENCE_ANGLE_DEG = 80.0
#: Default horizon of the paper's simulations, s.
DEFAULT_HORIZON_S = 15.0
#: Longest horizon simulate, simulate_batch and zoh.simulate_zoh accept, s (the paper's
#: runs are 15 s; a stable glide of this length is already ~10^7 integrator steps).
MAX_T_FINAL_S = 1.0e5
#: Most output samples of one simulate run (t_final / output_dt + 1): memory of x and tau.
MAX_SAMPLES = 10_000_000
#: Most numbers in simulate_batch's samples (B x k x state_size float64: 800 MB).
MAX_SAMPLE_VALUES = 100_000_000

#: Choices of ``feedback``: what velocity a controller is given (:mod:`.simulate`'s docstring).
FEEDBACKS = ("air", "inertial")


def check_method(method, max_step):
    """solve_ivp's ``method`` (a name of scipy's or an OdeSolver class) and ``max_step`` (> 0,
    inf allowed)."""
    from scipy.integrate import OdeSolver
    from scipy.integrate._ivp.ivp import METHODS

    if not (isinstance(method, str) and method in METHODS) and not (
            isinstance(method, type) and issubclass(method, OdeSolver)):
        raise ModelInputError(f"method must be one of {tuple(METHODS)} or an OdeSolver class, "
                              f"got {method!r}"[:200])
    try:
        ok = not isinstance(max_step, (bool, np.bool_, str)) and bool(max_step > 0) \
            and not np.isnan(max_step)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ModelInputError(f"max_step must be a positive number (s) or inf, got "
                              f"{max_step!r}"[:160])


def check_feedback(feedback):
    if not isinstance(feedback, str) or feedback not in FEEDBACKS:
        raise ModelInputError(f"feedback must be one of {FEEDBACKS}, got {feedback!r}")


def sample_times(t_final, output_dt):
    t_eval = np.arange(0.0, t_final, output_dt)
    return np.append(t_eval, t_final) if t_eval[-1] < t_final else t_eval


def check_run(t_final, output_dt, rtol, atol, divergence_deg):
    for name, value in (("t_final", t_final), ("output_dt", output_dt), ("rtol", rtol),
                        ("atol", atol), ("divergence_deg", divergence_deg)):
        try:
            ok = not isinstance(value, (bool, np.bool_, str)) and bool(np.isfinite(value)) \
                and bool(value > 0)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            shown = repr(value)
            shown = shown if len(shown) <= 60 else shown[:57] + "..."
            raise ModelInputError(f"{name} must be a positive number, got {shown}")
    if t_final > MAX_T_FINAL_S:
        raise ModelInputError(f"t_final must be at most {MAX_T_FINAL_S:g} s, got {t_final!r}")


def check_samples(t_final, output_dt, per_sample=1, what="output_dt"):
    """The number of output samples t_final / output_dt (+1) is bounded (before allocating)."""
    count = float(t_final) / float(output_dt) + 1.0
    if count > MAX_SAMPLES or count * per_sample > MAX_SAMPLE_VALUES:
        raise ModelInputError(f"{what}: t_final / output_dt = {count:.3g} samples (x "
                              f"{per_sample} numbers each), more than the limit of "
                              f"{MAX_SAMPLES} samples and {MAX_SAMPLE_VALUES} numbers; use a "
                              "larger output_dt")


def check_law(model, controller, gait, caller):
    """The model is a ChainModel; controller and gait are callables built for its n."""
    check_model(model)
    for name, law in (("controller", controller), ("gait", gait)):
        if law is None:
            continue
        if not callable(law):
            raise ModelInputError(f"{caller}: {name} must be callable, got "
                                  f"{type(law).__name__}")
        other = getattr(law, "model", None)
        n = getattr(other, "n", getattr(law, "n_links", None))
        if isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n != model.n:
            raise ModelInputError(f"{caller}: the {name} was built for n_links={n}, the model "
                                  f"has n_links={model.n}")


def check_model(model, what="model"):
    """ModelInputError unless ``model`` is a :class:`~.chain.ChainModel`."""
    from .chain import ChainModel

    if not isinstance(model, ChainModel):
        raise ModelInputError(f"{what} must be a ChainModel, got {type(model).__name__}")


def check_fixed_point(model, fixed_point):
    """A fixed point of this model: ``state`` (state_size) and ``torque`` (n-1), finite."""
    try:
        x = np.asarray(fixed_point.state, dtype=float)
        tau = np.asarray(fixed_point.torque, dtype=float)
    except (AttributeError, TypeError, ValueError):
        raise ModelInputError(f"fixed_point must be a FixedPoint (state and torque), got "
                              f"{type(fixed_point).__name__}") from None
    if x.shape != (model.state_size,) or tau.shape != (model.n_joints,):
        raise ModelInputError(f"fixed_point has a state of shape {x.shape} and a torque of "
                              f"shape {tau.shape}: not a fixed point of this model "
                              f"(n_links={model.n}: {model.state_size} and {model.n_joints})")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(tau))):
        raise ModelInputError("fixed_point contains NaN or infinite values")
