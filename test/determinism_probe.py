"""Computes the determinism-sensitive results of the model library and prints them as JSON.

Run by test_determinism.py in subprocesses with different BLAS thread counts, OpenBLAS core
types and Numba CPU targets (``NUMBA_CPU_NAME=generic``: kernels without FMA/AVX2), so that
what REPRODUCTION.md promises ("Reproducibility") is checked on more than one "CPU":

* the LQR gains, closed-loop poles and fixed points of n = 3 and 4;
* the quick basin study's data file, through the analysis CLI (a process pool of 2);
* open-loop divergence times of the n = 3 chain, compiled and scipy, at the integrator
  tolerances test_fast_path.py uses;
* 1 s of the ROS simulator's fixed-step RK4 (n = 20, kinematic gait; n = 3, LQR torque).

Usage: ``python determinism_probe.py OUTPUT_DIR``: the study and ``probe.json`` go there.
"""
import hashlib
import json
import os
import sys

import numpy as np


def digest(a):
    return hashlib.sha256(np.ascontiguousarray(a, dtype=float).tobytes()).hexdigest()[:16]


def main(out_dir):
    from snake_glider_sim.analysis.cli import main as analysis
    from snake_glider_sim.model import (ChainModel, TravellingWaveGait, initial_state,
                                        lqr_controller, simulate)
    from snake_glider_sim.model.blas import blas_threads
    from snake_glider_sim.model.simulate import rk4_period

    result = {"blas_threads_outside": blas_threads(), "lqr": {}, "divergence": {}, "rk4": {}}
    for n in (3, 4):
        model = ChainModel(n)
        ctrl = lqr_controller(model)
        poles = ctrl.closed_loop_poles
        result["lqr"][n] = {
            "K": ctrl.K.tolist(), "K_digest": digest(ctrl.K),
            "A": ctrl.A.tolist(), "B": ctrl.B.tolist(),
            "fixed_point_digest": digest(ctrl.fixed_point.state),
            "max_real_pole": float(poles.real.max()),
        }
    model = ChainModel(3)
    x0 = initial_state(model, model.fixed_point(), 20.0, 20.0, 0.02)
    for name, tol in (("default", {}), ("tight", {"rtol": 1e-10, "atol": 1e-12})):
        for integrator in ("compiled", "scipy"):
            tr = simulate(model, x0, 15.0, integrator=integrator, **tol)
            result["divergence"][f"{name}_{integrator}"] = {
                "time_s": tr.divergence_time, "nfev": int(tr.nfev)}
    # The simulator's period loop: 1 s at 1 kHz publish periods of 10 substeps.
    m20 = ChainModel(20)
    gait = TravellingWaveGait(20, frequency_hz=1.6)
    x = m20.make_state(velocity=(0.0, 8.0, -3.0), theta=gait(0.0)[0])
    for k in range(100):
        t = 0.01 * k
        x, _ = rk4_period(m20, x, 1e-3, 10, shape=gait(t), t0=t)
    result["rk4"]["n20_gait"] = {"digest": digest(x), "x": x.tolist()}
    ctrl = lqr_controller(model)
    x = initial_state(model, ctrl.fixed_point, 20.0, 10.0, 0.02)
    for k in range(100):
        x, _ = rk4_period(model, x, 1e-3, 10, tau=ctrl(0.01 * k, x), t0=0.01 * k)
    result["rk4"]["n3_lqr"] = {"digest": digest(x), "x": x.tolist()}

    study = os.path.join(out_dir, "basin")
    code = analysis(["basin", "--quick", "--output", study, "--no-progress", "--workers", "2"])
    if code != 0:
        raise SystemExit(f"basin study failed ({code})")
    with open(os.path.join(study, "basin.csv"), "rb") as fh:
        csv = fh.read()
    result["basin"] = {"digest": hashlib.sha256(csv).hexdigest()[:16],
                       "csv": csv.decode()}
    result["blas_threads_outside_after"] = blas_threads()
    with open(os.path.join(out_dir, "probe.json"), "w") as fh:
        json.dump(result, fh)


if __name__ == "__main__":
    main(sys.argv[1])
