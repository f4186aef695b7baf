"""Beyond the paper (issue #21, in progress): Floquet stability maps of the undulating glide.

``floquet``: for each input -- the passive kinematic gait (equation 7) over n x f (figure
8A's axes) and LQR + torque undulation (equations 5, 6) over amplitude x f for n = 3, 4
(figures 5-7's axes) -- the periodic orbit of the reduced state by Newton shooting from the
state the glide settles to (10 s from the studies' start: figure 8D's upright start, or the
fixed point with 2 % more velocity), its Floquet multipliers (model/periodic_orbit.py,
model/floquet.py), and the glide along it. Along each task's cells (frequency descending for
the gait, amplitude ascending for torque undulation) a cell whose settling run diverges or
whose settled state is far from periodic (residual above START_RESIDUAL: Newton is not
tried from there) or whose Newton fails is shot again from the previous cell's orbit
(continuation), so unstable orbits are found too where they continue from stable ones.

Writes ``floquet.csv`` (one row per cell, FLOQUET_COLUMNS), ``floquet.png`` (max |mu| maps,
the |mu| = 1 contour) and ``floquet_summary.txt``. Tasks run through the studies'
:class:`~.runner.SweepRunner` (local pool, Dask, resume); a cell is
:func:`.floquet_cases.evaluate_floquet`.
"""
from __future__ import annotations

import os

import numpy as np

from ..model.lqr import BRYSON_MAX_TORQUE, DEFAULT_MAX_UNDULATION_EFFORT
from . import figures
from .floquet_cases import OUTCOME, STATUS
from .tables import chunked, frange, write_rows

#: Columns of floquet.csv: input kind (0 gait, 1 torque undulation), n, amplitude
#: (normalised; the gait's A = pi/2 is written as 0), frequency, then OUTCOME.
FLOQUET_COLUMNS = ("input", "n", "amplitude", "frequency_hz") + OUTCOME

FLOQUET_DEFAULTS = {"links": (3, 20, 1), "frequencies_hz": (0.8, 2.5, 0.1), "n": [3, 4],
                    "amplitudes": (0.0, 1.0, 0.1), "torque_frequencies_hz": (1.0, 2.2, 0.2)}
FLOQUET_QUICK = {"links": (3, 3, 1), "frequencies_hz": (2.0, 2.4, 0.4), "n": [3],
                 "amplitudes": (0.0, 0.5, 0.5), "torque_frequencies_hz": (1.4, 1.4, 0.2)}


def add_arguments(p):
    """The study's own options (cli.build_parser)."""
    d = FLOQUET_DEFAULTS
    p.add_argument("--torque-frequencies-hz", type=float, nargs=3,
                   metavar=("START", "STOP", "STEP"),
                   help="torque-undulation frequency grid, inclusive (default "
                        f"{' '.join(map(str, d['torque_frequencies_hz']))})")
    p.add_argument("--max-effort", type=float, default=DEFAULT_MAX_UNDULATION_EFFORT,
                   help="RMS joint torque of normalised amplitude 1, N m (default "
                        f"{DEFAULT_MAX_UNDULATION_EFFORT:g})")
    p.add_argument("--lqr-max-torque", type=float, default=BRYSON_MAX_TORQUE,
                   help=f"Bryson torque of the LQR, N m (default {BRYSON_MAX_TORQUE:g})")


def _tasks(opts):
    links = [int(v) for v in frange(opts.links)]
    freqs = sorted(frange(opts.frequencies_hz).tolist(), reverse=True)
    gait = [{"kind": "floquet_gait", "n": n, "frequencies_hz": chunk}
            for n in links for chunk in chunked(freqs, opts.chunk_size)]
    amps = frange(opts.amplitudes).tolist()
    torque = [{"kind": "floquet_torque", "n": int(n), "frequency_hz": float(f),
               "amplitudes": chunk, "max_effort": float(opts.max_effort),
               "lqr_max_torque": float(opts.lqr_max_torque)}
              for n in opts.n for f in frange(opts.torque_frequencies_hz)
              for chunk in chunked(amps, opts.chunk_size)]
    return gait, torque


def run_floquet(opts, runner):
    """The study (module docstring); returns the summary lines."""
    gait_tasks, torque_tasks = _tasks(opts)
    results = runner.run(gait_tasks + torque_tasks, desc="floquet")
    rows = []
    for task, res in zip(gait_tasks + torque_tasks, results):
        if task["kind"] == "floquet_gait":
            for f, r in zip(task["frequencies_hz"], res):
                rows.append([0, task["n"], 0.0, f, *r])
        else:
            for a, r in zip(task["amplitudes"], res):
                rows.append([1, task["n"], a, task["frequency_hz"], *r])
    rows = np.array(rows, dtype=float)
    write_rows(os.path.join(opts.output, "floquet.csv"), FLOQUET_COLUMNS, rows)
    cols = {name: rows[:, k] for k, name in enumerate(FLOQUET_COLUMNS)}
    lines = _summary(cols)
    _figure(os.path.join(opts.output, "floquet.png"), cols)
    return lines


def _summary(c):
    lines = []
    ok = c["status"] == 0
    for kind, label in ((0, "passive gait"), (1, "torque undulation")):
        m = c["input"] == kind
        if not m.any():
            continue
        stable = m & ok & (c["max_abs_mu"] < 1.0)
        lines.append(f"{label}: {int(m.sum())} cells; orbit found in {int((m & ok).sum())} "
                     f"({int((m & ok & (c['start'] == 1)).sum())} by continuation), no start "
                     f"in {int((m & (c['status'] == 1)).sum())}, not settled in "
                     f"{int((m & (c['status'] == 3)).sum())}, Newton failed in "
                     f"{int((m & (c['status'] == 2)).sum())}; |mu| < 1 in {int(stable.sum())}")
        if (m & ok).any():
            lines.append(f"  largest residual {np.nanmax(c['residual'][m & ok]):.1e}, two-period "
                         f"residual {np.nanmax(c['two_period_residual'][m & ok]):.1e}, "
                         f"|mu_yaw - 1| {np.nanmax(c['yaw_multiplier_error'][m & ok]):.1e}, "
                         f"FD step error of max |mu| "
                         f"{np.nanmax(c['step_error'][m & ok]):.1e}")
        agree = m & ok & ((c["max_abs_mu"] < 1.0) == (c["settle_diverged"] == 0))
        lines.append(f"  stable orbit <=> the start's 10 s settling run did not diverge: "
                     f"{int(agree.sum())} of {int((m & ok).sum())} cells")
        for n in np.unique(c["n"][m]):
            k = m & (c["n"] == n)
            cells = ", ".join(_cell_text(c, i) for i in np.flatnonzero(k))
            lines.append(f"  n = {int(n)}: {cells}")
        if stable.any():
            best = np.flatnonzero(stable)[np.nanargmin(c["glide_angle_deg"][stable])]
            amp = "" if kind == 0 else f"amplitude {c['amplitude'][best]:g}, "
            lines.append(f"  shallowest stable glide: n = {int(c['n'][best])}, {amp}"
                         f"{c['frequency_hz'][best]:g} Hz: {c['glide_angle_deg'][best]:.2f} deg")
    return lines


def _cell_text(c, i):
    what = f"{c['frequency_hz'][i]:g} Hz" if c["input"][i] == 0 else \
        f"A {c['amplitude'][i]:g} {c['frequency_hz'][i]:g} Hz"
    if c["status"][i] != 0:
        return f"{what} {STATUS[int(c['status'][i])]}"
    return (f"{what} |mu| {c['max_abs_mu'][i]:.4f} (glide {c['glide_angle_deg'][i]:.1f} deg, "
            f"drift {c['heading_drift_deg_s'][i]:+.2f} deg/s)")


def _figure(path, c):
    plt = figures.pyplot()
    panels = [(0, None, "passive gait: n x f")] + [
        (1, n, f"torque undulation n = {int(n)}: A x f")
        for n in np.unique(c["n"][c["input"] == 1])]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), 4.2), squeeze=False)
    fig.subplots_adjust(wspace=0.45)
    for ax, (kind, n, title) in zip(axes[0], panels):
        m = (c["input"] == kind) & ((c["n"] == n) if n is not None else True)
        ykey = "n" if kind == 0 else "amplitude"
        xs, ys = np.unique(c["frequency_hz"][m]), np.unique(c[ykey][m])
        grid = np.full((ys.size, xs.size), np.nan)
        for i in np.flatnonzero(m):
            grid[np.searchsorted(ys, c[ykey][i]), np.searchsorted(xs, c["frequency_hz"][i])] = \
                c["max_abs_mu"][i]
        cmap = plt.get_cmap("coolwarm").with_extremes(bad="black")
        im = ax.pcolormesh(figures._edges(xs), figures._edges(ys), grid, cmap=cmap, vmin=0.0,
                           vmax=2.0, shading="flat")
        if xs.size > 1 and ys.size > 1 and np.isfinite(grid).any():
            ax.contour(xs, ys, np.nan_to_num(grid, nan=2.0), levels=[1.0], colors="k")
        ax.set_xlabel("undulation frequency (Hz)")
        ax.set_ylabel("number of links n" if kind == 0 else "normalised amplitude")
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, label="max |mu| (black: no orbit)")
    fig.suptitle("Floquet multipliers of the periodic orbits (|mu| = 1 contour)")
    figures.save(fig, path)
