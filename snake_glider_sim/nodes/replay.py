"""Replay a recorded MCAP into Rerun: ``ros2 run snake_glider_sim replay FILE.mcap``.

    replay FILE.mcap --output out.rrd      # write a Rerun recording (default: FILE.rrd)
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
from struct import error as struct_error
import os
import sys

os.environ.setdefault("RERUN_ANALYTICS", "0")  # never send usage data


class ReplayError(Exception):
    """The file cannot be replayed; the message says why."""


def _read_states(path):
    if not os.path.isfile(path):
        raise ReplayError(f"{path}: no such file")
    if os.path.getsize(path) == 0:
        raise ReplayError(f"{path}: file is empty")
    with open(path, "rb") as fh:
        magic = fh.read(8)
    if magic != b"\x89MCAP0\r\n":
        raise ReplayError(f"{path}: not an MCAP file (bad magic bytes)")
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory

    states, warning = [], None
    schemas, decoders = {}, {}
    factory = DecoderFactory()
    try:
        with open(path, "rb") as fh:
            # Read front to back (not through the summary at the end), so that a file cut
            # short, e.g. by a killed recorder, still gives every message before the cut.
            for record in StreamReader(fh).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    schema = schemas.get(record.schema_id)
                    if record.topic in ("/state", "state") and schema is not None and \
                            schema.name == "snake_glider_msgs/msg/ChainState":
                        decoders[record.id] = factory.decoder_for(record.message_encoding,
                                                                  schema)
                elif isinstance(record, Message) and record.channel_id in decoders:
                    states.append(decoders[record.channel_id](record.data))
    except (McapError, EOFError, ValueError, KeyError, IndexError, struct_error) as exc:
        if not states:
            raise ReplayError(f"{path}: cannot be read ({type(exc).__name__}: {exc})") from None
        warning = (f"{path}: file is damaged after {len(states)} state messages "
                   f"({type(exc).__name__}); replaying what was readable")
    if not states:
        raise ReplayError(f"{path}: no snake_glider_msgs/msg/ChainState messages on /state")
    return states, warning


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
