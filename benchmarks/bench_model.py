"""Model benchmark: reference vs fast path, side by side with MuJoCo. Not a test: prints.

    make bench        (installs the benchmark-only dependency, mujoco, then runs this)

Prints, in one run on this machine:
  * microseconds per ``derivatives`` call, n = 3, 4, 20: NumPy reference, compiled fast path
    (one call from Python), compiled kernel per state inside a batch;
  * milliseconds per 15 s closed-loop (LQR) trajectory of the 3-link chain from
    phi_i = 30, psi_i = 40 deg: reference (scipy solve_ivp + NumPy), compiled single, and
    compiled batched on all cores (361 initial conditions, figure 4's first quadrant);
  * the same chain (masses, lengths, inertias; 1 ms step) in MuJoCo, in vacuum (it has
    none of our aerodynamics): mj_step for 15 s, and mujoco.rollout of a batch on all cores,
    with the Euler and the RK4 integrator; and how far MuJoCo's RK4 chain is from ours after
    1 s of tumbling in vacuum (an independent check of the dynamics);
  * the ratios ours / MuJoCo;
  * the wall time of the full figure 4 sweep for n = 3 (19 x 19 x 11 trajectories).
Options: --quick (fewer repeats and a smaller sweep, for a smoke run).
"""
import argparse
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from snake_glider_sim.analysis.cells import grid_cells, torque_undulation_outcomes  # noqa: E402
from snake_glider_sim.model import (ChainModel, initial_state, lqr_controller,  # noqa: E402
                                    simulate, torque_undulation_controller)
from snake_glider_sim.model.kernels import rhs_torque_batch  # noqa: E402
from snake_glider_sim.model.batch import simulate_batch  # noqa: E402

CORES = os.cpu_count()
QUADRANT_DEG = np.arange(0.0, 90.1, 5.0)        # figure 4's phi_i and psi_i (19 values)
AMPLITUDES = np.round(np.arange(0.0, 1.01, 0.1), 10)  # 11 normalised amplitudes


def best_of(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def sample_state(model, seed=0):
    rng = np.random.default_rng(seed)
    n = model.n
    return model.make_state(euler=rng.uniform(-0.3, 0.3, 3), velocity=(3.0, 5.0, -2.5),
                            omega=rng.normal(0, 0.5, 3), theta=rng.uniform(-1, 1, n - 1),
                            theta_dot=rng.normal(0, 1, n - 1))


def derivatives_us(n, repeats, calls=2000, batch=361):
    ref, fast = ChainModel(n, backend="reference"), ChainModel(n)
    x, tau = sample_state(ref), np.zeros(n - 1)
    fast.derivatives(0.0, x, tau)
    t_ref = best_of(lambda: [ref.derivatives(0.0, x, tau) for _ in range(calls // 10)],
                    repeats) / (calls // 10)
    t_fast = best_of(lambda: [fast.derivatives(0.0, x, tau) for _ in range(calls)],
                     repeats) / calls
    X = np.array([sample_state(fast, s) for s in range(batch)])
    T = np.zeros((batch, n - 1))
    rhs_torque_batch(fast._plant, X, T)
    t_batch = best_of(lambda: rhs_torque_batch(fast._plant, X, T), repeats) / batch
    return t_ref * 1e6, t_fast * 1e6, t_batch * 1e6


def trajectories(repeats):
    ref, fast = ChainModel(3, backend="reference"), ChainModel(3)
    ctrl = lqr_controller(fast)
    x0 = initial_state(fast, ctrl.fixed_point, 30.0, 40.0, 0.02)
    tr_ref = simulate(ref, x0, 15.0, controller=ctrl, integrator="scipy")
    t_ref = best_of(lambda: simulate(ref, x0, 15.0, controller=ctrl, integrator="scipy"), 1)
    tr_fast = simulate(fast, x0, 15.0, controller=ctrl)
    t_single = best_of(lambda: simulate_batch(fast, x0[None, :], 15.0, ctrl), repeats)
    X0 = np.array([initial_state(fast, ctrl.fixed_point, a, b, 0.02)
                   for a in QUADRANT_DEG for b in QUADRANT_DEG])
    res = simulate_batch(fast, X0, 15.0, ctrl)
    t_batch = best_of(lambda: simulate_batch(fast, X0, 15.0, ctrl), repeats)
    full = X0[~res.diverged]   # those that fly the whole 15 s (no early stop)
    t_full = best_of(lambda: simulate_batch(fast, full, 15.0, ctrl), repeats)
    diff = np.abs(tr_fast.x[:, 3:5] - tr_ref.x[:, 3:5]).max()
    return dict(ref_ms=t_ref * 1e3, ref_nfev=tr_ref.nfev, single_ms=t_single * 1e3,
                single_nfev=tr_fast.nfev, batch_ms=t_batch / len(X0) * 1e3, batch=len(X0),
                batch_diverged=int(res.diverged.sum()), batch_nfev=float(res.nfev.mean()),
                full_ms=t_full / len(full) * 1e3, full=len(full),
                full_nfev=float(res.nfev[~res.diverged].mean()),
                angle_diff_deg=np.degrees(diff))


def mujoco_figures(repeats, batch):
    try:
        import mujoco
        import mujoco.rollout
    except ImportError:
        return None
    from mujoco_chain import chain_mjcf, joint_points, mujoco_state

    vac = ChainModel(3, aerodynamics=False)
    x0 = ChainModel(3).fixed_point().state.copy()
    x0[9:12] = [0.5, -0.3, 0.8]          # tumbling start: body rates and shape rates
    x0[14:16] = [1.0, -2.0]
    out = {"version": mujoco.__version__}
    ours = simulate(vac, x0, 1.0, rtol=1e-11, atol=1e-12, output_dt=0.5).x[-1]
    for integrator in ("Euler", "RK4"):
        m = mujoco.MjModel.from_xml_string(chain_mjcf(vac, 0.001, integrator))
        d = mujoco.MjData(m)
        qpos, qvel = mujoco_state(vac, x0)

        def reset():
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:] = qpos, qvel

        reset()
        for _ in range(1000):
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        err = np.abs(joint_points(m, d, vac) - vac.link_points(ours)).max()

        def run_single():
            reset()
            for _ in range(15000):
                mujoco.mj_step(m, d)

        t_single = best_of(run_single, repeats)
        reset()
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state0 = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state0, spec)
        states = np.tile(state0, (batch, 1))
        datas = [mujoco.MjData(m) for _ in range(CORES)]
        mujoco.rollout.rollout(m, datas, states[:2], nstep=10)
        t_batch = best_of(lambda: mujoco.rollout.rollout(m, datas, states, nstep=15000),
                          repeats)
        out[integrator] = dict(single_ms=t_single * 1e3, batch_ms=t_batch / batch * 1e3,
                               err_1s=err)
    return out


def figure4_sweep(quick):
    model = ChainModel(3)
    ctrl = torque_undulation_controller(model, amplitude=0.0)
    grid = QUADRANT_DEG[::3] if quick else QUADRANT_DEG
    amps = AMPLITUDES[::5] if quick else AMPLITUDES
    cells = grid_cells(grid, grid, amps, [1.4])
    t0 = time.perf_counter()
    out = torque_undulation_outcomes(model, ctrl, cells)
    return len(cells), time.perf_counter() - t0, int(out[:, 0].sum())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, smaller sweep")
    args = ap.parse_args()
    repeats = 1 if args.quick else 3
    import numba

    print(f"# snake_glider model benchmark ({platform.machine()}, {CORES} cores, Python "
          f"{platform.python_version()}, NumPy {np.__version__}, Numba {numba.__version__})")
    print()
    print("| derivatives | reference (NumPy) | fast, one call from Python | fast, inside "
          "compiled code (per state, 361 states) | reference / fast (one call) |")
    print("| --- | --- | --- | --- | --- |")
    for n in (3, 4, 20):
        r, f, b = derivatives_us(n, repeats)
        print(f"| n = {n} | {r:.1f} us | {f:.2f} us | {b:.2f} us | {r / f:.0f}x |")
    print()
    tr = trajectories(repeats)
    print("| 15 s LQR trajectory, n = 3, phi_i = 30, psi_i = 40 deg (RK45, rtol 1e-6) | "
          "ms per trajectory | rhs calls |")
    print("| --- | --- | --- |")
    print(f"| reference: scipy solve_ivp + NumPy right-hand side | {tr['ref_ms']:.0f} | "
          f"{tr['ref_nfev']} |")
    print(f"| fast: compiled Dormand-Prince, single | {tr['single_ms']:.2f} | "
          f"{tr['single_nfev']} |")
    print(f"| fast: compiled, batched on {CORES} cores ({tr['batch']} initial conditions, "
          f"{tr['batch_diverged']} diverge) | {tr['batch_ms']:.2f} | "
          f"{tr['batch_nfev']:.0f} (mean) |")
    print(f"| fast: compiled, batched on {CORES} cores, only the {tr['full']} that fly the "
          f"whole 15 s | {tr['full_ms']:.2f} | {tr['full_nfev']:.0f} (mean) |")
    print(f"(max |phi|, |psi| difference fast vs reference over the 15 s: "
          f"{tr['angle_diff_deg']:.2g} deg)")
    print()
    mj = mujoco_figures(repeats, batch=tr["batch"])
    if mj is None:
        print("MuJoCo not installed (make bench installs requirements-bench.txt): skipped")
    else:
        print(f"| MuJoCo {mj['version']}, same chain in vacuum, 1 ms step, 15 s | mj_step, "
              f"ms per trajectory | rollout on {CORES} cores ({tr['batch']} trajectories), "
              "ms per trajectory | ours / MuJoCo rollout (ours batched, with aerodynamics, "
              "full 15 s trajectories only) | "
              "head-to-tail joints vs ours after 1 s tumbling |")
        print("| --- | --- | --- | --- | --- |")
        for integ in ("Euler", "RK4"):
            f = mj[integ]
            print(f"| integrator {integ} | {f['single_ms']:.1f} | {f['batch_ms']:.1f} | "
                  f"{tr['full_ms'] / f['batch_ms']:.2f} | {f['err_1s']:.1e} m |")
    print()
    k, sec, div = figure4_sweep(args.quick)
    print(f"| figure 4 sweep, n = 3{' (quick)' if args.quick else ''} | {k} trajectories | "
          f"{sec:.1f} s wall | {sec / k * 1e3:.1f} ms per trajectory | {div} diverged |")


if __name__ == "__main__":
    main()
