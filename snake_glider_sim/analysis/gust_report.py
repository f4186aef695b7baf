"""The gust study's report (:mod:`.gust`): the summary table and what it says, and the figure
(survivable peak against gust length, one panel per direction)."""
from __future__ import annotations

import numpy as np

from ..model.limits import DIVERGENCE_ANGLE_DEG
from .gust_cases import CONTROLLERS


def _fmt_limit(row):
    lo, censored = row[5], row[7]
    if not np.isfinite(lo):
        return "  none"
    return (f">{lo:5.3g}" if censored else f"{lo:6.3g}") + ("*" if row[8] else " ")


def summary(rows, controllers, directions, lengths, opts, n_runs, n_rounds):
    """Summary lines: the table (survivable peak, m/s) and what it says."""
    by = {(r[0], r[2], r[3]): r for r in rows}
    lines = [f"largest 1-cosine gust peak (m/s) survived without |phi| or |psi| reaching "
             f"{DIVERGENCE_ANGLE_DEG:g} deg in {opts.t_final:g} s; gust from "
             f"{opts.gust_start_s:g} s, duration = length / {opts.encounter_speed_m_s:g} m/s; "
             f"resolution {opts.tolerance_m_s:g} m/s; feedback {opts.feedback}; "
             f"{n_runs} trajectories in {n_rounds} rounds",
             "(> : every grid peak survived; * : a stronger grid gust than the first failure "
             "survived, survival not monotone in the peak)"]
    head = f"{'controller':<18} {'n':>3} {'direction':<14}" + "".join(
        f" {f'{L:g} m':>8}" for L in lengths)
    lines += [head, "-" * len(head)]
    for c in controllers:
        for d in directions:
            lines.append(f"{c:<18} {CONTROLLERS[c]:>3} {d:<14}" + "".join(
                f" {_fmt_limit(by[(c, d, L)]):>8}" for L in lengths))
    # What the table says, computed from it.
    lim = {k: (r[5] if np.isfinite(r[5]) else 0.0) for k, r in by.items()}
    for d in directions:
        mean = {c: float(np.mean([lim[(c, d, L)] for L in lengths])) for c in controllers}
        best = max(mean, key=mean.get)
        lines.append(f"{d}: best {best} (mean limit over the lengths {mean[best]:.3g} m/s); "
                     + ", ".join(f"{c} {m:.3g}" for c, m in mean.items()))
    if len(lengths) > 1:
        for c in controllers:
            trend = []
            for d in directions:
                v = [lim[(c, d, L)] for L in lengths]
                trend.append(f"{d} {v[0]:.3g} -> {v[-1]:.3g}")
            lines.append(f"{c}: limit from {lengths[0]:g} m to {lengths[-1]:g} m: "
                         + ", ".join(trend))
    # A steady wind changes nothing relative to the air (the wind invariant): in the frame of
    # the air a gust acts as a uniform extra body force -dw/dt (apparent gravity g - dw/dt),
    # largest pi * peak / T; a gust short against the closed loop acts by its impulse,
    # the integral of w, peak * T / 2.
    for c in controllers:
        acc = [np.mean([by[(c, d, L)][14] for d in directions]) for L in lengths]
        imp = [np.mean([by[(c, d, L)][15] for d in directions]) for L in lengths]
        lines.append(f"{c}: at the limit, mean over the directions by length: largest wind "
                     "acceleration pi peak / T " + ", ".join(
                         f"{L:g} m {a:.3g}" for L, a in zip(lengths, acc)) + " m/s^2; "
                     "impulse peak T / 2 " + ", ".join(
                         f"{L:g} m {i:.3g}" for L, i in zip(lengths, imp)) + " m")
    base = {c: max(by[(c, d, L)][10] for d in directions for L in lengths)
            for c in controllers}
    lines.append("largest |phi|/|psi| without a gust (deg): " + ", ".join(
        f"{c} {b:.1f}" for c, b in base.items()))
    return lines


def figure(path, rows, controllers, directions, grid_max, encounter):
    """Survivable peak against gust length, one panel per direction, one line per
    controller (open triangle: censored, the limit is above the grid; black star: survival
    not monotone in the peak)."""
    from .figures import pyplot, save

    plt = pyplot()
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    fig, axes = plt.subplots(1, len(directions), figsize=(4.3 * len(directions), 4.0),
                             squeeze=False, sharey=True)
    limits = [r[5] for r in rows if np.isfinite(r[5]) and r[5] > 0]
    ymin, ymax = (min(limits), max(limits)) if limits else (1.0, grid_max)
    for ax, d in zip(axes[0], directions):
        for k, c in enumerate(controllers):
            sel = sorted((r for r in rows if r[0] == c and r[2] == d), key=lambda r: r[3])
            L = np.array([r[3] for r in sel])
            lo = np.array([r[5] for r in sel], dtype=float)
            hi = np.array([r[6] for r in sel], dtype=float)
            cens = np.array([bool(r[7]) for r in sel])
            line, = ax.plot(L, lo, "o-", color=f"C{k}", label=f"{c} (n = {CONTROLLERS[c]})")
            ok = np.isfinite(hi)
            ax.vlines(L[ok], lo[ok], hi[ok], color=line.get_color(), lw=3, alpha=0.5)
            if cens.any():
                ax.plot(L[cens], lo[cens], "^", mfc="white", color=line.get_color(), ms=9)
            nonmono = np.array([bool(r[8]) for r in sel])
            if nonmono.any():
                ax.plot(L[nonmono], lo[nonmono], "*", color="k", ms=5, zorder=5)
        ax.set_xscale("log")
        ax.set_yscale("log")
        lengths = sorted({r[3] for r in rows})
        ax.set_xticks(lengths)
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_yticks([t for t in (0.5, 1, 2, 5, 10, 20, 50, 100)
                       if ymin / 1.5 <= t <= ymax * 1.5])
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(f"gust length (m); duration = length / {encounter:g} m/s")
        ax.set_title(d.replace("_", " "))
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("largest survived peak (m/s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"Gust rejection: largest 1-cosine gust survived (80 deg criterion; bar: up "
                 f"to the first failure; black star: a stronger grid gust survived; open "
                 f"triangle: all peaks up to {grid_max:g} m/s survived)", fontsize=10)
    save(fig, path)
