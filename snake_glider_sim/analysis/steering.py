"""Beyond the paper (issue 13): the yaw rate of torque undulation and heading control.

``yaw-rate``: for each n, the mean yaw rate (deg/s) that LQR + torque undulation (equations 5
and 6) produces from the fixed point (velocity 2 % above it, figure 3's small deviation) over
an amplitude x frequency grid, for h and for -h (compiled Dormand-Prince batch), plus a
phase check (the sine shifted by 0, 90, 180, 270 deg, flown at the control rate). The rate is
the slope of a least-squares line through the unwrapped heading (direction of the horizontal
CoM velocity, :mod:`snake_glider_sim.model.heading`; with three harmonics of the
undulation frequency in the fit, so the ripple does not bias it) over the second half of the
run; the slopes over the two halves of that window say whether the transient is over.

``heading``: the heading controller of :mod:`snake_glider_sim.model.heading_controller`, both laws
("undulation": the paper's switched torque undulation; "yaw_feedback": the LQR with a yaw
term), flown as the sim node flies it (100 Hz zero-order hold, ``rk4_period`` with 10 RK4
steps of 1 ms): goal changes from the fixed point (time to within 5 deg, overshoot, altitude
lost per degree), and the share of figure 4's initial conditions (phi_i x psi_i) that stay
upright (|phi|, |psi| < 80 deg) while turning to a goal, against LQR alone holding.
"""
from __future__ import annotations

import math
import os
from functools import lru_cache

import numpy as np

from ..model import ChainModel, ModelInputError, initial_state, torque_undulation_controller
from ..model.heading import heading, mean_yaw_rate, mirror_fixed_point
from ..model.heading_controller import HeadingController
from ..model.limits import DIVERGENCE_ANGLE_DEG
from ..model.lqr import default_weights, undulation_alpha
from ..model.turn_calibration import flipped_h, measure_yaw_rates
from ..model.zoh import simulate_zoh
from . import figures
from .tables import below_limit, chunked, frange, percent, write_rows

#: Columns of yaw_rate.csv.
YAW_COLUMNS = ("n", "h_sign", "amplitude", "frequency_hz", "yaw_rate_deg_s",
               "yaw_rate_first_deg_s", "yaw_rate_second_deg_s", "diverged", "peak_phi_deg",
               "peak_psi_deg", "ripple_deg", "altitude_rate_m_s")
#: Columns of yaw_rate_phase.csv.
PHASE_COLUMNS = ("n", "amplitude", "frequency_hz", "phase_deg", "yaw_rate_deg_s", "diverged")
#: Columns of yaw_rate_mirror.csv (the mirror-image fixed point at the fastest cells).
MIRROR_COLUMNS = ("n", "amplitude", "frequency_hz", "yaw_rate_deg_s",
                  "mirror_exact_yaw_rate_deg_s", "mirror_own_h_yaw_rate_deg_s")
#: Columns of heading.csv (one row per goal change from the fixed point).
HEADING_COLUMNS = ("n", "law", "goal_deg", "time_to_5deg_s", "first_within_5deg_s",
                   "overshoot_deg", "final_error_deg", "turned_deg", "altitude_lost_m",
                   "altitude_lost_m_per_deg", "excess_altitude_lost_m_per_deg",
                   "peak_angle_deg", "turning_share", "diverged")
#: Columns of heading_basin.csv (one row per initial condition).
BASIN_COLUMNS = ("n", "law", "goal_deg", "phi_i_deg", "psi_i_deg", "diverged",
                 "divergence_time_s", "peak_angle_deg", "final_error_deg", "within_5deg_end")
#: Columns of heading_series.csv (the runs from the fixed point, sampled at 10 Hz).
SERIES_COLUMNS = ("n", "law", "goal_deg", "t_s", "turned_deg", "altitude_m", "phi_deg",
                  "psi_deg", "turning")


@lru_cache(maxsize=8)
def _lqr(n, max_effort, lqr_max_torque):
    model = ChainModel(n)
    Q, R = default_weights(model, max_torque=lqr_max_torque)
    return model, torque_undulation_controller(model, amplitude=0.0, max_effort=max_effort,
                                               Q=Q, R=R)


#: Laws of the heading study: name -> HeadingController keywords.
LAW_OPTIONS = {
    "undulation": {"law": "undulation"},
    # The paper's proposal taken literally: off at the first zero of the sine once the goal
    # is reached, no coast predicted.
    "undulation_naive": {"law": "undulation", "predict": "none"},
    "yaw_feedback": {"law": "yaw_feedback"},
}


@lru_cache(maxsize=8)
def _heading_controller(n, law, max_effort, lqr_max_torque):
    model = ChainModel(n)
    return model, HeadingController(model, lqr_max_torque=lqr_max_torque,
                                    max_effort=max_effort, **LAW_OPTIONS[law])


# ---------------------------------------------------------------------------- task kinds
def evaluate_yaw_rate(task):
    """Rows (k, len(YAW_COLUMNS) - 4) of a yaw-rate chunk (compiled batch)."""
    model, ctrl = _lqr(int(task["n"]), float(task["max_effort"]), float(task["lqr_max_torque"]))
    if task.get("mirror"):
        # LQR designed about the mirror-image fixed point; "paper": its own h (sum of its phi
        # and psi columns), "exact": the mirror image of this glide's input, -h.
        m = torque_undulation_controller(model, mirror_fixed_point(model, ctrl.fixed_point),
                                         amplitude=0.0, Q=ctrl.Q, R=ctrl.R,
                                         max_effort=ctrl.max_effort)
        if task["mirror"] == "exact":
            m = _with_h(m, -ctrl.h)
        ctrl = m
    if task["h_sign"] < 0:
        ctrl = flipped_h(ctrl)
    cells = np.asarray(task["cells"], dtype=float)
    r = measure_yaw_rates(model, ctrl, cells[:, 0], cells[:, 1], task["t_final"],
                          task["fit_from_s"], task["velocity_deviation"])
    d = np.degrees
    return np.column_stack([d(r.yaw_rate_rad_s), d(r.yaw_rate_first_rad_s),
                            d(r.yaw_rate_second_rad_s), r.diverged.astype(float),
                            d(r.peak_phi_rad), d(r.peak_psi_rad), d(r.ripple_rad),
                            r.altitude_rate_m_s])


def _with_h(ctrl, h):
    import copy

    c = copy.copy(ctrl)
    c.h = np.asarray(h, dtype=float)
    return c


class _PhasedUndulation:
    """LQR + alpha_u h sin(2 pi f t + phase): equation (6) with a phase offset."""

    def __init__(self, lqr, amplitude, frequency_hz, phase_rad):
        self.lqr = lqr
        self.alpha = undulation_alpha(lqr.h, amplitude, lqr.model.n, lqr.max_effort)
        self.w, self.phase = 2 * math.pi * frequency_hz, phase_rad

    def __call__(self, t, x):
        return self.lqr.feedback(x) + self.alpha * self.lqr.h * math.sin(self.w * t + self.phase)


def evaluate_yaw_phase(task):
    """Rows (k, 2): mean yaw rate (deg/s) and diverged, at the control rate (ZOH)."""
    model, lqr = _lqr(int(task["n"]), float(task["max_effort"]), float(task["lqr_max_torque"]))
    out = []
    for a, f, ph in task["cells"]:
        x0 = initial_state(model, lqr.fixed_point, 0.0, 0.0, task["velocity_deviation"])
        run = simulate_zoh(model, x0, task["t_final"],
                           _PhasedUndulation(lqr, a, f, math.radians(ph)))
        if run.diverged:
            out.append([np.nan, 1.0])
            continue
        slope = mean_yaw_rate(run.t, run.heading_rad, task["fit_from_s"], f)
        out.append([math.degrees(float(slope)), 0.0])
    return np.array(out)


def _heading_run(model, ctrl, x0, goal_rad, t_final):
    ctrl.reset()
    h0 = float(heading(model, x0))
    if isinstance(ctrl, HeadingController):
        ctrl.set_goal(h0 + goal_rad)
    return simulate_zoh(model, x0, t_final, ctrl), h0


def run_metrics(series, goal_deg, sink_rate_m_s, band_deg=5.0):
    """Metrics of one goal change (HEADING_COLUMNS[3:]) from its series (SERIES_COLUMNS[3:]
    rows at the control rate, plus a last column 'diverged').

    The goal is taken as the heading change nearest the final heading that equals it modulo
    360 deg (180 deg may be turned either way; a turn the long way round counts as such). The
    time to within ``band_deg`` is the first time after which the error stays inside the band
    to the end of the run (NaN if it is outside at the end); overshoot is the largest turn
    past the goal in the direction turned (deg, >= 0); altitude lost up to that time
    per degree of the goal change, and the part of it beyond what the straight glide
    (``sink_rate_m_s``, m/s, > 0 down) loses in the same time.
    """
    t, turned, z, phi, psi, turning, div = (series[:, k] for k in range(7))
    diverged = bool(div[-1])
    # The goal as an unwrapped heading change: the one nearest the final heading (a 180 deg
    # goal may be reached either way round).
    target = turned[-1] + ((goal_deg - turned[-1] + 180.0) % 360.0 - 180.0)
    err = target - turned
    out = np.abs(err) >= band_deg
    if out[-1] or diverged:
        t5 = np.nan
    else:
        k = np.flatnonzero(out)
        t5 = float(t[k[-1] + 1]) if k.size else 0.0
    inside = np.flatnonzero(~out)
    first = float(t[inside[0]]) if inside.size else np.nan
    overshoot = max(0.0, float(np.max(np.sign(target) * (turned - target))))
    if np.isfinite(t5):
        k5 = int(np.searchsorted(t, t5 - 1e-9))
        lost = float(z[0] - z[k5])
        per = lost / abs(goal_deg)
        excess = (lost - sink_rate_m_s * t5) / abs(goal_deg)
    else:
        lost = per = excess = np.nan
    peak = float(np.max(np.maximum(np.abs(phi), np.abs(psi))))
    return [t5, first, overshoot, float(err[-1]), float(turned[-1]), lost, per, excess, peak,
            float(np.mean(turning)), float(diverged)]


def evaluate_heading_runs(task):
    """Series of goal changes from the fixed point: rows (goal_deg, t, turned_deg, Z, phi_deg,
    psi_deg, turning, diverged) at the control rate, all goals stacked."""
    n, law = int(task["n"]), task["law"]
    model, ctrl = _heading_controller(n, law, float(task["max_effort"]),
                                      float(task["lqr_max_torque"]))
    x0 = initial_state(model, ctrl.fixed_point, 0.0, 0.0, task["velocity_deviation"])
    rows = []
    for g in task["goals_deg"]:
        run, _ = _heading_run(model, ctrl, x0, math.radians(g), task["t_final"])
        rows.append(np.column_stack([
            np.full(run.t.size, g), run.t, np.degrees(run.heading_rad - run.heading_rad[0]),
            run.x[:, 2], np.degrees(run.x[:, 3]), np.degrees(run.x[:, 4]),
            run.turning.astype(float), np.full(run.t.size, float(run.diverged))]))
    return np.vstack(rows)


def sink_rate(n, max_effort, lqr_max_torque):
    """Sinking speed of the CoM at the fixed point (m/s, > 0 down)."""
    from ..model.heading import com_velocity

    model, lqr = _lqr(int(n), float(max_effort), float(lqr_max_torque))
    return -float(com_velocity(model, lqr.fixed_point.state)[2])


def evaluate_heading_basin(task):
    """Rows (k, 5): diverged, divergence time (s, NaN), peak angle (deg), final heading error
    (deg), within 5 deg at the end; law "lqr" holds (LQR alone, no goal)."""
    n, law = int(task["n"]), task["law"]
    if law == "lqr":
        model, ctrl = _lqr(n, float(task["max_effort"]), float(task["lqr_max_torque"]))
    else:
        model, ctrl = _heading_controller(n, law, float(task["max_effort"]),
                                          float(task["lqr_max_torque"]))
    goal = 0.0 if law == "lqr" else float(task["goal_deg"])
    rows = []
    for phi_i, psi_i in task["starts"]:
        x0 = initial_state(model, ctrl.fixed_point, phi_i, psi_i, task["velocity_deviation"])
        if law == "lqr":
            run = simulate_zoh(model, x0, task["t_final"], ctrl)
        else:
            run, _ = _heading_run(model, ctrl, x0, math.radians(goal), task["t_final"])
        turned = math.degrees(run.heading_rad[-1] - run.heading_rad[0])
        err = (goal - turned + 180.0) % 360.0 - 180.0
        peak = float(np.degrees(np.max(np.abs(run.x[:, 3:5]))))
        rows.append([float(run.diverged),
                     np.nan if run.divergence_time is None else run.divergence_time,
                     peak, np.nan if run.diverged else err,
                     float(not run.diverged and abs(err) < 5.0)])
    return np.array(rows)


EVALUATORS = {"yaw_rate": evaluate_yaw_rate, "yaw_phase": evaluate_yaw_phase,
              "heading_runs": evaluate_heading_runs, "heading_basin": evaluate_heading_basin}


# ---------------------------------------------------------------------------- yaw-rate study
def _common(opts):
    return {"velocity_deviation": float(opts.velocity_deviation),
            "max_effort": float(opts.max_effort), "lqr_max_torque": float(opts.lqr_max_torque)}


def run_yaw_rate(opts, runner):

    amps, freqs = frange(opts.amplitudes), frange(opts.frequencies_hz)
    if amps[0] <= 0:
        raise ModelInputError("--amplitudes: the yaw-rate grid needs amplitudes > 0 "
                              "(amplitude 0 is LQR alone, no drift)")
    if freqs[0] <= 0:
        raise ModelInputError("--frequencies-hz: need frequencies > 0")
    fit_from = opts.t_final / 2 if opts.fit_from is None else opts.fit_from
    if not 0 <= fit_from < opts.t_final:
        raise ModelInputError("--fit-from must be in [0, --t-final)")
    A, F = np.meshgrid(amps, freqs, indexing="ij")
    cells = np.column_stack([A.ravel(), F.ravel()])
    rows, maps, lines, phase_rows = [], {}, [], []
    mirror_rows, mirror_sum, phase_spread, flips_all = [], [], [], 0
    for n in opts.n:
        for sign in (1, -1):
            tasks = [dict(kind="yaw_rate", n=int(n), h_sign=sign, cells=c.tolist(),
                          t_final=float(opts.t_final), fit_from_s=float(fit_from),
                          **_common(opts)) for c in chunked(cells, opts.chunk_size)]
            out = np.vstack(runner.run(tasks, desc=f"yaw-rate n={n} h*{sign:+d}"))
            rows.append(np.column_stack([np.full(len(cells), n), np.full(len(cells), sign),
                                         cells, out]))
            maps[(n, sign)] = out[:, 0].reshape(A.shape)
        plus, minus = maps[(n, 1)], maps[(n, -1)]
        ok = np.isfinite(plus)
        r_all = np.vstack(rows)
        mine = r_all[(r_all[:, 0] == n) & (r_all[:, 1] == 1)]
        steady = np.abs(mine[:, 5] - mine[:, 6])
        kmax, kmin = np.nanargmax(plus), np.nanargmin(plus)
        pos, neg = np.sum(plus[ok] > 0.05), np.sum(plus[ok] < -0.05)
        both = ok & np.isfinite(minus) & (np.abs(plus) > 0.05)
        flips = int(np.sum(np.sign(minus[both]) != np.sign(plus[both])))
        flips_all += flips
        dmax = float(np.nanmax(np.abs(minus - plus)))
        lines += [
            f"n = {n}: {cells.shape[0]} cells ({len(amps)} amplitudes {amps[0]:g}..{amps[-1]:g} "
            f"x {len(freqs)} frequencies {freqs[0]:g}..{freqs[-1]:g} Hz), {opts.t_final:g} s "
            f"from the fixed point (+{100 * opts.velocity_deviation:g} % velocity), rate = "
            f"slope of a line + 3 harmonics fitted to the unwrapped heading over t >= "
            f"{fit_from:g} s; diverged "
            f"{int(np.sum(~ok))}",
            f"  mean yaw rate (h): {np.nanmin(plus):+.2f} .. {np.nanmax(plus):+.2f} deg/s; "
            f"largest {plus.flat[kmax]:+.2f} deg/s at amplitude {A.flat[kmax]:g}, "
            f"{F.flat[kmax]:g} Hz; smallest {plus.flat[kmin]:+.2f} deg/s at amplitude "
            f"{A.flat[kmin]:g}, {F.flat[kmin]:g} Hz",
            f"  sign over the grid: {pos} cells > +0.05 deg/s (left), {neg} cells < -0.05 deg/s "
            f"(right), {int(ok.sum()) - pos - neg} in between",
            f"  h -> -h: largest |rate(-h) - rate(h)| {dmax:.3f} deg/s; the sign flips in "
            f"{flips} of {int(both.sum())} cells",
            f"  transient check: |rate over the 1st - the 2nd half of the window|: median "
            f"{np.nanmedian(steady):.3f}, max {np.nanmax(steady):.3f} deg/s",
        ]
        picks = [(A.flat[kmax], F.flat[kmax])]
        if plus.flat[kmin] < -0.05:
            picks.append((A.flat[kmin], F.flat[kmin]))
        # Mirror-image fixed point (the other chirality) at the same cells.
        mout = {}
        for kind in ("paper", "exact"):
            mtask = dict(kind="yaw_rate", n=int(n), h_sign=1, mirror=kind,
                         cells=[list(p) for p in picks], t_final=float(opts.t_final),
                         fit_from_s=float(fit_from), **_common(opts))
            mout[kind] = runner.run([mtask], desc=f"yaw-rate mirror n={n}")[0][:, 0]
        for i, (a, f) in enumerate(picks):
            k = int(np.flatnonzero((cells[:, 0] == a) & (cells[:, 1] == f))[0])
            mirror_rows.append([n, a, f, plus.flat[k], mout["exact"][i], mout["paper"][i]])
            mirror_sum.append(abs(mout["exact"][i] + plus.flat[k]))
            lines.append(f"  mirror-image fixed point at amplitude {a:g}, {f:g} Hz: "
                         f"{mout['exact'][i]:+.2f} deg/s with the mirrored input (-h), "
                         f"{mout['paper'][i]:+.2f} deg/s with the h of its own LQR (this "
                         f"fixed point {plus.flat[k]:+.2f})")
        # Phase check at the fastest cell of each sign, flown at the control rate.
        pcells = [[a, f, ph] for a, f in picks for ph in opts.phases_deg]
        ptask = dict(kind="yaw_phase", n=int(n), cells=pcells, t_final=float(opts.t_final),
                     fit_from_s=float(fit_from), **_common(opts))
        pout = runner.run([ptask], desc=f"yaw-rate phases n={n}")[0]
        for c, r in zip(pcells, pout):
            phase_rows.append([n, *c, *r])
        for a, f in picks:
            sel = [r[4] for r in phase_rows if r[0] == n and r[1] == a and r[2] == f]
            phase_spread.append(float(np.nanmax(sel) - np.nanmin(sel)))
            lines.append(f"  phase of the sine {', '.join(f'{p:g}' for p in opts.phases_deg)} "
                         f"deg at amplitude {a:g}, {f:g} Hz (100 Hz ZOH): "
                         f"{', '.join(f'{v:+.2f}' for v in sel)} deg/s")
    lines.append(
        f"sign rule (measured): h -> -h flips the sign of the mean rate in {flips_all} cells, "
        f"a phase shift of the sine changes it by at most {max(phase_spread):.2f} deg/s, the "
        f"mirror-image glide with the mirrored input reverses it (|rate + mirror rate| <= "
        f"{max(mirror_sum):.3f} deg/s): the direction of the drift is set by the chirality of "
        f"the fixed point and by the amplitude and frequency, not by the sign or phase of h "
        f"(the paper's h of the mirror point's own LQR, K_phi + K_psi, is not the mirror "
        f"image of h: mirrored, it is K_phi - K_psi, another input)")
    rows = np.vstack(rows)
    write_rows(os.path.join(opts.output, "yaw_rate.csv"), YAW_COLUMNS, rows)
    write_rows(os.path.join(opts.output, "yaw_rate_phase.csv"), PHASE_COLUMNS, phase_rows)
    write_rows(os.path.join(opts.output, "yaw_rate_mirror.csv"), MIRROR_COLUMNS, mirror_rows)
    figures.yaw_rate(os.path.join(opts.output, "yaw_rate.png"), amps, freqs, maps,
                     list(opts.n))
    return lines


# ---------------------------------------------------------------------------- heading study
def run_heading(opts, runner):

    goals = [float(g) for g in opts.goals_deg]
    if any(g == 0 or abs(g) > 180 for g in goals):
        raise ModelInputError("--goals-deg: goal changes must be non-zero and within "
                              "-180..180 deg")
    if not -180 <= opts.basin_goal_deg <= 180 or opts.basin_goal_deg == 0:
        raise ModelInputError("--basin-goal-deg must be non-zero and within -180..180 deg")
    if not opts.basin_t_final > 0:
        raise ModelInputError("--basin-t-final must be positive")
    phi, psi = frange(opts.phi_deg), frange(opts.psi_deg)
    laws = list(opts.laws)
    common = _common(opts)
    run_tasks = [dict(kind="heading_runs", n=int(n), law=law, goals_deg=goals,
                      t_final=float(opts.t_final), **common)
                 for n in opts.n for law in laws]
    run_out = runner.run(run_tasks, desc="heading: goal changes")
    rows, series, srows, lines = [], {}, [], []
    for task, out in zip(run_tasks, run_out):
        n, law = task["n"], task["law"]
        sink = sink_rate(n, opts.max_effort, opts.lqr_max_torque)
        for g in goals:
            s = out[out[:, 0] == g][:, 1:]
            rows.append([n, law, g, *run_metrics(s, g, sink)])
            series[(n, law, g)] = s
            srows += [[n, law, g, *r[:6]] for r in s[::10]]
    write_rows(os.path.join(opts.output, "heading.csv"), HEADING_COLUMNS, rows)
    write_rows(os.path.join(opts.output, "heading_series.csv"), SERIES_COLUMNS, srows)
    for n in opts.n:
        for law in laws:
            lines.append(f"n = {n}, law {law} ({opts.t_final:g} s at 100 Hz ZOH from the fixed "
                         f"point):")
            for r in rows:
                if r[0] != n or r[1] != law:
                    continue
                (g, t5, first, over, ferr, turned, lost, per, excess, peak, share,
                 div) = r[2:]
                lines.append(
                    f"  goal {g:+g} deg: " + ("diverged" if div else
                                              f"within 5 deg from {_s(t5)} (first at "
                                              f"{_s(first)}), overshoot {over:.1f} deg, final "
                                              f"error {ferr:+.1f} deg, turned {turned:+.1f} "
                                              f"deg, altitude lost {_m(lost)} = {_m(per, 3)}/deg"
                                              f" ({_m(excess, 3)}/deg beyond straight "
                                              f"gliding), peak |phi|,|psi| {peak:.1f} deg, "
                                              f"turn input on {100 * share:.0f} % of the time"))
    # Upright share over figure 4's grid while turning to the basin goal, and LQR alone.
    cells = np.array([[p, s] for p in phi for s in psi])
    low = below_limit(phi, psi).ravel()
    brows = []
    for n in opts.n:
        for law in ["lqr"] + laws:
            tasks = [dict(kind="heading_basin", n=int(n), law=law,
                          goal_deg=float(opts.basin_goal_deg), starts=c.tolist(),
                          t_final=float(opts.basin_t_final), **common)
                     for c in chunked(cells, max(1, opts.chunk_size // 4))]
            out = np.vstack(runner.run(tasks, desc=f"heading basin n={n} {law}"))
            goal = 0.0 if law == "lqr" else float(opts.basin_goal_deg)
            for c, r in zip(cells, out):
                brows.append([n, law, goal, *c, *r])
            up = out[:, 0] == 0
            txt = (f"n = {n}, {'LQR alone (holding)' if law == 'lqr' else law + ' to ' + format(goal, '+g') + ' deg'}: "
                   f"upright (no |phi|, |psi| >= {DIVERGENCE_ANGLE_DEG:g} deg in "
                   f"{opts.basin_t_final:g} s) {percent(up):.1f} % of the {len(phi)} x "
                   f"{len(psi)} grid, {percent(up[low]):.1f} % of the {int(low.sum())} starts "
                   f"below the limit")
            if law != "lqr":
                txt += (f"; upright and within 5 deg of the goal at the end "
                        f"{percent(out[:, 4] == 1):.1f} % ({percent((out[:, 4] == 1)[low]):.1f}"
                        f" % below the limit)")
            lines.append(txt)
    write_rows(os.path.join(opts.output, "heading_basin.csv"), BASIN_COLUMNS, brows)
    figures.heading(os.path.join(opts.output, "heading.png"), series, list(opts.n), laws,
                    goals, phi, psi, brows, float(opts.basin_goal_deg))
    return lines


def _s(v):
    return "-" if not np.isfinite(v) else f"{v:.2f} s"


def _m(v, digits=1):
    return "-" if not np.isfinite(v) else f"{v:.{digits}f} m"
