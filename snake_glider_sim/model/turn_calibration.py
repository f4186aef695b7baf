"""The turn inputs of the heading law (issue 13; beyond the paper): yaw rates of torque
undulation measured from the fixed point, and the inputs that turn each way.

The paper (section 4, discussion of figure 3) observes that torque undulation (equation 6)
makes the yaw drift "predictable and constant in average". :func:`measure_yaw_rates` measures
that drift over a grid of (amplitude, frequency) cells (compiled batch, heading as defined in
:mod:`.heading`); :func:`calibrate_turns` picks, for each turn direction (+1 left /
counter-clockwise seen from above, -1 right), the fastest input that turns that way and a
fine one at a fraction of its amplitude, as :class:`TurnSetting` objects for
:class:`~.heading_controller.HeadingController`.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from .batch import simulate_batch
from .errors import ModelInputError, check_positive
from .heading import heading, mean_yaw_rate
from .simulate import initial_state

#: Candidate inputs of :func:`calibrate_turns` (normalised amplitude, Hz): the part of the
#: amplitude x frequency plane where the yaw-rate study finds the fastest turns of both signs.
CALIBRATION_AMPLITUDES = (0.5, 0.75, 1.0)
CALIBRATION_FREQUENCIES_HZ = (0.6, 0.7, 0.8, 1.0, 1.2, 1.3, 1.4, 1.6)


# ---------------------------------------------------------------------------- yaw-rate map
@dataclass
class YawRates:
    """Result of :func:`measure_yaw_rates`, one entry per (amplitude, frequency) cell.

    Attributes
    ----------
    amplitude, frequency_hz : (k,) the cells (normalised amplitude, Hz).
    yaw_rate_rad_s : (k,) mean yaw rate over ``t >= fit_from_s`` (NaN where diverged): line
        plus three harmonics of the undulation frequency fitted to the unwrapped heading.
    yaw_rate_first_rad_s, yaw_rate_second_rad_s : (k,) the same over the first and the second
        half of that window (their difference says whether the transient is over).
    diverged : (k,) bool.  peak_phi_rad, peak_psi_rad : (k,).
    ripple_rad : (k,) peak-to-peak heading about the fitted mean line in the window.
    altitude_rate_m_s : (k,) mean dZ/dt of the head over the window.
    """

    amplitude: np.ndarray
    frequency_hz: np.ndarray
    yaw_rate_rad_s: np.ndarray
    yaw_rate_first_rad_s: np.ndarray
    yaw_rate_second_rad_s: np.ndarray
    diverged: np.ndarray
    peak_phi_rad: np.ndarray
    peak_psi_rad: np.ndarray
    ripple_rad: np.ndarray
    altitude_rate_m_s: np.ndarray


def flipped_h(controller):
    """A copy of an LQRController whose undulation direction is -h (equation 6 with h -> -h;
    the same as a half-period phase shift of the sine)."""
    c = copy.copy(controller)
    c.h = -np.asarray(controller.h, dtype=float)
    return c


def measure_yaw_rates(model, controller, amplitudes, frequencies_hz, t_final=20.0,
                      fit_from_s=None, velocity_deviation=0.02, x0=None, output_dt=0.02):
    """Mean yaw rate of LQR + torque undulation (equations 5 and 6) from the fixed point.

    Parameters
    ----------
    model : ChainModel
    controller : LQRController
        Its gain, fixed point, h and max_effort are used; each cell sets the normalised
        amplitude and the frequency (use :func:`flipped_h` for -h).
    amplitudes, frequencies_hz : array_like, same length k
        The cells (normalised amplitude >= 0, Hz >= 0).
    t_final : float, s
        Horizon (compiled Dormand-Prince batch, :func:`simulate_batch`).
    fit_from_s : float, s, optional
        Start of the fit window (default ``t_final / 2``).
    velocity_deviation : float
        Start at the fixed point with the velocity scaled by (1 + this) (figure 3's small
        deviation), unless ``x0`` is given.
    output_dt : float, s
        Sampling of the heading.
    """
    # The law says itself whether it runs in the batch with per-cell undulation inputs: its
    # compiled form (LQRController.compiled_form, equations 5 and 6).
    if getattr(controller, "compiled_form", None) is None or \
            getattr(getattr(controller, "model", None), "n", None) != model.n:
        raise ModelInputError("measure_yaw_rates needs an LQRController of this model")
    a = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    if a.ndim != 1 or a.shape != f.shape or a.size == 0:
        raise ModelInputError(f"amplitudes and frequencies_hz must be 1-D of the same length, "
                              f"got {a.shape} and {f.shape}")
    t_final = check_positive(t_final, "t_final", "s")
    fit_from_s = t_final / 2 if fit_from_s is None else float(fit_from_s)
    if not 0 <= fit_from_s < t_final:
        raise ModelInputError(f"fit_from_s must be in [0, t_final), got {fit_from_s}")
    if x0 is None:
        x0 = initial_state(model, controller.fixed_point, 0.0, 0.0, velocity_deviation)
    X0 = np.repeat(model.check_state(x0, "x0")[None, :], a.size, axis=0)
    r = simulate_batch(model, X0, t_final, controller, amplitude=a, frequency_hz=f,
                       output_dt=output_dt)
    hd = heading(model, np.where(np.isfinite(r.x), r.x, 0.0))
    hd[~np.isfinite(r.x[..., 0])] = np.nan
    mid = 0.5 * (fit_from_s + t_final)
    rate = mean_yaw_rate(r.t, hd, fit_from_s, f)
    first = mean_yaw_rate(r.t[r.t <= mid], hd[:, r.t <= mid], fit_from_s, f)
    second = mean_yaw_rate(r.t, hd, mid, f)
    sel = r.t >= fit_from_s
    ts = r.t[sel]
    uw = np.unwrap(np.where(np.isfinite(hd[:, sel]), hd[:, sel], 0.0), axis=-1)
    line = rate[:, None] * (ts - ts.mean())[None, :] + uw.mean(-1, keepdims=True)
    ripple = np.ptp(uw - line, axis=-1)
    z = r.x[:, sel, 2]
    zrate = ((z - z.mean(-1, keepdims=True)) * (ts - ts.mean())).sum(-1) / \
        ((ts - ts.mean()) ** 2).sum()
    div = r.diverged
    return YawRates(amplitude=a, frequency_hz=f,
                    yaw_rate_rad_s=np.where(div, np.nan, rate),
                    yaw_rate_first_rad_s=np.where(div, np.nan, first),
                    yaw_rate_second_rad_s=np.where(div, np.nan, second), diverged=div,
                    peak_phi_rad=r.peak_phi, peak_psi_rad=r.peak_psi,
                    ripple_rad=np.where(div, np.nan, ripple),
                    altitude_rate_m_s=np.where(div, np.nan, zrate))


# ---------------------------------------------------------------------------- turn inputs
@dataclass(frozen=True)
class TurnSetting:
    """One torque-undulation input used to turn.

    amplitude : normalised (1 = max_effort RMS joint torque, appendix).
    frequency_hz : Hz.  yaw_rate_rad_s : its measured mean yaw rate (sign = direction).
    """

    amplitude: float
    frequency_hz: float
    yaw_rate_rad_s: float


def calibrate_turns(model, controller, amplitudes=CALIBRATION_AMPLITUDES,
                    frequencies_hz=CALIBRATION_FREQUENCIES_HZ, t_final=20.0,
                    max_angle_deg=30.0, min_rate_deg_s=0.5, fine_scale=0.5):
    """For each turn direction, the candidate inputs that turn that way: the fastest, and a
    fine one (its amplitude times ``fine_scale``, same frequency) for small corrections.

    Measures the mean yaw rate of every (amplitude, frequency) candidate from the fixed point
    (:func:`measure_yaw_rates`, compiled batch, about 1 s); keeps those that did not diverge
    and whose largest |phi|, |psi| stayed below ``max_angle_deg``; for +1 (counter-clockwise
    seen from above, heading increasing) and -1 picks the fastest with a rate of at least
    ``min_rate_deg_s`` that way; then measures the fine input and keeps it if it turns the
    same way by at least a fifth of ``min_rate_deg_s``.

    Returns
    -------
    dict {+1: tuple of TurnSetting, -1: tuple of TurnSetting}
        Fastest first; empty where no candidate turns that way (the sign of the yaw rate is
        set by the fixed point and the input, not by the sign of h: see the yaw-rate study).
    """
    A, F = np.meshgrid(np.asarray(amplitudes, float), np.asarray(frequencies_hz, float),
                       indexing="ij")
    r = measure_yaw_rates(model, controller, A.ravel(), F.ravel(), t_final)
    ok = ~r.diverged & (np.maximum(r.peak_phi_rad, r.peak_psi_rad)
                        < math.radians(max_angle_deg))
    out = {}
    for sign in (1, -1):
        cand = np.flatnonzero(ok & (sign * r.yaw_rate_rad_s > math.radians(min_rate_deg_s)))
        if cand.size == 0:
            out[sign] = ()
            continue
        k = cand[np.argmax(sign * r.yaw_rate_rad_s[cand])]
        coarse = TurnSetting(float(r.amplitude[k]), float(r.frequency_hz[k]),
                             float(r.yaw_rate_rad_s[k]))
        out[sign] = (coarse,)
        if 0 < fine_scale < 1:
            a = coarse.amplitude * fine_scale
            f = measure_yaw_rates(model, controller, [a], [coarse.frequency_hz], t_final)
            rate = float(f.yaw_rate_rad_s[0])
            if not f.diverged[0] and sign * rate > math.radians(0.2 * min_rate_deg_s):
                out[sign] = (coarse, TurnSetting(a, coarse.frequency_hz, rate))
    return out
