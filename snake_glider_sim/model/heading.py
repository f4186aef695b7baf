"""Heading of the glider and a heading controller (issue 13; beyond the paper).

The paper (section 4, discussion of figure 3) observes that torque undulation (equation 6)
makes the yaw drift "predictable and constant in average" and proposes to use it to *drive*
the model in yaw: switch the periodic input on until the desired direction is reached, then
off, and let the LQR (equation 5) settle the rest. chi (the yaw of link 1) is cyclic: it
appears in no equation of motion and is not in the LQR's reduced state, so the LQR neither
holds nor restores it. This module measures that yaw drift and builds the switching law, and
the natural fix (a yaw term in the feedback, through the shape).

Heading (the one definition used everywhere in the library, the analysis tool and the nodes)
-----------------------------------------------------------------------------------------
``heading = atan2(V_Y, V_X)`` with ``V`` the inertial velocity of the centre of mass (the
direction of the horizontal CoM velocity: where the glider is going, the course over the
ground in still air), rad, counter-clockwise seen from above (Z up, chain.py's frames). At a
fixed point the shape is frozen and the glide straight, so ``heading = chi + offset`` with a
constant ``offset`` (:func:`heading_offset`); the mean yaw rate of a periodic motion (the
slope of the unwrapped heading) equals the mean rate of chi. Torque undulation makes the
heading ripple by a few degrees within a cycle; the measures below (:func:`mean_yaw_rate`)
fit a line through it.

Contents
--------
com_velocity(model, X), heading(model, X)
    Vectorised over any leading axes of a stack of states.
mean_yaw_rate(t, heading_rad, fit_from_s)
    Slope of a least-squares line through the unwrapped heading, rad/s.
mirror_state(model, x), mirror_fixed_point(model, fixed_point)
    The left-right mirror image (the glide of the other chirality).
measure_yaw_rates(model, controller, amplitudes, frequencies_hz, ...)
    The mean yaw rate of torque undulation from the fixed point (compiled batch).
calibrate_turns(model, controller, ...)
    For each turn direction (+1 left/counter-clockwise, -1 right), the undulation inputs that
    turn that way (the fastest, and a fine one at half its amplitude), with their yaw rates.
HeadingController(model, fixed_point=None, goal_heading_rad=0.0, law=...)
    ``(t, x) -> tau`` (N m), ``status()``, ``set_goal()``, ``reset()``: the paper's switched
    torque undulation (law "undulation") or the LQR with a yaw term (law "yaw_feedback").
simulate_zoh(model, x0, t_final, controller, ...)
    Zero-order hold at the control rate with the compiled RK4 period (what the sim node does).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from .blas import one_blas_thread
from .errors import ModelInputError
from .lqr import (BRYSON_MAX_TORQUE, DEFAULT_MAX_UNDULATION_EFFORT, LQRController,
                  default_weights, torque_undulation_controller, undulation_alpha)
from .simulate import DIVERGENCE_ANGLE_DEG, initial_state, simulate_batch
from .stepper import ChainSimulator

#: Laws of :class:`HeadingController`.
LAWS = ("undulation", "yaw_feedback")
#: How the "undulation" law predicts the coast after switch-off.
PREDICTIONS = ("simulate", "linear", "none")
#: Candidate inputs of :func:`calibrate_turns` (normalised amplitude, Hz): the part of the
#: amplitude x frequency plane where the yaw-rate study finds the fastest turns of both signs.
CALIBRATION_AMPLITUDES = (0.5, 0.75, 1.0)
CALIBRATION_FREQUENCIES_HZ = (0.6, 0.7, 0.8, 1.0, 1.2, 1.3, 1.4, 1.6)


def _wrap(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def _check_angle(value, name):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelInputError(f"{name} must be a number (rad), got {value!r}") from None
    if not math.isfinite(v):
        raise ModelInputError(f"{name} must be finite (rad), got {value!r}")
    return v


def _check_positive(value, name, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelInputError(f"{name} must be a number ({unit}), got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ModelInputError(f"{name} must be a positive number ({unit}), got {value!r}")
    return v


def _states(model, X):
    try:
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError):
        raise ModelInputError("states must be numeric") from None
    if X.ndim == 0 or X.shape[-1] != model.state_size:
        raise ModelInputError(f"states must have last dimension {model.state_size} for "
                              f"n_links={model.n}, got shape {X.shape}")
    return X


# ---------------------------------------------------------------------------- heading
def com_velocity(model, X):
    """Inertial centre-of-mass velocity (m/s), shape ``X.shape[:-1] + (3,)``.

    The same quantity as ``model.telemetry(x).com_velocity`` (tested equal), vectorised:
    ``v_G,j = v + omega x G_j + dG_j/dt`` per link centre G_j (body frame, equal links), mean
    over the links, rotated to the inertial frame with C^T (chain.py).
    """
    X = _states(model, X)
    nj, ell = model.n_joints, model.link_length
    lead = X.shape[:-1] + (1,)
    th = np.concatenate([np.zeros(lead), X[..., 12:12 + nj]], axis=-1)
    thd = np.concatenate([np.zeros(lead), X[..., 12 + nj:12 + 2 * nj]], axis=-1)
    ex, ey = np.cos(th), np.sin(th)
    cx, cy = -ey, ex          # chord direction c_j = z x e_j; de_j/dt = thd_j c_j

    def before(a):            # sum over the links ahead of j (exclusive prefix sum)
        return np.cumsum(a, axis=-1) - a

    # Link j runs from joint j along -e_j: G_j = -l sum_{i<j} e_i - l/2 e_j.
    gx = -ell * before(ex) - 0.5 * ell * ex
    gy = -ell * before(ey) - 0.5 * ell * ey
    gdx = -ell * before(thd * cx) - 0.5 * ell * thd * cx
    gdy = -ell * before(thd * cy) - 0.5 * ell * thd * cy
    wx, wy, wz = X[..., 9:10], X[..., 10:11], X[..., 11:12]
    vb = (X[..., 6] + (-wz * gy + gdx).mean(-1),
          X[..., 7] + (wz * gx + gdy).mean(-1),
          X[..., 8] + (wx * gy - wy * gx).mean(-1))
    phi, psi, chi = X[..., 3], X[..., 4], X[..., 5]
    cf, sf, cp, sp, cc, sc = (np.cos(phi), np.sin(phi), np.cos(psi), np.sin(psi),
                              np.cos(chi), np.sin(chi))
    C = ((cp * cc, cp * sc, -sp),                                # C = Rx(phi) Ry(psi) Rz(chi)
         (sf * sp * cc - cf * sc, sf * sp * sc + cf * cc, sf * cp),
         (cf * sp * cc + sf * sc, cf * sp * sc - sf * cc, cf * cp))
    return np.stack([C[0][i] * vb[0] + C[1][i] * vb[1] + C[2][i] * vb[2] for i in range(3)],
                    axis=-1)


def heading(model, X):
    """Heading (rad, in [-pi, pi]): direction of the horizontal CoM velocity, atan2(V_Y, V_X).

    ``X`` is one state or a stack of states (any leading axes).
    """
    V = com_velocity(model, X)
    return np.arctan2(V[..., 1], V[..., 0])


def heading_offset(model, fixed_point):
    """heading - chi at a fixed point (rad): constant along its straight glide, any chi."""
    x = np.asarray(fixed_point.state, dtype=float)
    return float(_wrap(heading(model, x) - x[5]))


@one_blas_thread
def mean_yaw_rate(t, heading_rad, fit_from_s, frequency_hz=None, harmonics=3):
    """Mean yaw rate (rad/s): slope of the least-squares line through the unwrapped heading
    over ``t >= fit_from_s`` (after the transient).

    With ``frequency_hz`` (of the undulation) the fit also has sines and cosines of the first
    ``harmonics`` multiples of it, so that the ripple within a cycle does not bias the slope
    (a plain line through a few cycles of a large ripple is off by up to a few tenths of a
    deg/s). ``heading_rad`` may have leading axes (one row per trajectory, the last axis along
    ``t``; then ``frequency_hz`` is a number or one per row); rows with a NaN in the window give
    NaN.
    """
    t = np.asarray(t, dtype=float)
    h = np.asarray(heading_rad, dtype=float)
    sel = t >= fit_from_s
    if sel.sum() < 3 + 2 * harmonics:
        raise ModelInputError(f"mean_yaw_rate: too few samples at t >= {fit_from_s} s")
    ts = t[sel] - t[sel].mean()
    hs = h[..., sel]
    lead = hs.shape[:-1]
    hs = hs.reshape(-1, ts.size)
    bad = ~np.all(np.isfinite(hs), axis=-1)
    hs = np.unwrap(np.where(np.isfinite(hs), hs, 0.0), axis=-1)
    if frequency_hz is None:
        slope = (hs * ts).sum(-1) / (ts * ts).sum()
    else:
        f = np.broadcast_to(np.asarray(frequency_hz, dtype=float).ravel()
                            if np.ndim(frequency_hz) else float(frequency_hz), (hs.shape[0],))
        slope = np.empty(hs.shape[0])
        for b in range(hs.shape[0]):
            cols = [np.ones_like(ts), ts]
            for k in range(1, harmonics + 1):
                if f[b] > 0:
                    w = 2 * np.pi * k * f[b]
                    cols += [np.sin(w * t[sel]), np.cos(w * t[sel])]
            coef = np.linalg.lstsq(np.column_stack(cols), hs[b], rcond=None)[0]
            slope[b] = coef[1]
    return np.where(bad, np.nan, slope).reshape(lead)


def mirror_state(model, x):
    """The left-right mirror image of a state (reflection Y -> -Y, body y -> -y): position
    (X, -Y, Z), Euler angles (-phi, psi, -chi), v (v_x, -v_y, v_z), omega (-p, q, -r), shape
    -theta, -dtheta/dt. With the joint torques negated the equations of motion map onto
    themselves (tested), so a glide and its mirror image turn opposite ways."""
    x = _states(model, x)
    sign = np.ones(model.state_size)
    sign[[1, 3, 5, 7, 9, 11]] = -1.0
    sign[12:] = -1.0
    return x * sign


def mirror_fixed_point(model, fixed_point):
    """The mirror-image fixed point (:func:`mirror_state`; torques negated): the same glide
    reflected left to right (fixed_point.py lists only the members with v_y > 0)."""
    from .fixed_point import FixedPoint

    return FixedPoint(state=mirror_state(model, fixed_point.state),
                      torque=-np.asarray(fixed_point.torque, dtype=float),
                      angle_of_attack_deg=np.array(fixed_point.angle_of_attack_deg),
                      sweep_deg=-np.asarray(fixed_point.sweep_deg, dtype=float),
                      residual=fixed_point.residual, family=None)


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
    if not isinstance(controller, LQRController) or controller.model.n != model.n:
        raise ModelInputError("measure_yaw_rates needs an LQRController of this model")
    a = np.atleast_1d(np.asarray(amplitudes, dtype=float))
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    if a.ndim != 1 or a.shape != f.shape or a.size == 0:
        raise ModelInputError(f"amplitudes and frequencies_hz must be 1-D of the same length, "
                              f"got {a.shape} and {f.shape}")
    t_final = _check_positive(t_final, "t_final", "s")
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


def chi_rate_row(model, x_e, tau_e, step=1e-6):
    """d(chi_dot)/d(x_r) at (x_e, tau_e): eq. (3)'s chi row linearised (central differences
    of the model's right-hand side), (nr,)."""
    idx = model.reduced_indices
    row = np.zeros(idx.size)
    for k in range(idx.size):
        d = np.zeros(model.state_size)
        d[idx[k]] = step
        row[k] = (model.derivatives(0.0, x_e + d, tau_e)[5]
                  - model.derivatives(0.0, x_e - d, tau_e)[5]) / (2 * step)
    return row


def coast_weights(model, lqr):
    """w with ``w . (x_r - x_r,e)`` = the change of chi (rad) while LQR alone brings the
    linearised closed loop back from that deviation to the fixed point:
    integral of c^T exp((A - B K) t) dx dt = -c^T (A - B K)^-1 dx."""
    c = chi_rate_row(model, lqr.x_e, lqr.tau_e)
    return -np.linalg.solve((lqr.A - lqr.B @ lqr.K).T, c)


# ---------------------------------------------------------------------------- the law
@dataclass
class HeadingStatus:
    """What the heading law is doing (after its last call).

    turning : bool, the turn input is on (law "undulation") or the heading error is outside
        the hold band (law "yaw_feedback").
    heading_error_rad : goal minus measured heading, wrapped to [-pi, pi).
    heading_rad, goal_heading_rad : rad.
    direction : +1 / -1 of the current turn, 0 when holding.
    amplitude, frequency_hz : the undulation input applied now (0 when off).
    predicted_final_error_rad : (law "undulation", while turning) the error predicted if the
        input stopped at the last zero of the sine (NaN otherwise).
    long_way : (law "undulation") the current turn goes the long way round (more than half a
        turn), because no input turns this chain the short way.
    blocked : (law "undulation") the error is outside the on-heading band but no input turns
        this chain towards the goal in time (the short way has none, and the long way is
        taken only beyond long_way_band_rad): holding, the goal not reached.
    """

    turning: bool
    heading_error_rad: float
    heading_rad: float
    goal_heading_rad: float
    direction: int
    amplitude: float
    frequency_hz: float
    predicted_final_error_rad: float = float("nan")
    long_way: bool = False
    blocked: bool = False


class HeadingController:
    """LQR about the fixed point (eq. 5) plus a heading law; call as ``(t, x) -> tau`` (N m).

    Laws
    ----
    "undulation" (the paper's proposal, section 4): torque undulation (eq. 6,
        ``alpha_u h sin(2 pi f (t - t_on))``, starting at a zero of the sine) is switched on
        when the heading error exceeds ``on_band_rad`` and off at a zero of the sine. Which
        zero: the LQR's recovery after switch-off turns the glider further (the coast; from
        -15 to +40 deg here, and different at up and down zeros), so at each zero the law
        predicts the final heading if it stopped there (:meth:`predicted_coast_rad`: LQR
        alone flown ahead from the present state, or its linearisation) and stops at the zero
        predicted to end closest to the goal (compared with the next zeros of both kinds,
        half a period of turning later). The input
        (amplitude, frequency) of each direction comes from ``turns`` (default
        :func:`calibrate_turns`): the sign of the yaw rate is chosen by the input, not by the
        sign of h. The direction is the one that gets there first at the measured rates (the
        long way round when the other is not available or slower, but only for an error
        above ``long_way_band_rad``). After a turn it holds for ``settle_s`` before it may
        start another (with the band, the hysteresis that keeps it from chattering). A turn starts only while |phi|, |psi| < tilt_gate_rad / 2.
    "yaw_feedback" (the fix): LQR designed on the reduced state augmented with chi
        (chi_dot of eq. 3 linearised about the fixed point; Bryson weight
        ``1 / yaw_max_deviation_rad^2``), so the yaw error acts through the shape torques:
        ``tau = tau_e - K_r (x_r - x_r,e) - k_chi sat(chi - chi_goal)``, with the error
        saturated at ``yaw_error_limit_rad`` (a bounded turning torque for large goal changes)
        and ``chi_goal = goal - heading_offset``. Blended into the plain LQR (eq. 5) as the
        tilt max(|phi|, |psi|) goes from tilt_gate_rad / 2 to tilt_gate_rad (recover first,
        then turn).

    Parameters
    ----------
    model : ChainModel, n_links >= 3.
    fixed_point : FixedPoint, optional (default ``model.fixed_point()``).
    goal_heading_rad : float, rad (heading as defined in this module).
    law : {"undulation", "yaw_feedback"}.
    turns : dict {+1: settings, -1: settings}, optional (law "undulation"): each a
        TurnSetting, a tuple of them (fastest first) or None; default: measured by
        :func:`calibrate_turns` (about 1 s).
    on_band_rad : float, rad (default 5 deg).  long_way_band_rad : float, rad (default 45 deg).
    settle_s : float, s (default 3).  tilt_gate_rad : float, rad (default 20 deg).
    fine_time_s : float, s (default 5): a turn that the direction's fine (last, slowest)
        setting completes within this time at its measured rate uses it (finer stops for
        small corrections), a longer one the fastest (first) setting.
    yaw_max_deviation_rad, yaw_error_limit_rad : float, rad (law "yaw_feedback"; default
        10 and 20 deg).
    predict : {"simulate", "linear", "none"}, coast_horizon_s : float, s (law "undulation"):
        how the coast is predicted (:meth:`predicted_coast_rad`; default simulate, 6 s).
    lqr_max_torque : float, N m, Bryson torque of R (default lqr.BRYSON_MAX_TORQUE).
    max_effort : float, N m, effort of normalised amplitude 1 (eq. A.3).

    The controller keeps state (the turn, the unwrapped heading): call it once per control
    period at non-decreasing ``t`` (zero-order hold, as the sim node and :func:`simulate_zoh`
    do; not inside an adaptive integrator's stages); :meth:`reset` starts over.
    """

    @one_blas_thread
    def __init__(self, model, fixed_point=None, goal_heading_rad=0.0, law="undulation",
                 turns=None, on_band_rad=math.radians(5.0), long_way_band_rad=math.radians(45.0),
                 settle_s=3.0, tilt_gate_rad=math.radians(20.0),
                 fine_time_s=5.0,
                 yaw_max_deviation_rad=math.radians(10.0),
                 yaw_error_limit_rad=math.radians(20.0), predict="simulate",
                 coast_horizon_s=6.0, lqr_max_torque=BRYSON_MAX_TORQUE,
                 max_effort=DEFAULT_MAX_UNDULATION_EFFORT):
        if law not in LAWS:
            raise ModelInputError(f"law must be one of {LAWS}, got {law!r}")
        if predict not in PREDICTIONS:
            raise ModelInputError(f"predict must be one of {PREDICTIONS}, got {predict!r}")
        self.law, self.predict = law, predict
        self.model = model
        self.coast_horizon_s = _check_positive(coast_horizon_s, "coast_horizon_s", "s")
        self.on_band_rad = _check_positive(on_band_rad, "on_band_rad", "rad")
        self.long_way_band_rad = _check_positive(long_way_band_rad, "long_way_band_rad", "rad")
        if self.on_band_rad >= math.pi or self.long_way_band_rad >= math.pi:
            raise ModelInputError("on_band_rad and long_way_band_rad must be below pi")
        self.settle_s = _check_positive(settle_s, "settle_s", "s")
        self.fine_time_s = _check_positive(fine_time_s, "fine_time_s", "s")
        self.tilt_gate_rad = _check_positive(tilt_gate_rad, "tilt_gate_rad", "rad")
        self.yaw_error_limit_rad = _check_positive(yaw_error_limit_rad, "yaw_error_limit_rad",
                                                   "rad")
        yaw_dev = _check_positive(yaw_max_deviation_rad, "yaw_max_deviation_rad", "rad")
        lqr_max_torque = _check_positive(lqr_max_torque, "lqr_max_torque", "N m")
        max_effort = _check_positive(max_effort, "max_effort", "N m")
        Q, R = default_weights(model, max_torque=lqr_max_torque)
        self.lqr = torque_undulation_controller(model, fixed_point, amplitude=0.0, Q=Q, R=R,
                                                max_effort=max_effort)
        self.fixed_point = self.lqr.fixed_point
        self.offset_rad = heading_offset(model, self.fixed_point)
        if law == "yaw_feedback":
            self.K_aug = _yaw_augmented_gain(model, self.lqr, Q, R, yaw_dev)
            self.turns = {1: (), -1: ()}
        else:
            self.K_aug = None
            self.turns = calibrate_turns(model, self.lqr) if turns is None else \
                self._check_turns(turns)
            if not self.turns[1] and not self.turns[-1]:
                raise ModelInputError("no torque-undulation input turns this glider either way "
                                      "(turns has no setting); use law='yaw_feedback'")
            self._coast_w = coast_weights(model, self.lqr)
        self.set_goal(goal_heading_rad)
        self.reset()

    @staticmethod
    def _check_turns(turns):
        if not isinstance(turns, dict) or set(turns) - {1, -1}:
            raise ModelInputError("turns must be a dict {+1: settings, -1: settings}, each a "
                                  "TurnSetting, a tuple of them (fastest first) or None")
        out = {}
        for sign in (1, -1):
            v = turns.get(sign)
            v = () if v is None else (v,) if isinstance(v, TurnSetting) else tuple(v)
            for s in v:
                if not isinstance(s, TurnSetting):
                    raise ModelInputError(f"turns[{sign}] must hold TurnSetting objects, got "
                                          f"{type(s).__name__}")
                if not (s.amplitude > 0 and s.frequency_hz > 0):
                    raise ModelInputError(f"turns[{sign}]: need amplitude > 0 and "
                                          f"frequency_hz > 0, got {s}")
                if not sign * s.yaw_rate_rad_s > 0:
                    raise ModelInputError(f"turns[{sign}]: its measured yaw rate "
                                          f"{s.yaw_rate_rad_s:g} rad/s does not turn that way")
            out[sign] = v
        return out

    # ------------------------------------------------------------------ state
    def set_goal(self, goal_heading_rad):
        """New goal heading (rad, any value; wrapped). The current turn is re-decided at the
        next call (an undulation in progress still ends at a zero of its sine)."""
        self.goal_heading_rad = float(_wrap(_check_angle(goal_heading_rad,
                                                         "goal_heading_rad")))
        self._new_goal = True

    def reset(self):
        """Forget the turn in progress and the heading history (a new run)."""
        self._t_last = None
        self._direction = 0       # turn in progress: +1, -1 or 0
        self._stopping = False    # a new goal the other way: stop at the next zero
        self._t_on = 0.0
        self._setting = None      # TurnSetting of the turn in progress
        self._half = 0            # zeros of the sine passed since the turn started
        self._e_prev = None       # predicted final error at the previous zero, rad
        self._t_off = -math.inf   # end of the last turn (the settle time runs from here)
        self._target = 0.0        # unwrapped heading the current turn aims at, rad
        self._long_way = False    # the current turn goes more than half a turn
        self._h_prev = None
        self._h_unwrapped = 0.0   # heading accumulated call by call (no 2 pi jumps), rad
        self._new_goal = True
        self._status = HeadingStatus(False, float("nan"), float("nan"),
                                     self.goal_heading_rad, 0, 0.0, 0.0)

    def status(self, t=None, x=None):
        """:class:`HeadingStatus` after the last call (or, given ``x``, with the heading and
        the error of that state; the turn state is not advanced)."""
        if x is None:
            return self._status
        h = float(heading(self.model, self.model.check_state(x)))
        s = copy.copy(self._status)
        s.heading_rad = h
        s.heading_error_rad = float(_wrap(self.goal_heading_rad - h))
        return s

    def predicted_coast_rad(self, x):
        """Heading change (rad) predicted if the undulation stopped now.

        ``predict="simulate"``: LQR alone flown from ``x`` for ``coast_horizon_s`` with the
        compiled batch integrator (a few ms); ``"linear"``: the chi change of the linearised
        LQR recovery (:func:`coast_weights`) plus the change of heading - chi back to its
        fixed-point value (it misses up to ~10 deg of a 40 deg coast for n = 4); ``"none"``:
        0 (the paper's proposal taken literally: off when the goal is reached).
        """
        x = self.model.check_state(x)
        if self.predict == "none":
            return 0.0
        h = float(heading(self.model, x))
        if self.predict == "linear":
            dchi = float(self._coast_w @ (x[self.model.reduced_indices] - self.lqr.xr_e))
            return dchi + float(_wrap(self.offset_rad - (h - x[5])))
        r = simulate_batch(self.model, x[None, :], self.coast_horizon_s, self.lqr)
        if r.diverged[0]:
            return float("nan")
        return float(_wrap(heading(self.model, r.x_final[0]) - h))

    # ------------------------------------------------------------------ the law
    def __call__(self, t, x):
        t = _check_angle(t, "t")
        x = self.model.check_state(x)
        if self._t_last is not None and t < self._t_last:
            raise ModelInputError(f"HeadingController: t = {t} s went back from "
                                  f"{self._t_last} s; call reset() for a new run")
        self._t_last = t
        h = float(heading(self.model, x))
        err = float(_wrap(self.goal_heading_rad - h))
        tilt = max(abs(x[3]), abs(x[4]))
        if self.law == "yaw_feedback":
            return self._yaw_feedback(x, h, err, tilt)
        return self._undulation(t, x, h, err, tilt)

    def _yaw_feedback(self, x, h, err, tilt):
        chi_goal = self.goal_heading_rad - self.offset_rad
        e_chi = float(np.clip(_wrap(x[5] - chi_goal), -self.yaw_error_limit_rad,
                              self.yaw_error_limit_rad))
        xr = x[self.model.reduced_indices] - self.lqr.xr_e
        # eq. (5) with the gain of the chi-augmented design, plus its yaw column.
        aug = self.lqr.tau_e - self.K_aug[:, :-1] @ xr - self.K_aug[:, -1] * e_chi
        g = self.tilt_gate_rad
        s = float(np.clip((g - tilt) / (0.5 * g), 0.0, 1.0))   # 1 upright .. 0 tilted
        tau = aug if s == 1.0 else s * aug + (1.0 - s) * self.lqr.feedback(x)
        turning = abs(err) > self.on_band_rad
        self._status = HeadingStatus(turning, err, h, self.goal_heading_rad,
                                     (1 if err > 0 else -1) if turning else 0, 0.0, 0.0)
        return tau

    def _undulation(self, t, x, h, err, tilt):
        tau = self.lqr.feedback(x)                                    # eq. (5)
        if self._h_prev is not None:
            self._h_unwrapped += float(_wrap(h - self._h_prev))
        self._h_prev = h
        if self._new_goal:
            self._new_goal = False
            self._t_off = -math.inf          # a new goal may start a turn at once
            if self._direction:
                d = self._choose(err)
                if d == self._direction:     # goal moved, same way: aim at the new goal
                    self._target = self._h_unwrapped + d * float((d * err) % (2 * math.pi))
                    self._e_prev = None
                else:
                    self._stopping = True
        if self._direction == 0 and t - self._t_off >= self.settle_s and \
                tilt < 0.5 * self.tilt_gate_rad:
            d = self._choose(err)
            if d:
                # The fine input for a small correction, the fastest otherwise.
                remaining = float((d * err) % (2 * math.pi))
                fine = self.turns[d][-1]
                self._setting = fine if remaining <= self.fine_time_s * abs(
                    fine.yaw_rate_rad_s) else self.turns[d][0]
                self._direction, self._t_on, self._half = d, t, 0
                self._stopping, self._e_prev = False, None
                self._target = self._h_unwrapped + d * float((d * err) % (2 * math.pi))
                self._long_way = remaining > math.pi
        amp = freq = 0.0
        predicted = float("nan")
        if self._direction:
            d = self._direction
            s = self._setting
            phase = 2.0 * math.pi * s.frequency_hz * (t - self._t_on)
            half = int(math.floor(phase / math.pi + 1e-9))
            stop = False
            if half > self._half:            # a zero of the sine since the last call
                self._half = half
                # Final error (rad, in the turn's direction) if stopped here; the next zeros
                # of the same and of the other kind come half a period of turning later.
                coast = self.predicted_coast_rad(x)
                if not math.isfinite(coast):   # LQR alone would not recover from here
                    coast = 0.0
                e = d * (self._target - self._h_unwrapped) - d * coast
                step = max(d * s.yaw_rate_rad_s, 0.0) * 0.5 / s.frequency_hz
                later = [abs(e - 2 * step)]
                if self._e_prev is not None:
                    later.append(abs(self._e_prev - 2 * step))
                stop = self._stopping or abs(e) <= min(later) or e <= 0.0
                self._e_prev = e
                predicted = e
            if stop:
                self._direction, self._stopping, self._t_off = 0, False, t   # off at a zero
            else:
                amp, freq = s.amplitude, s.frequency_hz
                alpha = undulation_alpha(self.lqr.h, amp, self.model.n, self.lqr.max_effort)
                tau = tau + alpha * self.lqr.h * math.sin(phase)      # eq. (6), switched
        blocked = self._direction == 0 and abs(err) > self.on_band_rad and \
            self._choose(err) == 0
        self._status = HeadingStatus(self._direction != 0, err, h, self.goal_heading_rad,
                                     self._direction, amp, freq, predicted,
                                     long_way=bool(self._direction and self._long_way),
                                     blocked=bool(blocked))
        return tau

    def _choose(self, err):
        """Turn direction for a heading error (0: hold): the available direction that gets
        there first at its fastest measured rate (the long way round only for an error larger
        than long_way_band_rad)."""
        if abs(err) <= self.on_band_rad:
            return 0
        best = None
        for d in (1, -1):
            if not self.turns[d]:
                continue
            remaining = (d * err) % (2 * math.pi)
            if remaining > math.pi and abs(err) <= self.long_way_band_rad:
                continue
            time = remaining / abs(self.turns[d][0].yaw_rate_rad_s)
            if best is None or time < best[0]:
                best = (time, d)
        return 0 if best is None else best[1]


@one_blas_thread
def _yaw_augmented_gain(model, lqr, Q, R, yaw_max_deviation_rad):
    """K of the LQR on (x_r, chi): chi_dot (eq. 3) linearised about the fixed point,
    chi weighted 1 / yaw_max_deviation_rad^2 (Bryson), the same R."""
    from scipy.linalg import solve_continuous_are

    nr = model.reduced_indices.size
    A = np.zeros((nr + 1, nr + 1))
    A[:nr, :nr] = lqr.A
    A[nr, :nr] = chi_rate_row(model, lqr.x_e, lqr.tau_e)
    B = np.vstack([lqr.B, np.zeros((1, lqr.B.shape[1]))])
    Qa = np.zeros((nr + 1, nr + 1))
    Qa[:nr, :nr] = Q
    Qa[nr, nr] = 1.0 / yaw_max_deviation_rad ** 2
    P = solve_continuous_are(A, B, Qa, R)
    return np.linalg.solve(R, B.T @ P)


# ---------------------------------------------------------------------------- simulation
@dataclass
class HeadingRun:
    """Result of :func:`simulate_zoh`: samples at the control rate (t = 0 first).

    t : (k,) s.  x : (k, state_size).  tau : (k, n-1) N m applied over [t_i, t_i + dt).
    heading_rad : (k,) unwrapped.  turning : (k,) bool.  diverged : bool.
    divergence_time : float or None, s.
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    heading_rad: np.ndarray
    turning: np.ndarray
    diverged: bool
    divergence_time: float | None


@one_blas_thread
def simulate_zoh(model, x0, t_final, controller, control_dt=0.01, n_sub=10,
                 divergence_deg=DIVERGENCE_ANGLE_DEG, feedback="air"):
    """Fly ``controller`` the way the sim node does: its torque held over each control period
    of ``control_dt`` s (zero-order hold), integrated by the sim node's own core
    (:class:`~.stepper.ChainSimulator`: ``n_sub`` classical RK4 steps of
    ``control_dt / n_sub``, one compiled call per period, the wind of
    ``model.wind`` at the period's time). Stops when |phi| or |psi| reaches ``divergence_deg``
    (checked at the control rate) or the state stops being finite. ``feedback``: "air" (the
    controller is given the state relative to the air, as simulate does by default) or
    "inertial"; the same in still air.
    """
    from .simulate import MAX_T_FINAL_S, _check_law, _check_samples

    if not isinstance(feedback, str) or feedback not in ("air", "inertial"):
        raise ModelInputError(f"feedback must be 'air' or 'inertial', got {feedback!r}"[:160])
    if controller is None:
        raise ModelInputError("simulate_zoh: controller must be callable, got None")
    _check_law(model, controller, None, "simulate_zoh")
    air = feedback == "air" and not model.wind.is_still
    t_final = _check_positive(t_final, "t_final", "s")
    if t_final > MAX_T_FINAL_S:
        raise ModelInputError(f"t_final must be at most {MAX_T_FINAL_S:g} s, got {t_final!r}")
    control_dt = _check_positive(control_dt, "control_dt", "s")
    _check_samples(t_final, control_dt, model.state_size, "control_dt")
    if isinstance(n_sub, bool) or not (isinstance(n_sub, (int, np.integer)) and
                                       1 <= n_sub <= 100000):
        raise ModelInputError(f"n_sub must be an integer in 1..100000, got {n_sub!r}"[:160])
    x = model.check_state(x0, "x0").copy()
    divergence_deg = _check_positive(divergence_deg, "divergence_deg", "deg")
    limit = math.radians(divergence_deg)
    steps = int(round(t_final / control_dt))
    S = model.state_size
    xs = np.empty((steps + 1, S))
    taus = np.zeros((steps + 1, model.n_joints))
    turning = np.zeros(steps + 1, bool)
    xs[0] = x
    diverged, t_div, k = False, None, 0
    if max(abs(x[3]), abs(x[4])) >= limit:
        diverged, t_div = True, 0.0
    # The sim node's core flies it: the same periods, time grid and divergence rule.
    core = ChainSimulator(model, x)
    dt = control_dt / n_sub
    while not diverged and k < steps:
        t, x = core.t, core.x  # (t = k control_dt)
        tau = np.asarray(controller(t, model.air_relative_state(t, x) if air else x),
                         dtype=float)
        taus[k] = tau
        st = getattr(controller, "status", None)
        turning[k] = bool(st().turning) if callable(st) else False
        outcome = core.advance(control_dt, dt, divergence_deg, tau=tau)
        k += 1
        xs[k] = core.failed_state if outcome == "failed" else core.x
        if outcome != "stepped":
            diverged, t_div = True, k * control_dt
    xs, taus, turning = xs[:k + 1], taus[:k + 1], turning[:k + 1]
    if k:
        taus[k] = taus[k - 1]
        turning[k] = turning[k - 1]
    return HeadingRun(t=np.arange(k + 1) * control_dt, x=xs, tau=taus,
                      heading_rad=np.unwrap(heading(model, xs)), turning=turning,
                      diverged=diverged, divergence_time=t_div)
