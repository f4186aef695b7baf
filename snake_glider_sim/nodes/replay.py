"""Replay a recording into Rerun: ``ros2 run snake_glider_sim replay BAG``.

BAG is a rosbag2 bag folder (what ``record`` writes) or a single .mcap file.

    replay BAG --output out.rrd            # write a Rerun recording (default: BAG.rrd)
    replay FILE.mcap --serve               # serve on 127.0.0.1 (web viewer 9090, gRPC 9876)

Logs, on a sim-time duration timeline ``sim_time``: the chain in 3D (``world/chain`` line
strip of the joints, ``world/head_trail``, the ground ``world/ground``; the links as boxes of
the real chord, the head and the lift/drag arrows in the frame ``world/glider`` that follows
the centre of mass), roll/pitch/yaw (``plots/angles/*``), centre-of-mass
velocity (``plots/com_velocity/*``), joint angles and torques (``plots/joints/*``), angle
of attack per link (``plots/angle_of_attack/*``), the wind (``world/glider/wind``, an arrow at
the centre of mass, and ``plots/wind/*``), the heading (``plots/heading/heading``) and, when the
recording has the heading controller's ``heading_status``, its goal (``world/glider/
heading_goal``, a horizontal arrow from the centre of mass, and ``plots/heading/goal``) and
error (``plots/heading/error``), with a blueprint that lays out the views (``blueprint()``: a
3D view following the chain, a world view, the plots).
With the recording's ``robot_description`` (or, for a recording without one, the model's URDF
for its n), the robot model is drawn as ROS tools draw it: Rerun's URDF loader
logs it under ``robot/``, each state moves its frames (``robot/tf/*``: ``base_link`` in
``world``, every joint at its angle), and a tab beside the follow view shows it.
Bad files (missing, empty, truncated, not MCAP, no snake_glider state) give a one-line error;
chunks whose CRC does not match (or that do not decompress) are skipped and counted in a
warning; states that are not consistent, finite, within bag.MAX_POSITION_M or with plain joint
names are skipped and counted. The output is never the input, never an existing file without
``--overwrite``, never a symbolic link; it appears only once complete (a disk that fills
up: one line, exit 1, nothing left behind).
"""
from __future__ import annotations

import argparse
import os
import sys



from snake_glider_sim.ros.bag import ReplayError, quote
from snake_glider_sim.ros.rrd import OutputError, mcap_to_rrd


#: Where ``--serve`` listens: loopback only; the ports are the defaults of --grpc-port and
#: --web-port.
SERVE_BIND, SERVE_GRPC_PORT, SERVE_WEB_PORT = "127.0.0.1", 9876, 9090  # = rerun_env.BIND
#: Seconds the rerun server gets to exit after SIGINT, then after SIGTERM, before SIGKILL.
SERVE_STOP_TIMEOUTS = (5.0, 3.0)
#: Signals that stop ``replay`` (and the server it started).
SERVE_STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def serve(mcap_path, rrd_path=None, grpc_port=SERVE_GRPC_PORT, web_port=SERVE_WEB_PORT,
          topic=None):
    """Convert, then serve the recording with the rerun viewer binary bound to 127.0.0.1 (the
    Python SDK's server has no bind option), in its own process group. Blocks until SIGINT,
    SIGTERM or SIGHUP, then stops the server and everything in its group and returns 0.
    Raises ReplayError when a port is taken or the server fails."""
    import shutil
    import signal
    import subprocess
    import tempfile
    import time

    from snake_glider_sim.ros.processes import die_with_parent, stop_group

    from snake_glider_sim.ros.rerun_env import (analytics_off_env, check_free, check_ports,
                                                rerun_binary)

    ports = {"--grpc-port": grpc_port, "--web-port": web_port}
    check_ports(ports, ReplayError)
    for opt, port in ports.items():  # before the (slow) conversion: say so at once
        check_free(opt, port, ReplayError)
    tmpdir = None
    if rrd_path is None:
        tmpdir = tempfile.mkdtemp(prefix="snake_glider_serve_")
        rrd_path = os.path.join(tmpdir, "replay.rrd")
    stop, proc = [], None
    previous = {}
    try:
        count, warning = mcap_to_rrd(mcap_path, rrd_path, topic)
        if warning:
            print(f"replay: warning: {one_line(warning)}", file=sys.stderr)
        cmd = [rerun_binary(), "--serve-web", "--bind", SERVE_BIND, "--port", str(grpc_port),
               "--web-viewer-port", str(web_port), rrd_path]
        # From here a stop signal is only noted: the loop below stops the server.
        for name in SERVE_STOP_SIGNALS:
            sig = getattr(signal, name)
            previous[sig] = signal.signal(sig, lambda signum, frame: stop.append(signum))
        # (its own group; killed by the kernel if replay itself is SIGKILLed)
        proc = subprocess.Popen(cmd, env=analytics_off_env(), stdin=subprocess.DEVNULL,
                                process_group=0, preexec_fn=die_with_parent())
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


#: Longest error or warning line replay prints, characters (names in it are quoted shorter,
#: bag.quote; this bounds what a recording full of damage can add up to).
MAX_MESSAGE_CHARS = 2000


def one_line(text, limit=MAX_MESSAGE_CHARS):
    """``text`` on one line, at most ``limit`` characters (the rest counted)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else \
        f"{text[:limit]}... ({len(text) - limit} more characters)"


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
                                     "never the input, never inside the input bag folder, "
                                     "never through a symbolic link")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an existing --output .rrd (it is replaced only once the new "
                         "one is complete)")
    ap.add_argument("--topic", default=None,
                    help="the state topic (default: the one named 'state', any namespace)")
    ap.add_argument("--serve", action="store_true",
                    help="serve the recording to a viewer on 127.0.0.1 instead of writing it")
    ap.add_argument("--grpc-port", type=int, default=SERVE_GRPC_PORT,
                    help=f"--serve: gRPC port (default {SERVE_GRPC_PORT})")
    ap.add_argument("--web-port", type=int, default=SERVE_WEB_PORT,
                    help=f"--serve: web viewer port (default {SERVE_WEB_PORT})")
    args = ap.parse_args(argv)

    def check_output(src, out, overwrite):
        """Refuse (ReplayError) an output that is the input, lies in the input bag folder, is
        an MCAP recording, a directory, a symbolic link, exists (without ``overwrite``), is
        not a regular file, or cannot be written."""
        shown = quote(out, 200)
        if os.path.isdir(out) and not os.path.islink(out):
            raise ReplayError(f"--output {shown} is a directory; give a .rrd file name")
        real_out, real_src = os.path.realpath(out), os.path.realpath(src)
        if os.path.isdir(src):
            if real_out == real_src or real_out.startswith(real_src.rstrip(os.sep) + os.sep):
                raise ReplayError(f"--output {shown} is inside the input bag folder "
                                  f"{quote(src, 200)}; write the .rrd elsewhere")
        elif real_out == real_src or (os.path.exists(src) and os.path.exists(out)
                                      and os.path.samefile(src, out)):
            raise ReplayError(f"--output {shown} is the input; replay never writes over its "
                              f"input")
        if os.path.isfile(out):
            try:
                with open(out, "rb") as fh:
                    magic = fh.read(8)
            except OSError:
                magic = b""
            if magic == b"\x89MCAP0\r\n":
                raise ReplayError(f"--output {shown} is an MCAP recording; replay does not "
                                  f"write over recordings")
        # As glide and record: nothing is written over without --overwrite, and never
        # through a symbolic link (that could land anywhere), --overwrite or not.
        if os.path.islink(out):
            raise ReplayError(f"--output {shown} is a symbolic link; replay does not write "
                              f"through one (give the file itself or another name)")
        if os.path.lexists(out):
            if not overwrite:
                raise ReplayError(f"--output {shown} exists; choose another name or pass "
                                  f"--overwrite")
            if not os.path.isfile(out):
                raise ReplayError(f"--output {shown} is not a regular file; replay writes "
                                  f"only .rrd files")
        parent = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(parent):
            raise ReplayError(f"--output {shown}: no directory {quote(parent, 200)}")
        existed = os.path.lexists(out)
        try:  # (as root, os.access says yes to nearly everything: try it)
            with open(out, "ab"):
                pass
        except OSError as exc:
            raise ReplayError(f"--output {shown}: cannot write ({exc.strerror})") from None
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
            check_output(args.mcap, out, args.overwrite)
        converting = out is not None
        if args.serve:
            return serve(args.mcap, out, args.grpc_port, args.web_port, args.topic)
        count, warning = mcap_to_rrd(args.mcap, out, args.topic)
    except ReplayError as exc:
        print(f"replay: error: {one_line(exc)}", file=sys.stderr)
        return 1 if isinstance(exc, OutputError) else 2
    except KeyboardInterrupt:
        signum = caught[-1] if caught else signal.SIGINT
        # (mcap_to_rrd removed its partial file; an existing output is left as it was)
        print(f"replay: interrupted by {signal.Signals(signum).name}"
              + (f"; {quote(out, 200)} not written" if converting else ""), file=sys.stderr)
        return 128 + signum
    if warning:
        print(f"replay: warning: {one_line(warning)}", file=sys.stderr)
    print(f"replay: {count} states -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
