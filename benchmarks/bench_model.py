"""Benchmark of the reference model (issue: model library). Not a test: prints figures.

    .venv/bin/python benchmarks/bench_model.py

Prints microseconds per ``ChainModel.derivatives`` call for n = 3, 4, 20 and seconds per 15 s
closed-loop (LQR) trajectory of the 3-link chain from phi_i = 30, psi_i = 40 deg.
"""
import platform
import time

import numpy as np

from snake_glider_sim.model import ChainModel, initial_state, lqr_controller, simulate


def time_derivatives(n, repeats=3, calls=2000):
    model = ChainModel(n)
    rng = np.random.default_rng(0)
    x = model.make_state(euler=rng.uniform(-0.3, 0.3, 3), velocity=(3.0, 5.0, -2.5),
                         omega=rng.normal(0, 0.5, 3), theta=rng.uniform(-1, 1, n - 1),
                         theta_dot=rng.normal(0, 1, n - 1))
    tau = np.zeros(n - 1)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            model.derivatives(0.0, x, tau)
        best = min(best, (time.perf_counter() - t0) / calls)
    return best * 1e6


def time_batch(n, batch=361, repeats=3, calls=20):
    from snake_glider_sim.model.batch import _rhs

    model = ChainModel(n)
    X = np.tile(model.fixed_point().state if n in (3, 4) else model.make_state(
        velocity=(3.0, 5.0, -2.5)), (batch, 1))
    X[:, 3:5] += np.linspace(-0.3, 0.3, batch)[:, None]
    T = np.zeros((batch, n - 1))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            _rhs(model, X, T)
        best = min(best, (time.perf_counter() - t0) / calls)
    return best * 1e6 / batch


def time_trajectory(repeats=3):
    model = ChainModel(3)
    ctrl = lqr_controller(model)
    x0 = initial_state(model, ctrl.fixed_point, 30.0, 40.0, 0.02)
    best, nfev = np.inf, 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        tr = simulate(model, x0, 15.0, controller=ctrl)
        best = min(best, time.perf_counter() - t0)
        nfev = tr.nfev
    return best, nfev


def main():
    print(f"# snake_glider model benchmark ({platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}, NumPy {np.__version__})")
    print("| what | figure |")
    print("| --- | --- |")
    for n in (3, 4, 20):
        single = time_derivatives(n)
        batched = time_batch(n)
        print(f"| derivatives, n = {n} | {single:.1f} us/call; batched (361 states, "
              f"snake_glider_sim.model.batch): {batched:.1f} us/state, {single / batched:.1f}x |")
    sec, nfev = time_trajectory()
    print(f"| 15 s LQR trajectory, n = 3 (RK45, rtol 1e-6) | {sec:.2f} s ({nfev} rhs calls) |")


if __name__ == "__main__":
    main()
