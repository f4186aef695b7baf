"""Figures of the studies, laid out like the paper's (matplotlib, written as PNG)."""
from __future__ import annotations

import numpy as np

GREEN, ORANGE = "#4daf4a", "#ff7f00"


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path):
    # Fixed metadata so the same data give the same file.
    fig.savefig(path, dpi=110, bbox_inches="tight", metadata={"Software": None})
    pyplot().close(fig)


def _edges(v):
    v = np.asarray(v, dtype=float)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[:-1] + v[1:]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def basin(path, phi, psi, maps, amplitudes):
    """Figure 4: colour = minimum normalised amplitude, black = nothing stabilises, dashed =
    border of the LQR-alone region."""
    plt = pyplot()
    from matplotlib import colors

    fig, axes = plt.subplots(1, len(maps), figsize=(5.2 * len(maps), 4.4), squeeze=False)
    cmap = plt.get_cmap("viridis").with_extremes(bad="black")
    norm = colors.Normalize(0.0, max(float(np.max(amplitudes)), 1e-9))
    for ax, (n, amin) in zip(axes[0], maps.items()):
        im = ax.pcolormesh(_edges(phi), _edges(psi), np.ma.masked_invalid(amin).T, cmap=cmap,
                           norm=norm, shading="flat")
        if np.any(amin == 0) and np.any(amin != 0):
            ax.contour(phi, psi, (amin == 0).T.astype(float), levels=[0.5], colors="white",
                       linestyles="dashed", linewidths=1.5)
        ax.set_title(f"n = {n}")
        ax.set_xlabel("phi_i (deg)")
        ax.set_ylabel("psi_i (deg)")
        fig.colorbar(im, ax=ax, label="min. normalised amplitude")
    fig.suptitle("Basin of stability (figure 4): dashed = LQR alone, black = none found")
    save(fig, path)


def amplitude(path, phis, psi, amps, maps):
    """Figure 5: stable (green) / diverged (orange) over psi_i x amplitude, per phi_i."""
    plt = pyplot()
    from matplotlib.colors import ListedColormap

    ns = list(maps)
    fig, axes = plt.subplots(len(ns), len(phis), figsize=(3.2 * len(phis), 3.0 * len(ns)),
                             squeeze=False, sharex=True, sharey=True)
    cmap = ListedColormap([GREEN, ORANGE])
    for r, n in enumerate(ns):
        for c, p in enumerate(phis):
            ax = axes[r, c]
            ax.pcolormesh(_edges(psi), _edges(amps), maps[n][c].T, cmap=cmap, vmin=0, vmax=1,
                          shading="flat")
            ax.set_title(f"n = {n}, phi_i = {p:g} deg", fontsize=9)
            if r == len(ns) - 1:
                ax.set_xlabel("psi_i (deg)")
            if c == 0:
                ax.set_ylabel("normalised amplitude")
    fig.suptitle("Figure 5: green converged, orange diverged")
    save(fig, path)


def frequency(path, freqs, pct):
    """Figure 6: stabilisable percentage of the grid against frequency."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    for n, p in pct.items():
        ax.plot(freqs, p, "o-", label=f"n = {n}")
    ax.set_xlabel("undulation frequency (Hz)")
    ax.set_ylabel("stabilisable part of the phi_i-psi_i grid (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Figure 6: basin size against frequency")
    save(fig, path)


def frequency_curves(path, phi, psi, curves, curve_phis):
    """Figure 7: minimum amplitude against psi_i, one curve per phi_i, one panel per
    frequency (rows: n). Gaps: no stabilising amplitude."""
    plt = pyplot()
    ns = list(curves)
    freqs = list(curves[ns[0]])
    fig, axes = plt.subplots(len(ns), len(freqs), figsize=(2.6 * len(freqs), 2.6 * len(ns)),
                             squeeze=False, sharex=True, sharey=True)
    for r, n in enumerate(ns):
        for c, f in enumerate(freqs):
            ax = axes[r, c]
            for p in curve_phis:
                k = np.flatnonzero(np.isclose(phi, p))
                if k.size:
                    ax.plot(psi, curves[n][f][k[0]], ".-", label=f"phi_i = {p:g}")
            ax.set_title(f"n = {n}, {f:g} Hz", fontsize=9)
            if r == len(ns) - 1:
                ax.set_xlabel("psi_i (deg)")
            if c == 0:
                ax.set_ylabel("min. amplitude")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Figure 7: minimum stabilising amplitude")
    save(fig, path)


def passive(path, links, freqs, rows, ex, n_ex, f_ex):
    """Figure 8A (n x frequency map) and 8C-F (one run)."""
    plt = pyplot()
    from matplotlib.colors import ListedColormap

    fig = plt.figure(figsize=(13, 8))
    grid = np.full((len(links), len(freqs)), np.nan)
    for r in rows:
        i = links.index(int(r[0]))
        j = int(np.flatnonzero(np.isclose(freqs, r[1]))[0])
        grid[i, j] = r[2]
    ax = fig.add_subplot(2, 3, 1)
    ax.pcolormesh(_edges(freqs), _edges(links), grid, cmap=ListedColormap([GREEN, ORANGE]),
                  vmin=0, vmax=1, shading="flat")
    ax.set_xlabel("undulation frequency (Hz)")
    ax.set_ylabel("number of links n")
    ax.set_title("(A) green passively stable, orange diverged", fontsize=9)
    ax = fig.add_subplot(2, 3, 2, projection="3d")
    ax.plot(ex["com_x_per_length"], ex["com_y_per_length"], ex["com_z_per_length"])
    ax.set_xlabel("x / L")
    ax.set_ylabel("y / L")
    ax.set_zlabel("z / L")
    ax.set_title(f"(C) CoM path, n = {n_ex}, {f_ex:g} Hz", fontsize=9)
    t = ex["t_s"]
    panels = [
        (4, (("roll_deg", "roll"), ("pitch_deg", "pitch"), ("yaw_deg", "yaw")), "deg",
         "(D) roll, pitch, yaw"),
        (5, (("roll_rate_deg_s", "roll rate"), ("pitch_rate_deg_s", "pitch rate")), "deg/s",
         "(E) rates"),
        (6, (("forward_speed_m_s", "forward"), ("sinking_speed_m_s", "sinking")), "m/s",
         "(F) CoM speeds"),
    ]
    for slot, curves, unit, title in panels:
        ax = fig.add_subplot(2, 3, slot)
        for key, label in curves:
            ax.plot(t, ex[key], label=label)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(unit)
        ax.legend(fontsize=8)
        ax.set_title(title, fontsize=9)
    fig.suptitle("Figure 8: kinematic undulation alone")
    save(fig, path)


def fixed_point(path, shapes):
    """Figure 3A/B: shape (top view of the chain plane) and in-plane CoM velocity."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(shapes), figsize=(4.5 * len(shapes), 4.2), squeeze=False)
    for ax, (n, (pts, v)) in zip(axes[0], shapes.items()):
        com = ((pts[:-1] + pts[1:]) / 2).mean(axis=0)  # equal links: mean of the centres
        ax.plot(pts[:, 0], pts[:, 1], "o-", lw=3)
        ax.plot(pts[0, 0], pts[0, 1], "k^", ms=9, label="head")
        ax.quiver(com[0], com[1], v[0], v[1], angles="xy", scale_units="xy",
                  scale=np.hypot(v[0], v[1]) / 0.25, color="C3", label="in-plane velocity")
        ax.set_aspect("equal")
        ax.set_title(f"n = {n}")
        ax.set_xlabel("X (m)")
        ax.set_ylabel("Y (m)")
        ax.legend(fontsize=8, loc="best")
    fig.suptitle("Figure 3A/B: fixed-point shapes (gravity out of the page)")
    save(fig, path)


def response(path, series, ns):
    """Figure 3C-F: Euler angles and CoM velocities, LQR solid, torque undulation dashed."""
    plt = pyplot()
    fig, axes = plt.subplots(2, len(ns), figsize=(5.5 * len(ns), 7), squeeze=False,
                             sharex=True)
    for c, n in enumerate(ns):
        for label, ls in (("lqr", "-"), ("torque_undulation", "--")):
            t, eul, vc = series[(n, label)]
            for k, name in enumerate(("phi", "psi", "chi")):
                axes[0, c].plot(t, eul[:, k], ls, color=f"C{k}",
                                label=name if ls == "-" else None)
            for k, name in enumerate(("v_X", "v_Y", "v_Z")):
                axes[1, c].plot(t, vc[:, k], ls, color=f"C{k}",
                                label=name if ls == "-" else None)
        axes[0, c].set_title(f"n = {n}: orientation (deg)")
        axes[1, c].set_title(f"n = {n}: CoM velocity (m/s)")
        axes[1, c].set_xlabel("t (s)")
        axes[0, c].legend(fontsize=8)
        axes[1, c].legend(fontsize=8)
    fig.suptitle("Figure 3C-F: LQR (solid) and LQR + torque undulation (dashed)")
    save(fig, path)


def yaw_rate(path, amps, freqs, maps, ns):
    """Mean yaw rate of torque undulation over amplitude x frequency, per n: h (left) and
    -h minus h (right); black contour = zero rate, grey = diverged."""
    plt = pyplot()
    from matplotlib import colors

    fig, axes = plt.subplots(len(ns), 2, figsize=(11, 4.2 * len(ns)), squeeze=False)
    for r, n in enumerate(ns):
        plus, minus = maps[(n, 1)], maps[(n, -1)]
        lim = max(float(np.nanmax(np.abs(plus))), 1e-6)
        cmap = plt.get_cmap("RdBu_r").with_extremes(bad="0.6")
        ax = axes[r, 0]
        im = ax.pcolormesh(_edges(freqs), _edges(amps), np.ma.masked_invalid(plus),
                           cmap=cmap, norm=colors.TwoSlopeNorm(0.0, -lim, lim), shading="flat")
        if plus.shape[0] > 1 and plus.shape[1] > 1 and np.nanmin(plus) < 0 < np.nanmax(plus):
            ax.contour(freqs, amps, np.nan_to_num(plus), levels=[0.0], colors="k",
                       linewidths=1.2)
        fig.colorbar(im, ax=ax, label="mean yaw rate (deg/s), + = left (CCW from above)")
        ax.set_title(f"n = {n}: mean yaw rate, LQR + torque undulation (h)")
        ax.set_xlabel("undulation frequency (Hz)")
        ax.set_ylabel("normalised amplitude")
        ax = axes[r, 1]
        diff = minus - plus
        dl = max(float(np.nanmax(np.abs(diff))), 1e-3)
        im = ax.pcolormesh(_edges(freqs), _edges(amps), np.ma.masked_invalid(diff),
                           cmap=cmap, norm=colors.TwoSlopeNorm(0.0, -dl, dl), shading="flat")
        fig.colorbar(im, ax=ax, label="rate(-h) - rate(h) (deg/s)")
        ax.set_title(f"n = {n}: h -> -h changes the mean rate by at most {dl:.2g} deg/s",
                     fontsize=9)
        ax.set_xlabel("undulation frequency (Hz)")
    fig.suptitle("Yaw drift of torque undulation from the fixed point (heading = direction of "
                 "the horizontal CoM velocity)")
    save(fig, path)


def heading(path, series, ns, laws, goals, phi, psi, brows, basin_goal):
    """Heading control: turned angle and tilt against time for each goal (per n and law),
    and the upright / reached map over figure 4's grid for the basin goal."""
    plt = pyplot()
    from matplotlib.colors import ListedColormap

    fig, axes = plt.subplots(len(ns), 2 + len(laws), figsize=(4.6 * (2 + len(laws)),
                                                              4.4 * len(ns)), squeeze=False)
    fig.subplots_adjust(hspace=0.55, wspace=0.3)
    styles = {"undulation": "-", "yaw_feedback": "--", "undulation_naive": ":"}
    for r, n in enumerate(ns):
        for law in laws:
            for k, g in enumerate(goals):
                s = series[(n, law, g)]
                axes[r, 0].plot(s[:, 0], s[:, 1], styles.get(law, ":"), color=f"C{k}",
                                label=f"{law}, {g:+g} deg")
                axes[r, 1].plot(s[:, 0], np.maximum(np.abs(s[:, 3]), np.abs(s[:, 4])),
                                styles.get(law, ":"), color=f"C{k}", lw=0.8)
        for g in goals:
            axes[r, 0].axhspan(g - 5, g + 5, color="0.85", zorder=0)
        axes[r, 0].set_title(f"n = {n}: heading turned (deg); solid undulation,\ndashed yaw "
                             "feedback, dotted naive undulation; grey: goal +- 5 deg",
                             fontsize=8)
        axes[r, 0].set_xlabel("t (s)")
        axes[r, 0].set_ylabel("deg")

        axes[r, 1].set_title(f"n = {n}: max(|phi|, |psi|) (deg)", fontsize=9)
        axes[r, 1].set_xlabel("t (s)")
        axes[r, 1].set_ylabel("deg")
        for c, law in enumerate(laws):
            grid = np.full((len(phi), len(psi)), np.nan)
            for row in brows:
                if row[0] == n and row[1] == law:
                    i = int(np.flatnonzero(np.isclose(phi, row[3]))[0])
                    j = int(np.flatnonzero(np.isclose(psi, row[4]))[0])
                    # 0 diverged, 1 upright but not within 5 deg, 2 upright and within 5 deg
                    grid[i, j] = 0 if row[5] else (2 if row[9] else 1)
            ax = axes[r, 2 + c]
            ax.pcolormesh(_edges(phi), _edges(psi), grid.T,
                          cmap=ListedColormap([ORANGE, "#ffd92f", GREEN]), vmin=-0.5,
                          vmax=2.5, shading="flat")
            ax.set_title(f"n = {n}, {law}, goal {basin_goal:+g} deg from each start\n"
                         "green: reached (5 deg), yellow: upright, orange: diverged",
                         fontsize=8)
            ax.set_xlabel("phi_i (deg)")
            ax.set_ylabel("psi_i (deg)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(laws), fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, -0.02 - 0.012 * len(goals)))
    fig.suptitle("Heading control by switched torque undulation (paper, section 4) and by a "
                 "yaw term in the LQR")
    save(fig, path)
