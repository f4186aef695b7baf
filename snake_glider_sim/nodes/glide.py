"""The main job: ``ros2 run snake_glider_sim glide`` (what ``make glide`` runs).

Starts the recorder, the simulator and a controller as separate processes on one ROS domain,
runs the glide for ``--duration`` seconds of sim time, shuts them all down cleanly (SIGINT),
converts the MCAP to a Rerun recording, and prints a summary.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import signal
import subprocess
import sys
import time

from . import common

CONTROLLERS = ("lqr", "torque_undulation", "kinematic_gait")


def _ros2_run(package, exe, params, log_path, env):
    cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", package, exe, "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    log = open(log_path, "w")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log


def run_glide(controller="lqr", n_links=3, duration=15.0, phi_deg=30.0, psi_deg=40.0,
              output=None, rrd=True, domain_id=None, real_time_factor=0.0, lockstep=True,
              controller_params=None, timeout_s=600.0, quiet=False):
    """Run sim + controller + recorder; return a dict summary (raises RuntimeError on failure)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    stamp = datetime.datetime.now().strftime("%Y%m%d_%H%M%S")
    output = output or os.path.join("bags", f"glide_{controller}_n{n_links}_{stamp}.mcap")
    os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
    logdir = os.path.splitext(output)[0] + "_logs"
    os.makedirs(logdir, exist_ok=True)
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else os.getpid() % 200 + 1)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", common.FASTDDS_PROFILE)
    env.setdefault("ROS_LOG_DIR", os.path.abspath(os.path.join("build", "ros_log")))
    mode = "position" if controller == "kinematic_gait" else "effort"
    sim_params = {
        "n_links": n_links, "command_mode": mode, "real_time_factor": real_time_factor,
        "lockstep": str(lockstep).lower(), "end_time_s": duration, "min_subscribers": 3,
        "initial_condition": "passive" if controller == "kinematic_gait" else "perturbed",
        "phi_i_deg": phi_deg, "psi_i_deg": psi_deg,
    }
    meta = {"controller": controller, "n_links": n_links, "duration_s": duration,
            "phi_i_deg": phi_deg, "psi_i_deg": psi_deg, "real_time_factor": real_time_factor,
            "lockstep": lockstep, **(controller_params or {})}
    procs = []
    rec, rec_log = _ros2_run("snake_glider_sim", "record",
                             {"output": output, "metadata_json": json.dumps(json.dumps(meta))},
                             os.path.join(logdir, "record.log"), env)
    procs.append(("record", rec, rec_log))
    ctl, ctl_log = _ros2_run("snake_glider_control", controller,
                             {"n_links": n_links, **(controller_params or {})},
                             os.path.join(logdir, f"{controller}.log"), env)
    procs.append((controller, ctl, ctl_log))
    sim, sim_log = _ros2_run("snake_glider_sim", "sim", sim_params,
                             os.path.join(logdir, "sim.log"), env)
    procs.append(("sim", sim, sim_log))

    # Watch the run from here (a third subscriber: the sim waits for all three).
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from rclpy.node import Node
    from snake_glider_msgs.msg import ChainState

    rclpy.init(args=[])
    node = Node("glide_monitor")
    last = {}
    node.create_subscription(ChainState, common.STATE_TOPIC,
                             lambda m: last.__setitem__("msg", m), 100)
    t0 = time.monotonic()
    ok = False
    try:
        while time.monotonic() - t0 < timeout_s:
            rclpy.spin_once(node, timeout_sec=0.1)
            msg = last.get("msg")
            if any(p.poll() is not None for _, p, _ in procs):
                break
            if msg is not None and (common.msg_to_time(msg.header.stamp) >= duration - 1e-6
                                    or msg.status == ChainState.STATUS_DIVERGED):
                ok = True
                break
        time.sleep(0.5)  # let the recorder take the last messages
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for name, p, _ in reversed(procs):  # sim, controller, then the recorder
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
            if name == "sim":
                time.sleep(0.3)
        for _, _, log in procs:
            log.close()
    codes = {name: p.returncode for name, p, _ in procs}
    if not ok:
        raise RuntimeError(f"glide did not complete (exit codes {codes}); logs in {logdir}")
    msg = last["msg"]
    summary = {
        "mcap": output, "logs": logdir, "exit_codes": codes,
        "final_time_s": common.msg_to_time(msg.header.stamp),
        "status": {0: "running", 1: "diverged", 2: "paused", 3: "failed"}[msg.status],
        "roll_deg": math.degrees(msg.roll_pitch_yaw[0]),
        "pitch_deg": math.degrees(msg.roll_pitch_yaw[1]),
        "phi_deg": math.degrees(msg.euler[0]), "psi_deg": math.degrees(msg.euler[1]),
    }
    if rrd:
        from .replay import mcap_to_rrd

        summary["rrd"] = os.path.splitext(output)[0] + ".rrd"
        mcap_to_rrd(output, summary["rrd"])
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(description="Glide: sim + controller + recorder")
    ap.add_argument("--controller", choices=CONTROLLERS, default="lqr")
    ap.add_argument("--n-links", type=int, default=3)
    ap.add_argument("--duration", type=float, default=15.0, help="sim seconds")
    ap.add_argument("--phi-deg", type=float, default=30.0)
    ap.add_argument("--psi-deg", type=float, default=40.0)
    ap.add_argument("--output", default=None, help="MCAP path (default bags/glide_*.mcap)")
    ap.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    ap.add_argument("--real-time-factor", type=float, default=0.0)
    ap.add_argument("--no-lockstep", action="store_true")
    ap.add_argument("--domain-id", type=int, default=None)
    args = ap.parse_args([a for a in (argv if argv is not None else sys.argv[1:])
                          if a != "--ros-args"])
    try:
        s = run_glide(args.controller, args.n_links, args.duration, args.phi_deg, args.psi_deg,
                      args.output, not args.no_rrd, args.domain_id, args.real_time_factor,
                      not args.no_lockstep)
    except (RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"glide ({args.controller}, n = {args.n_links}) from phi_i = {args.phi_deg:g}, "
          f"psi_i = {args.psi_deg:g} deg: {s['status']} at t = {s['final_time_s']:.2f} s")
    print(f"  final roll {s['roll_deg']:.2f} deg, pitch {s['pitch_deg']:.2f} deg "
          f"(link 1: phi {s['phi_deg']:.2f}, psi {s['psi_deg']:.2f} deg)")
    print(f"  MCAP:  {s['mcap']}")
    if "rrd" in s:
        print(f"  Rerun: {s['rrd']}   view: .venv/bin/rerun {s['rrd']}")
    print(f"  replay any MCAP: ros2 run snake_glider_sim replay {s['mcap']} --output out.rrd")
    return 0 if s["status"] != "diverged" else 1


if __name__ == "__main__":
    sys.exit(main())
