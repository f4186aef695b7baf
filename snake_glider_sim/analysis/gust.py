"""Gust rejection (issue 13, item 4; beyond the paper): the strongest 1-cosine gust survived.

``python -m snake_glider_sim.analysis gust``: for each controller

* ``lqr``: LQR about the fixed point (equation 5), n = 3;
* ``torque_undulation``: LQR + torque undulation (equation 6; ``--amplitude``,
  ``--frequency-hz``, default 0.5 and 1.4 Hz, figure 3's run), n = 3;
* ``heading_hold``: the heading controller of :mod:`snake_glider_sim.model.heading_controller` (the
  paper's switched torque undulation, law "undulation") with its goal at the initial heading,
  flown at the control rate (100 Hz zero-order hold, ``rk4_period`` with 10 RK4 steps of
  1 ms, the gust evaluated at the stage times), n = 3; ``heading_hold_yaw`` is the same with
  the law "yaw_feedback" (the LQR with a yaw term);
* ``kinematic``: kinematic undulation alone (equation 7), n = 20, ``--gait-frequency-hz``
  (default 1.6 Hz, figure 8C-F), from figure 8D's upright start
  (:func:`~snake_glider_sim.model.simulate.passive_initial_state`);

and for each gust direction (``lateral_left`` / ``lateral_right``: horizontal, perpendicular
to the initial horizontal CoM velocity, to its left / right seen from above; ``up``;
``down``) and gust length (the full 1-cosine length, m; duration = length / encounter speed,
:class:`~snake_glider_sim.model.wind.Gust`), the largest gust peak speed (m/s) that the
glider survives: |phi| and |psi| of link 1 stay below 80 deg over the horizon (default 15 s;
the gust starts at ``--gust-start-s``, default 2 s, after the start-up transient). The n = 3
controllers start at the fixed point with the velocity scaled by 1 + ``--velocity-deviation``
(figure 3's start, like the other studies).

How the limit is found (per controller, direction and length): round 0 flies no gust (the
baseline must survive) and a coarse, increasing grid of peaks (``--peaks-m-s``); the first
grid peak that diverges and the one below it bracket the limit; each further round flies
``--refine-points`` peaks evenly inside the bracket and keeps the first that diverges and the
one below it, until the bracket is narrower than ``--tolerance-m-s``. Every peak at or below
the reported ``survivable_peak_m_s`` that was flown survived, and ``first_failure_peak_m_s``
(at most the tolerance above it) diverged. Survival need not be monotone in the peak (a
stronger gust may happen to push the glider back upright): ``non_monotone`` flags a grid peak
above the first failure that survived. A case whose whole grid survives is ``censored`` (the
limit is above the last grid peak). All cases of a round are one sweep through the
:class:`~.runner.SweepRunner` (parallel, chunked, resumable: the rounds are determined by the
results before them, so a re-run finds every chunk in ``<output>/.cache``).

Controllers see the state with the body velocity relative to the air (``--feedback air``,
what an air-data sensor measures; the default of
:func:`~snake_glider_sim.model.batch.simulate_batch`) or the inertial one (``inertial``).
For the heading controllers that state also gives the heading they hold.

Outputs: ``gust.csv`` (one row per controller, direction and length: the limits),
``gust_runs.csv`` (every simulated trajectory), ``gust.png`` and ``gust_summary.txt``.

This module holds the options and the search; :mod:`.gust_cases` the cases (models, laws,
winds, the evaluation of a chunk of cells) and :mod:`.gust_report` the summary and figure.
"""
from __future__ import annotations

import math
import os

import numpy as np

from ..model import ModelInputError
from ..model.limits import FEEDBACKS
from ..model.wind import (DEFAULT_ENCOUNTER_SPEED_M_S, MAX_GUST_LENGTH_M, MAX_SPEED_M_S,
                          MIN_GUST_DURATION_S)
from .gust_cases import CONTROLLERS, DIRECTIONS
from .gust_report import figure, summary
from .tables import chunked, write_rows

#: Relative cost of one trajectory (sets the chunk size: chunk_size / cost per task).
COST = {"lqr": 1, "torque_undulation": 1, "heading_hold": 8, "heading_hold_yaw": 8,
        "kinematic": 16}

#: Paper-size defaults and the quick preset (merged into cli.DEFAULTS / cli.QUICK).
GUST_DEFAULTS = {
    "controllers": ["lqr", "torque_undulation", "heading_hold", "heading_hold_yaw", "kinematic"],
    "directions": ["lateral_left", "lateral_right", "up", "down"],
    "lengths_m": [5.0, 10.0, 20.0, 40.0],
    "peaks_m_s": [0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 100.0],
    "gust_start_s": 2.0, "encounter_speed_m_s": DEFAULT_ENCOUNTER_SPEED_M_S,
    "refine_points": 7, "tolerance_m_s": 0.05, "feedback": "air",
    "amplitude": 0.5, "frequency_hz": 1.4, "gait_frequency_hz": 1.6,
    "t_final": 15.0,
}
GUST_QUICK = {
    "controllers": ["lqr", "torque_undulation", "heading_hold", "kinematic"],
    "directions": ["lateral_left", "up"], "lengths_m": [10.0],
    "peaks_m_s": [0.5, 1.0, 2.0, 4.0, 8.0, 16.0], "refine_points": 3, "tolerance_m_s": 0.5,
    "t_final": 6.0,
}

#: Columns of gust.csv (one row per case).
LIMIT_COLUMNS = ("controller", "n", "direction", "length_m", "duration_s",
                 "survivable_peak_m_s", "first_failure_peak_m_s", "censored", "non_monotone",
                 "largest_surviving_peak_m_s", "baseline_peak_angle_deg",
                 "peak_angle_at_limit_deg", "failure_time_s", "trajectories",
                 "wind_acceleration_at_limit_m_s2", "impulse_at_limit_m")
#: Columns of gust_runs.csv (one row per trajectory).
RUN_COLUMNS = ("controller", "n", "direction", "length_m", "peak_m_s", "round", "diverged",
               "divergence_time_s", "peak_phi_deg", "peak_psi_deg")


def add_arguments(p):
    """The gust study's own options (cli.build_parser calls this for its sub-parser)."""
    d = GUST_DEFAULTS
    p.add_argument("--controllers", nargs="+", choices=tuple(CONTROLLERS),
                   help=f"controllers (default {' '.join(d['controllers'])})")
    p.add_argument("--directions", nargs="+", choices=DIRECTIONS,
                   help=f"gust directions (default {' '.join(d['directions'])})")
    p.add_argument("--lengths-m", type=float, nargs="+",
                   help=f"full 1-cosine gust lengths, m (default {d['lengths_m']})")
    p.add_argument("--peaks-m-s", type=float, nargs="+",
                   help=f"coarse grid of gust peak speeds, m/s, increasing (default "
                        f"{d['peaks_m_s']})")
    p.add_argument("--gust-start-s", type=float,
                   help=f"gust start, s (default {d['gust_start_s']:g})")
    p.add_argument("--encounter-speed-m-s", type=float,
                   help=f"speed that turns a gust length into its duration, m/s (default "
                        f"{d['encounter_speed_m_s']:g})")
    p.add_argument("--refine-points", type=int,
                   help=f"peaks flown inside the bracket per refinement round (default "
                        f"{d['refine_points']})")
    p.add_argument("--tolerance-m-s", type=float,
                   help=f"stop when the bracket is narrower than this, m/s (default "
                        f"{d['tolerance_m_s']:g})")
    p.add_argument("--feedback", choices=FEEDBACKS,
                   help="velocity the controllers feed back: relative to the air or "
                        "inertial (default air)")
    p.add_argument("--gait-frequency-hz", type=float,
                   help=f"kinematic undulation frequency, n = 20 (default "
                        f"{d['gait_frequency_hz']:g})")
    from ..model.lqr import BRYSON_MAX_TORQUE, DEFAULT_MAX_UNDULATION_EFFORT

    p.add_argument("--max-effort", type=float, default=DEFAULT_MAX_UNDULATION_EFFORT,
                   help="control effort (RMS joint torque, eq. A.3) of normalised amplitude 1, "
                        f"N m (default {DEFAULT_MAX_UNDULATION_EFFORT:g})")
    p.add_argument("--lqr-max-torque", type=float, default=BRYSON_MAX_TORQUE,
                   help=f"Bryson's-rule joint torque of the LQR weight R, N m (default "
                        f"{BRYSON_MAX_TORQUE:g})")


def check_options(opts):
    """Validate the gust options (ModelInputError with a one-line message)."""
    def positive(name, value, unit):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ModelInputError(f"--{name} must be a positive number ({unit}), got {value!r}")

    if not opts.controllers or not opts.directions:
        raise ModelInputError("--controllers and --directions need at least one entry")
    lengths = [float(v) for v in opts.lengths_m]
    if not lengths:
        raise ModelInputError("--lengths-m needs at least one gust length")
    positive("encounter-speed-m-s", opts.encounter_speed_m_s, "m/s")
    if opts.encounter_speed_m_s > MAX_SPEED_M_S:
        raise ModelInputError(f"--encounter-speed-m-s must be <= {MAX_SPEED_M_S:g} m/s")
    for L in lengths:
        positive("lengths-m", L, "m")
        if L > MAX_GUST_LENGTH_M or L / opts.encounter_speed_m_s < MIN_GUST_DURATION_S:
            raise ModelInputError(f"--lengths-m: {L:g} m is outside (0, {MAX_GUST_LENGTH_M:g}] "
                                  f"m or lasts less than {MIN_GUST_DURATION_S:g} s")
    if len(set(lengths)) != len(lengths):
        raise ModelInputError("--lengths-m: repeated gust length")
    peaks = [float(v) for v in opts.peaks_m_s]
    if not peaks or any(not (math.isfinite(p) and 0 < p <= MAX_SPEED_M_S) for p in peaks):
        raise ModelInputError(f"--peaks-m-s: need peak speeds in (0, {MAX_SPEED_M_S:g}] m/s, "
                              f"got {peaks}")
    if any(b <= a for a, b in zip(peaks, peaks[1:])):
        raise ModelInputError(f"--peaks-m-s must be strictly increasing, got {peaks}")
    if not (math.isfinite(opts.gust_start_s) and 0 <= opts.gust_start_s < opts.t_final):
        raise ModelInputError(f"--gust-start-s must be >= 0 and before --t-final "
                              f"({opts.t_final:g} s), got {opts.gust_start_s:g}")
    if isinstance(opts.refine_points, bool) or opts.refine_points < 1:
        raise ModelInputError(f"--refine-points must be >= 1, got {opts.refine_points}")
    positive("tolerance-m-s", opts.tolerance_m_s, "m/s")
    positive("gait-frequency-hz", opts.gait_frequency_hz, "Hz")
    if not (math.isfinite(opts.frequency_hz) and opts.frequency_hz >= 0):
        raise ModelInputError(f"--frequency-hz must be >= 0, got {opts.frequency_hz:g}")
    if not (math.isfinite(opts.amplitude) and opts.amplitude >= 0):
        raise ModelInputError(f"--amplitude must be >= 0, got {opts.amplitude:g}")
    if not (math.isfinite(opts.velocity_deviation) and abs(opts.velocity_deviation) < 1):
        raise ModelInputError(f"--velocity-deviation must be within (-1, 1), got "
                              f"{opts.velocity_deviation:g}")
    return lengths, peaks




# ---------------------------------------------------------------------------- the search
class _Case:
    """The limit search of one (controller, direction, length)."""

    def __init__(self, controller, direction, length, grid, encounter_speed_m_s):
        self.controller, self.direction, self.length = controller, direction, length
        self.duration = length / encounter_speed_m_s
        self.grid = grid
        self.flown = {}          # peak -> (round, outcome row)
        self.lo, self.hi = 0.0, None
        self.done = False

    def next_peaks(self, round_, refine_points, tol):
        if round_ == 0:
            return [0.0] + list(self.grid)
        if self.done:
            return []
        pts = np.linspace(self.lo, self.hi, refine_points + 2)[1:-1]
        return [float(p) for p in np.round(pts, 6) if self.lo < p < self.hi]

    def take(self, round_, peaks, outcomes, tol):
        for p, o in zip(peaks, outcomes):
            self.flown[p] = (round_, o)
        if round_ == 0 and self.flown[0.0][1][0]:
            self.done = True     # diverges without a gust
            self.lo = float("nan")
            return
        # First divergence above lo among the peaks just flown (all flown <= lo survived).
        for p in sorted(peaks):
            if p <= self.lo:
                continue
            if self.flown[p][1][0]:
                self.hi = p
                break
            self.lo = p
        if self.hi is None or self.hi - self.lo <= tol or not self.next_peaks(1, 1, tol):
            self.done = True

    def row(self):
        n = CONTROLLERS[self.controller]
        survived = [p for p, (_, o) in self.flown.items() if not o[0]]
        base = self.flown[0.0][1]
        non_monotone = self.hi is not None and any(p > self.hi for p in survived)
        at_lo = self.flown.get(self.lo)
        at_hi = self.flown.get(self.hi) if self.hi is not None else None
        return [self.controller, n, self.direction, self.length, self.duration,
                self.lo, np.nan if self.hi is None else self.hi,
                int(self.hi is None and np.isfinite(self.lo)), int(non_monotone),
                max(survived) if survived else np.nan, max(base[2], base[3]),
                np.nan if at_lo is None else max(at_lo[1][2], at_lo[1][3]),
                np.nan if at_hi is None else at_hi[1][1], len(self.flown),
                math.pi * self.lo / self.duration, 0.5 * self.lo * self.duration]


def run_gust(opts, runner):
    """The gust study: writes gust.csv, gust_runs.csv, gust.png; returns the summary lines."""

    lengths, peaks = check_options(opts)
    tol = float(opts.tolerance_m_s)
    common = {"t_final": float(opts.t_final), "gust_start_s": float(opts.gust_start_s),
              "encounter_speed_m_s": float(opts.encounter_speed_m_s),
              "feedback": opts.feedback, "amplitude": float(opts.amplitude),
              "frequency_hz": float(opts.frequency_hz),
              "gait_frequency_hz": float(opts.gait_frequency_hz),
              "velocity_deviation": float(opts.velocity_deviation),
              "max_effort": float(opts.max_effort),
              "lqr_max_torque": float(opts.lqr_max_torque)}
    controllers = list(dict.fromkeys(opts.controllers))
    directions = list(dict.fromkeys(opts.directions))
    cases = [_Case(c, d, L, peaks, opts.encounter_speed_m_s)
             for c in controllers for d in directions for L in lengths]
    runs, round_ = [], 0
    while True:
        asked = [(case, case.next_peaks(round_, opts.refine_points, tol)) for case in cases]
        asked = [(case, ps) for case, ps in asked if ps]
        if not asked:
            break
        tasks, owners = [], []
        for c in controllers:
            cells = [(case, p) for case, ps in asked if case.controller == c for p in ps]
            size = max(1, opts.chunk_size // COST[c])
            for chunk in chunked(cells, size):
                tasks.append({"kind": "gust", "controller": c, **common,
                              "cells": [[DIRECTIONS.index(case.direction), case.length, p]
                                        for case, p in chunk]})
                owners.append(chunk)
        results = runner.run(tasks, desc=f"gust round {round_}")
        got = {}
        for chunk, res in zip(owners, results):
            for (case, p), o in zip(chunk, res):
                got.setdefault(id(case), []).append((p, o))
                runs.append([case.controller, CONTROLLERS[case.controller], case.direction,
                             case.length, p, round_, *o])
        for case, _ in asked:
            pairs = got[id(case)]
            case.take(round_, [p for p, _ in pairs], [o for _, o in pairs], tol)
        round_ += 1
    rows = [case.row() for case in cases]
    out = opts.output
    write_rows(os.path.join(out, "gust.csv"), LIMIT_COLUMNS, rows)
    write_rows(os.path.join(out, "gust_runs.csv"), RUN_COLUMNS, runs)
    figure(os.path.join(out, "gust.png"), rows, controllers, directions, peaks[-1],
           opts.encounter_speed_m_s)
    return summary(rows, controllers, directions, lengths, opts, len(runs), round_)
