"""Many states at once: the right-hand side of a batch and the compiled batch integrator.

:func:`batch_derivatives` validates once at the boundary and evaluates with the model's
backend: the compiled kernel (:mod:`.kernels`, one call for the whole batch) or, for
``backend="reference"``, the NumPy reference of :mod:`.equations` row by row.
:func:`simulate_batch` integrates many trajectories with the compiled Dormand-Prince 5(4)
(:mod:`.kernels.dopri`), on all cores, each stopping at its own divergence (section 3), each
law in its compiled form (:func:`compiled_control`). No equation is written here: the two
statements of the physics are the NumPy reference (:mod:`.chain`, :mod:`.equations`) and
:mod:`.kernels`; wind and feedback as in :mod:`.simulate`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .blas import one_blas_thread
from .equations import reference_derivatives
from .errors import ModelInputError
from .limits import (DEFAULT_HORIZON_S, DIVERGENCE_ANGLE_DEG, check_feedback, check_law,
                     check_run, check_samples, sample_times)
from .wind import stack_arrays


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
    return np.stack([reference_derivatives(model, x, tau, t, wind)
                     for x, tau in zip(X, T)])


def compiled_control(model, controller=None, gait=None, batch_size=1, amplitude=None,
                     frequency_hz=None, winds=None, feedback="air"):
    """The :class:`~snake_glider_sim.model.kernels.Control` that runs ``controller`` or ``gait``
    inside the compiled integrator, or None if it cannot (any other callable).

    ``amplitude`` (normalised, eq. 6 and appendix) and ``frequency_hz`` may be given per
    trajectory (arrays of ``batch_size``) to override those of an LQR ``controller``;
    ``frequency_hz`` also overrides a gait's frequency. ``winds``: one Wind per trajectory
    (None: ``model.wind`` for all). ``feedback``: "air" or "inertial" (module docstring).
    """
    from .kernels import passive_control
    from .gait import MAX_FREQUENCY_HZ
    from .lqr import MAX_UNDULATION_AMPLITUDE, MAX_UNDULATION_FREQUENCY_HZ

    limits = {"amplitude": MAX_UNDULATION_AMPLITUDE,
              "frequency_hz": MAX_FREQUENCY_HZ if gait is not None else
              MAX_UNDULATION_FREQUENCY_HZ}

    def per_trajectory(value, default, name):
        try:
            arr = np.asarray(default if value is None else value, dtype=float)
        except (TypeError, ValueError):
            raise ModelInputError(f"{name} must be a number or an array of numbers") from None
        if arr.ndim == 0:
            arr = np.full(batch_size, float(arr))
        elif arr.shape != (batch_size,):
            raise ModelInputError(f"{name} must be a number or have one entry per initial "
                                  f"state ({batch_size}), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ModelInputError(f"{name} must be finite and >= 0, got {arr[~(arr >= 0)][:3]}")
        if np.any(arr > limits[name]):
            raise ModelInputError(f"{name} must be at most {limits[name]:g}, got "
                                  f"{arr[arr > limits[name]][:3]}")
        return np.ascontiguousarray(arr)

    check_feedback(feedback)
    if winds is None:
        wind = None if model.wind.is_still else np.tile(model.wind._array, (batch_size, 1))
    else:
        wind = stack_arrays(winds, batch_size)
        if not np.any(wind):
            wind = None     # still air for all: the compiled specialisation without wind
    if wind is not None:
        wind = np.ascontiguousarray(wind, dtype=np.float64)
    base = passive_control(model.n, batch_size, mode=0 if gait is None else 1)._replace(
        wind=wind, air_feedback=feedback == "air")
    # Each law that can run compiled says so by its compiled_form (LQRController,
    # TravellingWaveGait); any other callable runs from Python.
    law = gait if gait is not None else controller
    if law is None:
        return base
    compiled_form = getattr(law, "compiled_form", None)
    n = getattr(law, "n_links", None) if gait is not None else \
        getattr(getattr(law, "model", None), "n", None)
    if compiled_form is None or n != model.n:
        return None
    if gait is not None:
        return compiled_form(base, per_trajectory(frequency_hz, law.frequency_hz,
                                                  "frequency_hz"))
    a = per_trajectory(amplitude, law.amplitude, "amplitude")
    f = per_trajectory(frequency_hz, law.frequency_hz, "frequency_hz")
    return compiled_form(base, a, f)


@dataclass
class BatchResult:
    """Result of :func:`simulate_batch` (one row per initial state).

    Attributes
    ----------
    t : (k,) ndarray
        Sample times, s (empty without ``output_dt``).
    x : (B, k, state_size) ndarray
        Samples (NaN after a trajectory's end).
    x_final : (B, state_size) ndarray
        State at the end (at the event for a diverged trajectory).
    t_end : (B,) ndarray
        End time of each trajectory, s.
    diverged : (B,) ndarray of bool
    divergence_time : (B,) ndarray
        s (NaN where not diverged).
    nfev : (B,) ndarray
        Right-hand side calls.
    peak_phi, peak_psi : (B,) ndarray
        Largest |phi| and |psi| over the integrator's steps, rad.
    """

    t: np.ndarray
    x: np.ndarray
    x_final: np.ndarray
    t_end: np.ndarray
    diverged: np.ndarray
    divergence_time: np.ndarray
    nfev: np.ndarray
    peak_phi: np.ndarray
    peak_psi: np.ndarray


@one_blas_thread
def simulate_batch(model, x0, t_final=DEFAULT_HORIZON_S, controller=None, gait=None, *,
                   amplitude=None, frequency_hz=None, rtol=1e-6, atol=1e-8, output_dt=None,
                   divergence_deg=DIVERGENCE_ANGLE_DEG, stop_on_divergence=True, winds=None,
                   feedback="air"):
    """Integrate many trajectories at once with the compiled integrator, on all cores.

    The same Dormand-Prince 5(4) steps as :func:`simulate` (scipy's RK45 algorithm, per
    trajectory step control), each trajectory stopping at its own divergence event.

    Parameters
    ----------
    model : ChainModel
    x0 : (B, state_size) array_like
        Initial states.
    t_final : float
        Horizon, s.
    controller : LQRController, optional
        Equations 5/6 (any law with a ``compiled_form``); None: zero torque.
    gait : TravellingWaveGait, optional
        Equation 7, prescribed shape.
    amplitude, frequency_hz : float or (B,) array_like, optional
        Per-trajectory normalised torque-undulation amplitude and frequency (Hz) overriding
        the controller's (for a gait: its frequency).
    rtol, atol : float
        Tolerances of the Dormand-Prince step control.
    output_dt : float, optional
        Sample the trajectories every output_dt s (memory: B x k x state_size floats); None
        keeps only the final states.
    divergence_deg : float
        Event threshold on |phi| and |psi|, deg.
    stop_on_divergence : bool
        End each trajectory at its event.
    winds : sequence of Wind (or None for still air), one per initial state, optional.
        Each trajectory's wind (a gust sweep in one parallel call); None: ``model.wind`` for
        all.
    feedback : {"air", "inertial"}
        The body velocity the controller's law is given: relative to the air (default) or
        to the ground. Identical in still air.

    Returns
    -------
    BatchResult

    Raises
    ------
    ModelInputError
        Both a controller and a gait, a law without a compiled form or built for another n,
        bad states, horizon, tolerances, per-trajectory values or winds, too many samples,
        or a failed integration.
    """
    from .kernels import run_batch

    if controller is not None and gait is not None:
        raise ModelInputError("simulate_batch: give either a controller or a gait, not both")
    check_law(model, controller, gait, "simulate_batch")
    check_run(t_final, 1.0 if output_dt is None else output_dt, rtol, atol, divergence_deg)
    try:
        X0 = np.array(x0, dtype=float, ndmin=2)
    except (TypeError, ValueError):
        raise ModelInputError("initial states must be a numeric (B, state_size) array") from None
    if X0.ndim != 2 or X0.shape[1] != model.state_size or X0.shape[0] == 0:
        raise ModelInputError(f"initial states must have shape (B, {model.state_size}) for "
                              f"n_links={model.n}, got {X0.shape}")
    if not np.all(np.isfinite(X0)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(X0), axis=1))[0])
        raise ModelInputError(f"initial state {bad} contains NaN or infinite values")
    if output_dt is not None:
        check_samples(t_final, output_dt, X0.shape[0] * model.state_size)
    ctl = compiled_control(model, controller, gait, X0.shape[0], amplitude, frequency_hz,
                           winds, feedback)
    if ctl is None:
        raise ModelInputError("simulate_batch runs LQRController controllers and "
                              "TravellingWaveGait gaits for this model; use simulate() for "
                              f"other callables (got {type(controller or gait).__name__})")
    t_samples = np.zeros(0) if output_dt is None else sample_times(t_final, output_dt)
    out = run_batch(model._plant, ctl, X0, t_final, rtol, atol, np.radians(divergence_deg),
                    stop_on_divergence, t_samples)
    if not np.all(out["ok"]):
        bad = int(np.flatnonzero(~out["ok"])[0])
        raise ModelInputError(f"integration failed for initial state {bad} at t = "
                              f"{out['t_end'][bad]:.6g} s (step size too small or non-finite "
                              "state)")
    x = out["samples"]
    for b, k in enumerate(out["n_written"]):
        x[b, k:] = np.nan
    if gait is not None and t_samples.size:
        _overwrite_shape(model, gait, t_samples, x, frequency_hz)
    t_div = np.where(out["diverged"], out["t_div"], np.nan)
    return BatchResult(t=t_samples, x=x, x_final=out["x_final"], t_end=out["t_end"],
                       diverged=out["diverged"], divergence_time=t_div, nfev=out["nfev"],
                       peak_phi=out["peaks"][:, 0], peak_psi=out["peaks"][:, 1])


def _overwrite_shape(model, gait, t, x, frequency_hz):
    """Shape entries of prescribed-shape samples set to the gait's exact values."""
    s = model.slices
    for b in range(x.shape[0]):
        g = gait
        if frequency_hz is not None:
            f = float(np.broadcast_to(frequency_hz, (x.shape[0],))[b])
            g = type(gait)(gait.n_links, f, gait.amplitude_rad, gait.link1_in_wave)
        for i, ti in enumerate(t):
            if np.isfinite(x[b, i, 0]):
                x[b, i, s["theta"]], x[b, i, s["theta_dot"]], _ = g(ti)
