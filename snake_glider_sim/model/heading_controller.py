"""The heading laws (issue 13; beyond the paper): :class:`HeadingController`.

The paper (section 4, discussion of figure 3) observes that torque undulation (equation 6)
makes the yaw drift "predictable and constant in average" and proposes to use it to *drive*
the model in yaw: switch the periodic input on until the desired direction is reached, then
off, and let the LQR (equation 5) settle the rest. chi (the yaw of link 1) is cyclic: it
appears in no equation of motion and is not in the LQR's reduced state, so the LQR neither
holds nor restores it. This module builds that switching law, and the natural fix (a yaw
term in the feedback, through the shape); the yaw drift is measured in :mod:`.turn_calibration`.

Laws: "undulation" (the paper's proposal, switched torque undulation with the turn inputs of
:mod:`.turn_calibration`) and "yaw_feedback" (the LQR designed with chi in its state); the
heading is the one of :mod:`.heading`.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from .batch import simulate_batch
from .blas import one_blas_thread
from .errors import ModelInputError, check_angle, check_positive
from .heading import heading, heading_offset, wrap_angle
from .lqr import (BRYSON_MAX_TORQUE, DEFAULT_MAX_UNDULATION_EFFORT, default_weights,
                  torque_undulation_controller, undulation_alpha)
from .turn_calibration import TurnSetting, calibrate_turns

#: Laws of :class:`HeadingController`.
LAWS = ("undulation", "yaw_feedback")
#: How the "undulation" law predicts the coast after switch-off.
PREDICTIONS = ("simulate", "linear", "none")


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
        start another (with the band, the hysteresis that keeps it from chattering). A turn
        starts only while |phi|, |psi| < tilt_gate_rad / 2.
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
        self.coast_horizon_s = check_positive(coast_horizon_s, "coast_horizon_s", "s")
        self.on_band_rad = check_positive(on_band_rad, "on_band_rad", "rad")
        self.long_way_band_rad = check_positive(long_way_band_rad, "long_way_band_rad", "rad")
        if self.on_band_rad >= math.pi or self.long_way_band_rad >= math.pi:
            raise ModelInputError("on_band_rad and long_way_band_rad must be below pi")
        self.settle_s = check_positive(settle_s, "settle_s", "s")
        self.fine_time_s = check_positive(fine_time_s, "fine_time_s", "s")
        self.tilt_gate_rad = check_positive(tilt_gate_rad, "tilt_gate_rad", "rad")
        self.yaw_error_limit_rad = check_positive(yaw_error_limit_rad, "yaw_error_limit_rad",
                                                  "rad")
        yaw_dev = check_positive(yaw_max_deviation_rad, "yaw_max_deviation_rad", "rad")
        lqr_max_torque = check_positive(lqr_max_torque, "lqr_max_torque", "N m")
        max_effort = check_positive(max_effort, "max_effort", "N m")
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
        self.goal_heading_rad = float(wrap_angle(check_angle(goal_heading_rad,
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
        s.heading_error_rad = float(wrap_angle(self.goal_heading_rad - h))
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
            return dchi + float(wrap_angle(self.offset_rad - (h - x[5])))
        r = simulate_batch(self.model, x[None, :], self.coast_horizon_s, self.lqr)
        if r.diverged[0]:
            return float("nan")
        return float(wrap_angle(heading(self.model, r.x_final[0]) - h))

    # ------------------------------------------------------------------ the law
    def __call__(self, t, x):
        t = check_angle(t, "t")
        x = self.model.check_state(x)
        if self._t_last is not None and t < self._t_last:
            raise ModelInputError(f"HeadingController: t = {t} s went back from "
                                  f"{self._t_last} s; call reset() for a new run")
        self._t_last = t
        h = float(heading(self.model, x))
        err = float(wrap_angle(self.goal_heading_rad - h))
        tilt = max(abs(x[3]), abs(x[4]))
        if self.law == "yaw_feedback":
            return self._yaw_feedback(x, h, err, tilt)
        return self._undulation(t, x, h, err, tilt)

    def _yaw_feedback(self, x, h, err, tilt):
        chi_goal = self.goal_heading_rad - self.offset_rad
        e_chi = float(np.clip(wrap_angle(x[5] - chi_goal), -self.yaw_error_limit_rad,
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
            self._h_unwrapped += float(wrap_angle(h - self._h_prev))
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
