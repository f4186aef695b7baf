"""The paper's studies (figures 3 to 8): cells to run, data files, summaries.

Each ``run_<study>(opts, runner)`` takes the parsed options (see :mod:`.cli`), runs its cells
through the :class:`~.runner.SweepRunner`, writes ``<output>/<study>.csv`` (one row per
simulated initial condition and input) and the figure, and returns the summary lines. The
aggregations (minimum stabilising amplitude, stabilisable percentage, minimum passive
frequency) are plain functions of the rows, so the tests can check them.
"""
from __future__ import annotations

import os

import numpy as np

from ..model import (ChainModel, TravellingWaveGait, initial_state, lqr_controller, simulate,
                     torque_undulation_controller)
from ..model.linearization import linearize
from ..model.lqr import default_weights
from ..model.limits import DIVERGENCE_ANGLE_DEG
from ..model.simulate import passive_initial_state
from . import figures
from .cells import OUTCOME, TORQUE_CELL, grid_cells
from .tables import below_limit, chunked, frange, percent, write_rows

#: Columns of the data file of a sweep.
SWEEP_COLUMNS = ("n",) + TORQUE_CELL + OUTCOME


# ---------------------------------------------------------------------------- torque sweeps
def torque_sweep(opts, runner, n, cells, desc):
    """Run torque-undulation cells for one n; rows (k, len(SWEEP_COLUMNS))."""
    tasks = [{"kind": "torque", "n": int(n), "cells": chunk.tolist(), "t_final": opts.t_final,
              "velocity_deviation": opts.velocity_deviation,
              "max_effort": float(opts.max_effort),
              "lqr_max_torque": float(opts.lqr_max_torque)}
             for chunk in chunked(cells, opts.chunk_size)]
    outcome = np.vstack(runner.run(tasks, desc=desc))
    return np.column_stack([np.full(len(cells), float(n)), cells, outcome])


def min_stabilising_amplitude(rows, phi, psi, amplitudes, frequency_hz=None):
    """(len(phi), len(psi)) smallest amplitude with a non-diverged trajectory (NaN: none).

    ``rows`` is a dict of columns (read_rows) or an array in SWEEP_COLUMNS order.
    """
    cols = _columns(rows)
    sel = np.ones(cols["phi_i_deg"].size, bool)
    if frequency_hz is not None:
        sel &= np.isclose(cols["frequency_hz"], frequency_hz)
    out = np.full((len(phi), len(psi)), np.nan)
    for a in sorted(amplitudes, reverse=True):
        m = sel & np.isclose(cols["amplitude"], a) & (cols["diverged"] == 0)
        for p_, s_ in zip(cols["phi_i_deg"][m], cols["psi_i_deg"][m]):
            i, j = _index(phi, p_), _index(psi, s_)
            if i is not None and j is not None:
                out[i, j] = a
    return out


def _columns(rows, names=SWEEP_COLUMNS):
    """A dict of columns from read_rows' dict or from an array with ``names`` columns."""
    if isinstance(rows, dict):
        return rows
    rows = np.asarray(rows)
    return {name: rows[:, k] for k, name in enumerate(names)}


def _index(grid, value):
    k = np.flatnonzero(np.isclose(grid, value))
    return int(k[0]) if k.size else None


def lqr_border(amin, phi):
    """Per psi_i, the largest phi_i up to which LQR alone stabilises every phi_i (deg)."""
    lqr = amin == 0.0
    border = []
    for j in range(lqr.shape[1]):
        ok = np.flatnonzero(~lqr[:, j])
        border.append(phi[ok[0] - 1] if ok.size and ok[0] > 0 else (np.nan if ok.size
                                                                    else phi[-1]))
    return np.array(border)


def run_basin(opts, runner):
    phi, psi, amps = frange(opts.phi_deg), frange(opts.psi_deg), frange(opts.amplitudes)
    lines, maps, all_rows = [], {}, []
    for n in opts.n:
        cells = grid_cells(phi, psi, amps, [opts.frequency_hz])
        rows = torque_sweep(opts, runner, n, cells, f"basin n={n}")
        all_rows.append(rows)
        amin = min_stabilising_amplitude(rows, phi, psi, amps)
        maps[n] = amin
        border = lqr_border(amin, phi)
        low = below_limit(phi, psi)
        lines += [
            f"n = {n}: {cells.shape[0]} trajectories ({len(phi)} phi_i x {len(psi)} psi_i x "
            f"{len(amps)} amplitudes, {opts.frequency_hz:g} Hz; amplitude 1 = "
            f"{opts.max_effort:g} N m RMS joint torque; LQR Bryson torque "
            f"{opts.lqr_max_torque:g} N m)",
            f"  LQR alone stabilises {percent(amin == 0):.1f} % of the phi_i-psi_i grid; "
            f"with torque undulation (any amplitude) {percent(np.isfinite(amin)):.1f} %; "
            f"nothing stabilises {percent(~np.isfinite(amin)):.1f} %",
            f"  of the starts below the {DIVERGENCE_ANGLE_DEG:g} deg limit ({int(low.sum())} of "
            f"{low.size}; the others count as diverged at t = 0): LQR alone "
            f"{percent((amin == 0)[low]):.1f} %, with torque undulation "
            f"{percent(np.isfinite(amin)[low]):.1f} %",
            f"  LQR-alone border (largest phi_i stable for all smaller phi_i), over psi_i: "
            f"median {np.nanmedian(border):g} deg, range {np.nanmin(border):g}.."
            f"{np.nanmax(border):g} deg (paper, n = 3: about 40 deg)",
        ]
    write_rows(os.path.join(opts.output, "basin.csv"), SWEEP_COLUMNS, np.vstack(all_rows))
    figures.basin(os.path.join(opts.output, "basin.png"), phi, psi, maps, amps)
    return lines


def run_amplitude(opts, runner):
    psi, amps = frange(opts.psi_deg), frange(opts.amplitudes)
    phis = np.asarray(opts.phi_i_deg, dtype=float)
    lines, maps, all_rows = [], {}, []
    for n in opts.n:
        cells = grid_cells(phis, psi, amps, [opts.frequency_hz])
        rows = torque_sweep(opts, runner, n, cells, f"amplitude n={n}")
        all_rows.append(rows)
        div = rows[:, SWEEP_COLUMNS.index("diverged")].reshape(len(phis), len(psi), len(amps))
        maps[n] = div
        for i, p in enumerate(phis):
            stable = div[i] == 0                        # (psi, amplitude)
            switches = np.abs(np.diff(stable.astype(int), axis=1)).sum(axis=1)
            lines.append(f"n = {n}, phi_i = {p:g} deg: stable in {percent(stable):.1f} % of "
                         f"psi_i x amplitude; psi_i with a stabilising amplitude "
                         f"{int(stable.any(axis=1).sum())}/{len(psi)}; most stable/unstable "
                         f"switches along amplitude {int(switches.max())}")
    write_rows(os.path.join(opts.output, "amplitude.csv"), SWEEP_COLUMNS, np.vstack(all_rows))
    figures.amplitude(os.path.join(opts.output, "amplitude.png"), phis, psi, amps, maps)
    return lines


def run_frequency(opts, runner):
    phi, psi, amps = frange(opts.phi_deg), frange(opts.psi_deg), frange(opts.amplitudes)
    freqs = frange(opts.frequencies_hz)
    lines, pct, curves, all_rows = [], {}, {}, []
    for n in opts.n:
        cells = grid_cells(phi, psi, amps, freqs)
        rows = torque_sweep(opts, runner, n, cells, f"frequency n={n}")
        all_rows.append(rows)
        pct[n], curves[n], pct_low = [], {}, []
        low = below_limit(phi, psi)
        for f in freqs:
            amin = min_stabilising_amplitude(rows, phi, psi, amps, f)
            pct[n].append(percent(np.isfinite(amin)))
            pct_low.append(percent(np.isfinite(amin)[low]))
            curves[n][f] = amin
        best = freqs[int(np.argmax(pct[n]))]
        lines.append(f"n = {n}: stabilisable % of the grid by frequency: " + ", ".join(
            f"{f:g} Hz {p:.1f}" for f, p in zip(freqs, pct[n])) + f"; largest at {best:g} Hz")
        lines.append(f"  LQR alone (amplitude 0, frequency-independent): "
                     f"{percent(np.isclose(curves[n][freqs[0]], 0.0)):.1f} %")
        lines.append(f"  of the starts below the {DIVERGENCE_ANGLE_DEG:g} deg limit "
                     f"({int(low.sum())} of {low.size}): " + ", ".join(
                         f"{f:g} Hz {p:.1f}" for f, p in zip(freqs, pct_low))
                     + f"; LQR alone {percent(np.isclose(curves[n][freqs[0]], 0.0)[low]):.1f} %")
    lines.append("paper: n = 3 largest within 1.4-1.6 Hz, shrinking fast outside; n = 4 "
                 "growing from about 70 % to about 95 % with frequency")
    write_rows(os.path.join(opts.output, "frequency.csv"), SWEEP_COLUMNS, np.vstack(all_rows))
    figures.frequency(os.path.join(opts.output, "frequency.png"), freqs, pct)
    figures.frequency_curves(os.path.join(opts.output, "frequency_curves.png"), phi, psi,
                             curves, np.asarray(opts.curve_phi_i_deg, dtype=float))
    return lines


# ---------------------------------------------------------------------------- passive (fig 8)
PASSIVE_COLUMNS = ("n", "frequency_hz") + OUTCOME


def min_passive_frequency(rows, n, freqs):
    """Smallest frequency above which every frequency of the grid is stable for this n
    (NaN: the highest is not stable): the border of figure 8A's bulk region."""
    cols = _columns(rows, PASSIVE_COLUMNS)
    m = cols["n"] == n
    stable = {f: d == 0 for f, d in zip(cols["frequency_hz"][m], cols["diverged"][m])}
    best = np.nan
    for f in sorted(freqs, reverse=True):
        if not stable.get(float(f), stable.get(f, False)):
            break
        best = f
    return best


def run_passive(opts, runner):
    links = [int(v) for v in frange(opts.links)]
    freqs = frange(opts.frequencies_hz)
    tasks = [{"kind": "kinematic", "n": n, "frequencies_hz": chunk.tolist(),
              "t_final": opts.t_final, "forward": opts.forward,
              "link1_in_wave": bool(opts.link1_in_wave)}
             for n in links for chunk in chunked(freqs, opts.chunk_size)]
    results = runner.run(tasks, desc="passive")
    rows = []
    for task, res in zip(tasks, results):
        for f, r in zip(task["frequencies_hz"], res):
            rows.append([task["n"], f, *r])
    rows = np.array(rows)
    write_rows(os.path.join(opts.output, "passive.csv"), PASSIVE_COLUMNS, rows)
    lines = [f"{len(rows)} trajectories: n = {links[0]}..{links[-1]} x {len(freqs)} "
             f"frequencies {freqs[0]:g}..{freqs[-1]:g} Hz; forward = {opts.forward}, link 1 "
             f"in the wave: {bool(opts.link1_in_wave)}"]
    fmin = {n: min_passive_frequency(rows, n, freqs) for n in links}
    lines.append("minimum frequency of the stable bulk (all higher grid frequencies stable), "
                 "by n: " + ", ".join(f"{n}: {'-' if np.isnan(f) else f'{f:g} Hz'}"
                                      for n, f in fmin.items()))
    stable_any = {n: int(np.sum((rows[:, 0] == n) & (rows[:, 2] == 0))) for n in links}
    lines.append("stable frequencies per n: " + ", ".join(f"{n}: {k}"
                                                         for n, k in stable_any.items()))
    # Figure 8C-F: one run in detail.
    ex, _ = example_passive_run(opts.example_n, opts.example_frequency_hz, opts.forward,
                                bool(opts.link1_in_wave), opts.t_final)
    write_rows(os.path.join(opts.output, "passive_example.csv"), tuple(ex), np.column_stack(
        list(ex.values())))
    late = ex["t_s"] > ex["t_s"][-1] - 5.0
    lines.append(f"n = {opts.example_n}, {opts.example_frequency_hz:g} Hz run: peak roll "
                 f"{np.abs(ex['roll_deg']).max():.1f} deg, peak pitch "
                 f"{np.abs(ex['pitch_deg']).max():.1f} deg (paper ~25 and ~50); mean over the "
                 f"last 5 s: roll {ex['roll_deg'][late].mean():.1f}, pitch "
                 f"{ex['pitch_deg'][late].mean():.1f} deg; sinking speed min "
                 f"{ex['sinking_speed_m_s'].min():.1f} m/s (paper about -10)")
    figures.passive(os.path.join(opts.output, "passive.png"), links, freqs, rows, ex,
                    opts.example_n, opts.example_frequency_hz)
    return lines


def example_passive_run(n, frequency_hz, forward, link1_in_wave, t_final, params=None):
    """Figure 8C-F: the kinematic-undulation run from figure 8D's start; returns (dict of
    time-series columns, diverged)."""
    model = ChainModel(int(n), params)
    gait = TravellingWaveGait(model.n, frequency_hz, link1_in_wave=link1_in_wave)
    tr = simulate(model, passive_initial_state(model, gait, 8.0, 3.0, forward), t_final,
                  gait=gait)
    tel = [model.telemetry(x) for x in tr.x]
    rpy = np.array([t.roll_pitch_yaw_deg for t in tel])
    com = np.array([t.com_position for t in tel]) / model.params.total_length
    vcom = np.array([t.com_velocity for t in tel])
    return {
        "t_s": tr.t, "phi_deg": np.degrees(tr.x[:, 3]), "psi_deg": np.degrees(tr.x[:, 4]),
        "com_x_per_length": com[:, 0], "com_y_per_length": com[:, 1],
        "com_z_per_length": com[:, 2], "roll_deg": rpy[:, 0], "pitch_deg": rpy[:, 1],
        "yaw_deg": rpy[:, 2], "roll_rate_deg_s": np.gradient(rpy[:, 0], tr.t),
        "pitch_rate_deg_s": np.gradient(rpy[:, 1], tr.t),
        "forward_speed_m_s": np.hypot(vcom[:, 0], vcom[:, 1]), "sinking_speed_m_s": vcom[:, 2],
    }, tr.diverged


# ---------------------------------------------------------------------------- figure 3
def run_fixed_point(opts, runner):
    cols = ("n", "sweep_deg", "pattern", "link", "theta_deg", "angle_of_attack_deg",
            "v_x_m_s", "v_y_m_s", "v_z_m_s", "speed_m_s", "glide_angle_deg",
            "open_loop_max_real_1_s", "closed_loop_max_real_1_s", "closed_loop_fastest_1_s")
    rows, lines, shapes = [], [], {}
    for n in opts.n:
        model = ChainModel(n)
        fp = model.fixed_point()
        ctrl = lqr_controller(model, fp)
        A, _ = linearize(model, fp)
        ol = np.linalg.eigvals(A).real.max()
        cl = ctrl.closed_loop_poles.real.max()
        fastest = ctrl.closed_loop_poles.real.min()  # sets how stiff the closed loop is
        sweep, pattern = fp.family if fp.family else (np.nan, "")
        tel = model.telemetry(fp.state)
        v = fp.state[model.slices["velocity"]]
        vc = tel.com_velocity
        glide = np.degrees(np.arctan2(-vc[2], np.hypot(vc[0], vc[1])))
        theta = np.degrees(np.concatenate([[0.0], fp.state[model.slices["theta"]]]))
        for j in range(n):
            rows.append([n, sweep, pattern, j + 1, theta[j],
                         tel.angle_of_attack_deg[j], v[0], v[1], v[2], np.linalg.norm(v),
                         glide, ol, cl, fastest])
        shapes[n] = (tel.link_points, vc)
        lines.append(f"n = {n}: member sweep {sweep:g} deg, pattern {pattern}; angle "
                     f"of attack {', '.join(f'{a:.4f}' for a in tel.angle_of_attack_deg)} deg "
                     f"(paper 27.4 on every link); body velocity ({v[0]:.3f}, {v[1]:.3f}, "
                     f"{v[2]:.3f}) m/s, speed {np.linalg.norm(v):.3f} m/s, glide angle "
                     f"{glide:.2f} deg; open loop max Re {ol:.2f} 1/s, LQR closed loop max Re "
                     f"{cl:.2f} 1/s")
    lines.append("paper: v_y and v_z the same for n = 3 and n = 4")
    write_rows(os.path.join(opts.output, "fixed_point.csv"), cols, rows)
    figures.fixed_point(os.path.join(opts.output, "fixed_point.png"), shapes)
    return lines


def run_response(opts, runner):
    cols = ("n", "controller", "t_s", "phi_deg", "psi_deg", "chi_deg", "com_vx_m_s",
            "com_vy_m_s", "com_vz_m_s")
    rows, lines, series = [], [], {}
    for n in opts.n:
        model = ChainModel(n)
        for label, amp in (("lqr", 0.0), ("torque_undulation", opts.amplitude)):
            Q, R = default_weights(model, max_torque=opts.lqr_max_torque)
            ctrl = torque_undulation_controller(model, amplitude=amp,
                                                frequency_hz=opts.frequency_hz,
                                                max_effort=opts.max_effort, Q=Q, R=R)
            x0 = initial_state(model, ctrl.fixed_point, opts.phi_i_deg, opts.psi_i_deg,
                               opts.velocity_deviation)
            tr = simulate(model, x0, opts.t_final, controller=ctrl)
            eul = np.degrees(tr.x[:, 3:6])
            vc = np.array([model.telemetry(x).com_velocity for x in tr.x])
            series[(n, label)] = (tr.t, eul, vc)
            for k in range(tr.t.size):
                rows.append([n, label, tr.t[k], *eul[k], *vc[k]])
            late = tr.t > tr.t[-1] - 3.0
            dev = np.abs(tr.x[-1, model.reduced_indices] - ctrl.x_e[model.reduced_indices])
            lines.append(f"n = {n}, {label}{'' if amp == 0 else f' (amplitude {amp:g}, '}"
                         f"{'' if amp == 0 else f'{opts.frequency_hz:g} Hz)'}: "
                         f"{'diverged' if tr.diverged else 'no divergence'}; last 3 s: "
                         f"|phi| <= {np.abs(eul[late, 0]).max():.2f}, |psi| <= "
                         f"{np.abs(eul[late, 1]).max():.2f} deg; yaw change "
                         f"{eul[-1, 2] - eul[0, 2]:.1f} deg; final reduced-state deviation "
                         f"{dev.max():.2e}")
    lines.append("paper: LQR converges to the fixed point; with torque undulation the states "
                 "oscillate about it without diverging, and yaw drifts")
    write_rows(os.path.join(opts.output, "response.csv"), cols, rows)
    figures.response(os.path.join(opts.output, "response.png"), series, list(opts.n))
    return lines
