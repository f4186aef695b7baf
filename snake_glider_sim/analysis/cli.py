"""``python -m snake_glider_sim.analysis <study> [options]``: the paper's studies, one command each.

Studies: fixed-point (figure 3A/B and the table), response (figure 3C-F), basin (figure 4),
amplitude (figure 5), frequency (figures 6 and 7), passive (figure 8A, 8C-F). Each writes
``<output>/<study>.csv`` (raw rows), ``<output>/<study>.png`` and
``<output>/<study>_summary.txt`` (also printed). Grids default to the paper's; ``--quick``
selects a coarse preset (what the tests run). Sweeps run on all local cores, or on a Dask
cluster with ``--scheduler tcp://host:port``; finished chunks are kept in
``<output>/.cache`` and a re-run with the same arguments resumes.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from ..model import ModelInputError
from ..model.lqr import BRYSON_MAX_TORQUE, DEFAULT_MAX_UNDULATION_EFFORT

#: Paper-size defaults and the quick presets, per study (flag name -> value).
DEFAULTS = {
    "fixed-point": {"n": [3, 4]},
    "response": {"n": [3, 4], "amplitude": 0.5, "frequency_hz": 1.4, "phi_i_deg": 30.0,
                 "psi_i_deg": 40.0},
    "basin": {"n": [3, 4], "phi_deg": (0.0, 90.0, 5.0), "psi_deg": (0.0, 90.0, 5.0),
              "amplitudes": (0.0, 1.0, 0.1), "frequency_hz": 1.4},
    "amplitude": {"n": [3, 4], "phi_i_deg": [30.0, 40.0, 50.0, 60.0],
                  "psi_deg": (0.0, 90.0, 5.0), "amplitudes": (0.0, 1.0, 0.05),
                  "frequency_hz": 1.4},
    "frequency": {"n": [3, 4], "phi_deg": (0.0, 90.0, 5.0), "psi_deg": (0.0, 90.0, 5.0),
                  "amplitudes": (0.0, 1.0, 0.1), "frequencies_hz": (1.0, 2.2, 0.2),
                  "curve_phi_i_deg": [40.0, 50.0, 60.0, 70.0]},
    "passive": {"links": (3, 20, 1), "frequencies_hz": (0.0, 2.5, 0.1),
                "forward": "principal_axis", "link1_in_wave": False, "example_n": 20,
                "example_frequency_hz": 1.6},
}
QUICK = {
    "fixed-point": {},
    "response": {"t_final": 5.0},
    "basin": {"phi_deg": (0.0, 90.0, 30.0), "psi_deg": (0.0, 90.0, 30.0),
              "amplitudes": (0.0, 1.0, 0.5)},
    "amplitude": {"phi_i_deg": [30.0, 70.0], "psi_deg": (0.0, 90.0, 45.0),
                  "amplitudes": (0.0, 1.0, 0.5)},
    "frequency": {"phi_deg": (0.0, 90.0, 45.0), "psi_deg": (0.0, 90.0, 45.0),
                  "amplitudes": (0.0, 1.0, 0.5), "frequencies_hz": (1.2, 1.8, 0.6),
                  "curve_phi_i_deg": [45.0]},
    "passive": {"links": (4, 8, 4), "frequencies_hz": (0.0, 2.0, 2.0), "example_n": 8,
                "t_final": 5.0},
}


def build_parser():
    ap = argparse.ArgumentParser(prog="python -m snake_glider_sim.analysis",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="study", required=True, metavar="study")
    for study in DEFAULTS:
        p = sub.add_parser(study, help=f"figure(s) of the {study} study")
        p.add_argument("--quick", action="store_true", help="coarse preset (tests, smoke runs)")
        p.add_argument("--output", default=os.path.join("build", "analysis"),
                       help="output folder (default build/analysis)")
        p.add_argument("--workers", type=int, default=None,
                       help="local processes (default: all cores)")
        p.add_argument("--scheduler", default=None,
                       help="Dask scheduler address (tcp://host:port): run the sweep there")
        p.add_argument("--chunk-size", type=int, default=32,
                       help="trajectories per task (default 32)")
        p.add_argument("--t-final", type=float, default=15.0, help="horizon, s (default 15)")
        p.add_argument("--velocity-deviation", type=float, default=0.02,
                       help="initial velocity deviation (default 0.02 = 2 %%)")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        d = DEFAULTS[study]
        if "n" in d:
            p.add_argument("--n", type=int, nargs="+", help=f"link numbers (default {d['n']})")
        for name in ("phi_deg", "psi_deg", "amplitudes", "frequencies_hz", "links"):
            if name in d:
                p.add_argument("--" + name.replace("_", "-"), type=float, nargs=3,
                               metavar=("START", "STOP", "STEP"),
                               help=f"grid, inclusive (default {' '.join(map(str, d[name]))})")
        for name in ("frequency_hz", "amplitude", "example_frequency_hz"):
            if name in d:
                p.add_argument("--" + name.replace("_", "-"), type=float,
                               help=f"default {d[name]}")
        if study in ("response", "basin", "amplitude", "frequency"):
            p.add_argument("--max-effort", type=float, default=DEFAULT_MAX_UNDULATION_EFFORT,
                           help="control effort (RMS joint torque, eq. A.3) of normalised "
                                f"amplitude 1, N m (default {DEFAULT_MAX_UNDULATION_EFFORT:g}; "
                                "the paper does not print its maximum)")
            p.add_argument("--lqr-max-torque", type=float, default=BRYSON_MAX_TORQUE,
                           help="Bryson's-rule acceptable joint torque of the LQR weight R, "
                                f"N m (default {BRYSON_MAX_TORQUE:g}; the paper gives no "
                                "weights)")
        if study == "response":
            p.add_argument("--phi-i-deg", type=float, help="default 30")
            p.add_argument("--psi-i-deg", type=float, help="default 40")
        if study == "amplitude":
            p.add_argument("--phi-i-deg", type=float, nargs="+",
                           help=f"one panel per phi_i (default {d['phi_i_deg']})")
        if study == "frequency":
            p.add_argument("--curve-phi-i-deg", type=float, nargs="+",
                           help=f"figure 7 curves (default {d['curve_phi_i_deg']})")
        if study == "passive":
            p.add_argument("--forward", choices=("principal_axis", "link1", "head_tail_chord"),
                           help="direction of the initial 8 m/s (default principal_axis)")
            p.add_argument("--link1-in-wave", action="store_true", default=None,
                           help="link 1 takes part in the wave (default: literal eq. 7, no)")
            p.add_argument("--example-n", type=int, help="figure 8C-F link number (default 20)")
    return ap


def resolve(args):
    """Fill the options left unset from the quick preset or the paper defaults."""
    preset = dict(DEFAULTS[args.study])
    if args.quick:
        preset.update(QUICK[args.study])
    for name, value in preset.items():
        if getattr(args, name, None) is None:
            setattr(args, name, value)
    if args.quick and args.t_final == 15.0 and "t_final" in QUICK[args.study]:
        args.t_final = QUICK[args.study]["t_final"]
    for flag in ("max_effort", "lqr_max_torque"):
        value = getattr(args, flag, None)
        if value is not None and not value > 0:
            raise ModelInputError(f"--{flag.replace('_', '-')} must be a positive torque, N m")
    if args.chunk_size < 1:
        raise ModelInputError("--chunk-size must be >= 1")
    if not args.t_final > 0:
        raise ModelInputError("--t-final must be positive")
    if getattr(args, "n", None) is not None and any(n < 3 for n in args.n):
        raise ModelInputError("--n: the controlled studies need n >= 3 (LQR on two joints)")
    args.output = os.path.abspath(args.output)
    return args


def main(argv=None):
    from .runner import SweepRunner
    from .studies import STUDIES

    args = build_parser().parse_args(argv)
    try:
        args = resolve(args)
        os.makedirs(args.output, exist_ok=True)
        runner = SweepRunner(os.path.join(args.output, ".cache"), workers=args.workers,
                             scheduler=args.scheduler, progress=not args.no_progress)
        t0 = time.perf_counter()
        lines = STUDIES[args.study](args, runner)
    except (ModelInputError, ValueError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else \
        f"{runner.workers} local process(es)"
    tail = f"wall time {wall:.1f} s"
    if runner.total:
        tail += (f" on {where}; {runner.computed} of {runner.total} chunks computed, the "
                 f"rest resumed from {os.path.join(args.output, '.cache')}")
    lines = [f"# {args.study}{' (quick preset)' if args.quick else ''}"] + lines + [tail]
    stem = args.study.replace("-", "_")
    with open(os.path.join(args.output, f"{stem}_summary.txt"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.output}/{stem}.csv, {stem}.png, {stem}_summary.txt")
    return 0
