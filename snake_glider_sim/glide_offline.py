"""A 15 s glide of the 3-link chain under LQR from phi_i = 30, psi_i = 40 deg (library only).

    python -m snake_glider_sim.glide_offline [--n-links 3] [--phi-deg 30] [--psi-deg 40]
                                             [--integrator zoh|dopri]

Prints a short summary. This is the model library run directly, without ROS. By default the
glide is flown as the ROS stack flies it (``zoh``: the sim node's core,
model.stepper.ChainSimulator, the LQR's torque held over each 10 ms period, 1 ms RK4 steps:
model.zoh.simulate_zoh; a lockstep ``glide`` records the same states bit for bit,
test_lockstep_determinism); ``dopri``: the paper's continuous feedback, integrated by
Dormand-Prince (model.simulate).
"""
import argparse
import sys

import numpy as np

from .model import ChainModel, ModelInputError, initial_state, lqr_controller, simulate
from .model.zoh import simulate_zoh


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-links", type=int, default=3)
    ap.add_argument("--phi-deg", type=float, default=30.0)
    ap.add_argument("--psi-deg", type=float, default=40.0)
    ap.add_argument("--velocity-deviation", type=float, default=0.02)
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--integrator", choices=("zoh", "dopri"), default="zoh",
                    help="zoh: as the ROS stack flies it (100 Hz zero-order hold, 1 ms RK4; "
                         "default); dopri: continuous feedback, Dormand-Prince")
    args = ap.parse_args(argv)
    try:
        model = ChainModel(args.n_links)
        ctrl = lqr_controller(model)
        x0 = initial_state(model, ctrl.fixed_point, args.phi_deg, args.psi_deg,
                           args.velocity_deviation)
        if args.integrator == "zoh":
            tr = simulate_zoh(model, x0, args.duration, ctrl)
        else:
            tr = simulate(model, x0, args.duration, controller=ctrl)
    except ModelInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    tel = model.telemetry(tr.x[-1])
    roll, pitch, _ = tel.roll_pitch_yaw_deg
    print(f"n = {model.n}, fixed point {ctrl.fixed_point.family}, "
          f"alpha = {ctrl.fixed_point.angle_of_attack_deg[0]:.2f} deg ({args.integrator})")
    print(f"start phi = {args.phi_deg:g} deg, psi = {args.psi_deg:g} deg; "
          f"{'DIVERGED at %.2f s' % tr.divergence_time if tr.diverged else 'no divergence'}")
    print(f"t = {tr.t[-1]:.2f} s: phi = {np.degrees(tr.x[-1, 3]):.3f} deg, "
          f"psi = {np.degrees(tr.x[-1, 4]):.3f} deg, roll = {roll:.3f} deg, "
          f"pitch = {pitch:.3f} deg, max |tau| = {np.abs(tr.tau).max() * 1e3:.2f} mN m")
    return 1 if tr.diverged else 0


if __name__ == "__main__":
    sys.exit(main())
