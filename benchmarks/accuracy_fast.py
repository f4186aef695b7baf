"""Accuracy of the fast path on a sample of the figure 4 grid. Not a test: prints a summary.

    .venv/bin/python benchmarks/accuracy_fast.py [--n 3] [--grid 0 75 7.5] [--amplitudes 0 0.5 1]

For every cell (phi_i, psi_i on a grid of the first quadrant, normalised torque-undulation
amplitude; 1.4 Hz, 15 s, 2 % velocity), the stable/diverged outcome and the trajectory from
  * the reference: scipy ``solve_ivp`` (RK45, rtol 1e-6, atol 1e-8) over the NumPy
    right-hand side (``ChainModel(backend="reference")``), one process per core;
  * the fast path: the compiled batch integrator (:func:`simulate_batch`), all cells at once.
Prints the number of cells whose outcome differs, the largest difference of phi and psi
along the trajectories (sampled every 10 ms over the span both cover), the largest
difference of the divergence time, and writes one row per cell to build/accuracy_fast.csv.
"""
import argparse
import csv
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from snake_glider_sim.model import (ChainModel, initial_state, simulate,
                                    torque_undulation_controller)
from snake_glider_sim.model.batch import simulate_batch


def reference(args):
    n, x0, amp = args
    ref = ChainModel(n, backend="reference")
    ctrl = torque_undulation_controller(ref, ChainModel(n).fixed_point(), amplitude=amp)
    tr = simulate(ref, x0, 15.0, controller=ctrl, integrator="scipy")
    return tr.t, tr.x[:, 3:5], tr.diverged, tr.divergence_time


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--grid", type=float, nargs=3, default=[0.0, 75.0, 7.5],
                    metavar=("START", "STOP", "STEP"),
                    help="phi_i and psi_i grid, deg (default 0 75 7.5: all below the 80 deg "
                         "limit, so no cell is diverged by its initial condition alone)")
    ap.add_argument("--amplitudes", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    ap.add_argument("--output", default=os.path.join("build", "accuracy_fast.csv"))
    args = ap.parse_args()
    model = ChainModel(args.n)
    ctrl = torque_undulation_controller(model, amplitude=0.0)
    grid = np.arange(args.grid[0], args.grid[1] + args.grid[2] / 2, args.grid[2])
    cells = [(p, s, a) for a in args.amplitudes for p in grid for s in grid]
    X0 = np.array([initial_state(model, ctrl.fixed_point, p, s, 0.02) for p, s, _ in cells])
    amps = np.array([c[2] for c in cells])
    t0 = time.perf_counter()
    fast = simulate_batch(model, X0, 15.0, ctrl, amplitude=amps, output_dt=0.01)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    with ProcessPoolExecutor(os.cpu_count()) as pool:
        refs = list(pool.map(reference, [(args.n, x0, a) for x0, a in zip(X0, amps)],
                             chunksize=4))
    t_ref = time.perf_counter() - t0
    rows, mismatches, angle_diff, tdiv_diff = [], [], [], []
    for i, ((p, s, a), (t_r, ang_r, div_r, tdiv_r)) in enumerate(zip(cells, refs)):
        div_f = bool(fast.diverged[i])
        k = min(len(t_r) - (1 if div_r else 0), int(np.sum(np.isfinite(fast.x[i, :, 0]))))
        d = float(np.degrees(np.abs(fast.x[i, :k, 3:5] - ang_r[:k]).max())) if k else 0.0
        angle_diff.append(d)
        if div_f != div_r:
            mismatches.append((p, s, a, div_r, div_f))
        elif div_r:
            tdiv_diff.append(abs(fast.divergence_time[i] - tdiv_r))
        rows.append(dict(phi_i_deg=p, psi_i_deg=s, amplitude=a, reference_diverged=div_r,
                         fast_diverged=div_f, reference_divergence_time_s=tdiv_r,
                         fast_divergence_time_s=fast.divergence_time[i],
                         max_angle_difference_deg=d))
    os.makedirs(os.path.dirname(args.output) or ".", exist_ok=True)
    with open(args.output, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    n_div = int(sum(r[2] for r in refs))
    print(f"n = {args.n}: {len(cells)} cells (phi_i, psi_i {grid[0]:g}..{grid[-1]:g} step "
          f"{args.grid[2]:g} deg, "
          f"amplitudes {args.amplitudes}), {n_div} diverge in the reference")
    print(f"outcome differs in {len(mismatches)} of {len(cells)} cells {mismatches}")
    ad = np.array(angle_diff)
    div = np.array([r[2] for r in refs])
    for label, m in (("cells that stay up", ~div), ("cells that topple", div)):
        if m.any():
            print(f"max phi, psi difference along the trajectories, {label} ({m.sum()}): "
                  f"median {np.median(ad[m]):.2g} deg, 95th percentile "
                  f"{np.percentile(ad[m], 95):.2g} deg, max {ad[m].max():.2g} deg")
    if tdiv_diff:
        print(f"divergence time difference (both diverged): max {max(tdiv_diff):.2g} s")
    print(f"wall time: fast {t_fast:.1f} s (all cells, batched), reference {t_ref:.1f} s "
          f"({os.cpu_count()} processes); rows in {args.output}")


if __name__ == "__main__":
    main()
