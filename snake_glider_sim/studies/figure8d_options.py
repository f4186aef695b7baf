"""Figure 8D under the options the paper leaves open (docs/MODEL_NOTES.md).

    python -m snake_glider_sim.studies.figure8d_options

n = 20, kinematic undulation (equation 7) at 1.6 Hz, 15 s, starting upright at 8 m/s forward
and 3 m/s sinking. Prints, for each choice of the forward direction, of whether link 1 takes
part in the wave, and of the drag coefficient at 90 deg of the table extension: peak |roll|,
peak |pitch| (velocity-aligned frame), their means over the last 5 s, and max |phi|, |psi|.
"""
import itertools
import time

import numpy as np

from ..analysis.studies import example_passive_run
from ..model import CoefficientTable, Parameters
from ..model.simulate import FORWARD_DIRECTIONS


def run(n=20, frequency_hz=1.6, forward="principal_axis", link1_in_wave=False, cd_at_90=2.1):
    base = CoefficientTable.default()
    table = CoefficientTable(base.aoa_deg, base.cl, base.cd, cd_at_90=cd_at_90,
                             source=base.source)
    ex, diverged = example_passive_run(n, frequency_hz, forward, link1_in_wave, 15.0,
                                       Parameters(coefficient_table=table))
    late = ex["t_s"] > ex["t_s"][-1] - 5.0
    return {
        "diverged": diverged, "peak_roll": np.abs(ex["roll_deg"]).max(),
        "peak_pitch": np.abs(ex["pitch_deg"]).max(), "late_roll": ex["roll_deg"][late].mean(),
        "late_pitch": ex["pitch_deg"][late].mean(),
        "max_phi_psi": max(np.abs(ex["phi_deg"]).max(), np.abs(ex["psi_deg"]).max()),
    }


def main():
    print("| forward | link 1 in wave | CD(90) | diverged | peak roll | peak pitch | "
          "mean roll, last 5 s | mean pitch, last 5 s | max(|phi|,|psi|) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    cases = [(f, l1, 2.1) for f, l1 in itertools.product(FORWARD_DIRECTIONS, (False, True))]
    cases += [("principal_axis", False, cd) for cd in (1.8, 2.4)]
    t0 = time.perf_counter()
    for fwd, l1, cd in cases:
        r = run(forward=fwd, link1_in_wave=l1, cd_at_90=cd)
        print(f"| {fwd} | {'yes' if l1 else 'no'} | {cd} | {'yes' if r['diverged'] else 'no'} | "
              f"{r['peak_roll']:.1f} | {r['peak_pitch']:.1f} | {r['late_roll']:.1f} | "
              f"{r['late_pitch']:.1f} | {r['max_phi_psi']:.1f} |", flush=True)
    print(f"(paper: peak roll ~25 deg, peak pitch ~50 deg, both returning to oscillate about "
          f"zero; {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
