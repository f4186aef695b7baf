"""Replay a recording into Rerun: ``ros2 run snake_glider_sim replay BAG``.

BAG is a rosbag2 bag folder (what ``record`` writes) or a single .mcap file.

    replay BAG --output out.rrd            # write a Rerun recording (default: BAG.rrd)
    replay FILE.mcap --serve               # serve on 127.0.0.1 (web viewer 9090, gRPC 9876)

Logs, on a sim-time duration timeline ``sim_time``: the chain in 3D (``world/chain`` line
strip of the joints, ``world/head_trail``), roll/pitch/yaw (``plots/angles/*``), centre-of-mass
velocity (``plots/com_velocity/*``), joint angles and torques (``plots/joints/*``), and angle
of attack per link (``plots/angle_of_attack/*``), with a blueprint that lays out the views.
Bad files (missing, empty, truncated, not MCAP, no snake_glider state) give a one-line error.
"""
from __future__ import annotations

import argparse
import math
import os
import sys

os.environ.setdefault("RERUN_ANALYTICS", "0")  # never send usage data


from .bag import ReplayError, read_states  # noqa: E402  (ReplayError: part of this API)


def _read_states(path, topic=None):
    """(states, warning or None) of a bag folder or .mcap; see bag.read_states."""
    states, _, warnings = read_states(path, topic)
    return states, ("; ".join(warnings) or None)


def send_blueprint(rec):
    """The layout: the chain in 3D on the left, time series on the right."""
    import rerun.blueprint as rrb

    rec.send_blueprint(rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="chain"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="plots/angles", name="roll / pitch / yaw (deg)"),
                rrb.TimeSeriesView(origin="plots/com_velocity", name="CoM velocity (m/s)"),
                rrb.TimeSeriesView(origin="plots/joints", name="joints (deg, mN m)"),
                rrb.TimeSeriesView(origin="plots/angle_of_attack", name="angle of attack (deg)"),
            ),
            column_shares=[2, 3],
        )))


def log_state(rec, msg, trail):
    """Log one ChainState at its sim time; ``trail`` is a list of past head positions."""
    import rerun as rr

    rec.set_time("sim_time", duration=msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    pts = [[p.x, p.y, p.z] for p in msg.link_points]
    rec.log("world/chain", rr.LineStrips3D([pts], radii=0.004))
    rec.log("world/joints", rr.Points3D(pts, radii=0.006))
    trail.append(pts[0])
    del trail[:-2000]
    rec.log("world/head_trail", rr.LineStrips3D([trail], radii=0.001))
    for name, value in zip(("roll", "pitch", "yaw"), msg.roll_pitch_yaw):
        rec.log(f"plots/angles/{name}", rr.Scalars(math.degrees(value)))
    v = msg.com_velocity
    for name, value in zip(("x", "y", "z"), (v.x, v.y, v.z)):
        rec.log(f"plots/com_velocity/{name}", rr.Scalars(value))
    for j, name in enumerate(msg.joint_names):
        rec.log(f"plots/joints/{name}/angle", rr.Scalars(math.degrees(msg.joint_position[j])))
        rec.log(f"plots/joints/{name}/torque", rr.Scalars(msg.joint_effort[j] * 1e3))
    for k, aoa in enumerate(msg.angle_of_attack):
        rec.log(f"plots/angle_of_attack/link_{k + 1}", rr.Scalars(math.degrees(aoa)))


def log_states(rec, states):
    send_blueprint(rec)
    trail = []
    for msg in states:
        log_state(rec, msg, trail)


def mcap_to_rrd(mcap_path, rrd_path):
    """Write a Rerun recording of an MCAP; returns (number of states, warning or None)."""
    import rerun as rr

    states, warning = _read_states(mcap_path)
    rec = rr.RecordingStream("snake_glider_replay")
    rec.save(rrd_path)
    log_states(rec, states)
    rec.flush()
    rec.disconnect()
    return len(states), warning


#: Where ``--serve`` listens: loopback only.
SERVE_BIND, SERVE_GRPC_PORT, SERVE_WEB_PORT = "127.0.0.1", 9876, 9090


def serve(mcap_path, rrd_path=None):
    """Convert, then serve the recording with the rerun CLI bound to 127.0.0.1 (the Python
    SDK's server has no bind option). Blocks until Ctrl-C."""
    import subprocess
    import tempfile

    rrd_path = rrd_path or os.path.join(tempfile.mkdtemp(prefix="snake_glider_"), "replay.rrd")
    count, warning = mcap_to_rrd(mcap_path, rrd_path)
    if warning:
        print(f"replay: warning: {warning}", file=sys.stderr)
    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    cmd = [rerun, "--serve-web", "--bind", SERVE_BIND, "--port", str(SERVE_GRPC_PORT),
           "--web-viewer-port", str(SERVE_WEB_PORT), rrd_path]
    print(f"replay: {count} states; web viewer on http://{SERVE_BIND}:{SERVE_WEB_PORT} "
          f"(gRPC {SERVE_BIND}:{SERVE_GRPC_PORT}); Ctrl-C to stop", flush=True)
    try:
        return subprocess.call(cmd, env={**os.environ, "RERUN_ANALYTICS": "0"})
    except KeyboardInterrupt:
        return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description="Replay a snake_glider MCAP into Rerun")
    ap.add_argument("mcap")
    ap.add_argument("--output", help="the .rrd to write (default: next to the MCAP)")
    ap.add_argument("--serve", action="store_true",
                    help="serve the recording to a viewer on 127.0.0.1 instead of writing it")
    args = ap.parse_args(argv)
    try:
        if args.serve:
            return serve(args.mcap, args.output)
        out = args.output or os.path.splitext(args.mcap)[0] + ".rrd"
        count, warning = mcap_to_rrd(args.mcap, out)
    except ReplayError as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    if warning:
        print(f"replay: warning: {warning}", file=sys.stderr)
    print(f"replay: {count} states -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
