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


#: Where ``--serve`` listens: loopback only; the ports are the defaults of --grpc-port and
#: --web-port.
SERVE_BIND, SERVE_GRPC_PORT, SERVE_WEB_PORT = "127.0.0.1", 9876, 9090
#: Seconds the rerun server gets to exit after SIGINT, then after SIGTERM, before SIGKILL.
SERVE_STOP_TIMEOUTS = (5.0, 3.0)
#: Signals that stop ``replay`` (and the server it started).
SERVE_STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def serve(mcap_path, rrd_path=None, grpc_port=SERVE_GRPC_PORT, web_port=SERVE_WEB_PORT):
    """Convert, then serve the recording with the rerun viewer binary bound to 127.0.0.1 (the
    Python SDK's server has no bind option), in its own process group. Blocks until SIGINT,
    SIGTERM or SIGHUP, then stops the server and everything in its group and returns 0.
    Raises ReplayError when a port is taken or the server fails."""
    import importlib.util
    import shutil
    import signal
    import socket
    import subprocess
    import tempfile
    import time

    from .glide import stop_group

    ports = {"--grpc-port": grpc_port, "--web-port": web_port}
    for opt, port in ports.items():
        if not isinstance(port, int) or not 1 <= port <= 65535:
            raise ReplayError(f"{opt} {port}: a port is 1..65535")
    if grpc_port == web_port:
        raise ReplayError(f"--grpc-port and --web-port are both {grpc_port}")
    for opt, port in ports.items():  # before the (slow) conversion: say so at once
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server does
            try:
                s.bind((SERVE_BIND, port))
            except OSError as exc:
                raise ReplayError(f"{SERVE_BIND}:{port} ({opt}) is not free "
                                  f"({exc.strerror}); pick another with {opt}") from None
    tmpdir = None
    if rrd_path is None:
        tmpdir = tempfile.mkdtemp(prefix="snake_glider_serve_")
        rrd_path = os.path.join(tmpdir, "replay.rrd")
    stop, proc = [], None
    previous = {}
    try:
        count, warning = mcap_to_rrd(mcap_path, rrd_path)
        if warning:
            print(f"replay: warning: {warning}", file=sys.stderr)
        # The viewer binary itself: the `rerun` script in the venv is a Python wrapper that
        # runs it as a child (a signal to the wrapper alone would orphan the server).
        spec = importlib.util.find_spec("rerun_cli")
        rerun = os.path.join(os.path.dirname(spec.origin), "rerun") if spec else ""
        if not os.access(rerun, os.X_OK):
            rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
        cmd = [rerun, "--serve-web", "--bind", SERVE_BIND, "--port", str(grpc_port),
               "--web-viewer-port", str(web_port), rrd_path]
        # From here a stop signal is only noted: the loop below stops the server.
        for name in SERVE_STOP_SIGNALS:
            sig = getattr(signal, name)
            previous[sig] = signal.signal(sig, lambda signum, frame: stop.append(signum))
        from .rerun_env import analytics_off_env

        proc = subprocess.Popen(cmd, env=analytics_off_env(),
                                stdin=subprocess.DEVNULL, process_group=0)
        print(f"replay: {count} states; web viewer on http://{SERVE_BIND}:{web_port} "
              f"(gRPC {SERVE_BIND}:{grpc_port}); Ctrl-C to stop", flush=True)
        while not stop and proc.poll() is None:
            time.sleep(0.1)
        if not stop:
            raise ReplayError(f"the rerun server exited with code {proc.returncode}")
        return 0
    finally:
        if proc is not None:
            stop_group(proc, SERVE_STOP_TIMEOUTS, lambda: len(stop))
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if tmpdir is not None:
            shutil.rmtree(tmpdir, ignore_errors=True)


def main(argv=None):
    import signal

    caught = []

    def interrupt(signum, frame):
        caught.append(signum)
        raise KeyboardInterrupt

    for name in SERVE_STOP_SIGNALS:  # SIGTERM and SIGHUP too end in one line, not a trace
        signal.signal(getattr(signal, name), interrupt)

    ap = argparse.ArgumentParser(description="Replay a snake_glider recording into Rerun")
    ap.add_argument("mcap", metavar="BAG", help="a bag folder (what record writes) or a .mcap")
    ap.add_argument("--output", help="the .rrd to write (default: BAG.rrd, next to the bag); "
                                     "never the input, never inside the input bag folder")
    ap.add_argument("--serve", action="store_true",
                    help="serve the recording to a viewer on 127.0.0.1 instead of writing it")
    ap.add_argument("--grpc-port", type=int, default=SERVE_GRPC_PORT,
                    help=f"--serve: gRPC port (default {SERVE_GRPC_PORT})")
    ap.add_argument("--web-port", type=int, default=SERVE_WEB_PORT,
                    help=f"--serve: web viewer port (default {SERVE_WEB_PORT})")
    args = ap.parse_args(argv)

    def check_output(src, out):
        """Refuse (ReplayError) an output that is the input, lies in the input bag folder, is
        an MCAP recording, a directory, or cannot be written."""
        if os.path.isdir(out):
            raise ReplayError(f"--output {out} is a directory; give a .rrd file name")
        real_out, real_src = os.path.realpath(out), os.path.realpath(src)
        if os.path.isdir(src):
            if real_out == real_src or real_out.startswith(real_src.rstrip(os.sep) + os.sep):
                raise ReplayError(f"--output {out} is inside the input bag folder {src}; "
                                  f"write the .rrd elsewhere")
        elif real_out == real_src or (os.path.exists(src) and os.path.exists(out)
                                      and os.path.samefile(src, out)):
            raise ReplayError(f"--output {out} is the input; replay never writes over its "
                              f"input")
        if os.path.isfile(out):
            with open(out, "rb") as fh:
                if fh.read(8) == b"\x89MCAP0\r\n":
                    raise ReplayError(f"--output {out} is an MCAP recording; replay does not "
                                      f"write over recordings")
        parent = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(parent):
            raise ReplayError(f"--output {out}: no directory {parent}")
        existed = os.path.lexists(out)
        try:  # (as root, os.access says yes to nearly everything: try it)
            with open(out, "ab"):
                pass
        except OSError as exc:
            raise ReplayError(f"--output {out}: cannot write ({exc.strerror})") from None
        if not existed:
            os.remove(out)

    out, converting = None, False
    try:
        if args.output is not None:
            out = args.output
        elif not args.serve:
            out = (args.mcap.rstrip(os.sep) if os.path.isdir(args.mcap)
                   else os.path.splitext(args.mcap)[0]) + ".rrd"
        if out is not None:
            check_output(args.mcap, out)
        converting = out is not None
        if args.serve:
            return serve(args.mcap, out, args.grpc_port, args.web_port)
        count, warning = mcap_to_rrd(args.mcap, out)
    except ReplayError as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        signum = caught[-1] if caught else signal.SIGINT
        if converting:
            try:
                os.remove(out)  # half written
            except OSError:
                pass
        print(f"replay: interrupted by {signal.Signals(signum).name}"
              + (f"; {out} not written" if converting else ""), file=sys.stderr)
        return 128 + signum
    if warning:
        print(f"replay: warning: {warning}", file=sys.stderr)
    print(f"replay: {count} states -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
