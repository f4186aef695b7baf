"""Live Rerun view of the glide: ``ros2 run snake_glider_sim rerun_view [where]``.

Subscribes to ``state`` (snake_glider_msgs/ChainState; relative, so a namespace moves it) and
``heading_status`` (snake_glider_msgs/HeadingStatus, when the heading controller runs: its goal
and error) and logs every state to Rerun as ``replay`` does, with the same blueprint (a 3D
view following the chain, a world view, the plots), on the sim-time timeline ``sim_time``.
Where to:

    rerun_view                      # spawn the native viewer (needs a display; if one already
                                    # listens on --grpc-port, log to it)
    rerun_view --serve              # serve the web viewer on 127.0.0.1 (--web-port 9090,
                                    # --grpc-port 9876); open http://127.0.0.1:9090
    rerun_view --connect URL        # a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy
    rerun_view --save FILE.rrd      # a file (headless; one file per recording, see below)

When time goes back (the simulator was reset or restarted) or n_links changes, the view starts
a new recording (the viewer lists each; with --save the k-th goes to FILE_<k>.rrd), so nothing
of one glide is drawn over another. Every rerun binary it starts has its analytics off
(nodes/rerun_env.py, and CI=1) and binds 127.0.0.1. ``--no-forces`` leaves out the lift/drag
arrows.
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from snake_glider_sim.ros import cdr, names, runtime
from snake_glider_sim.ros.rerun_env import BIND, check_free, check_ports, rerun_binary

APP_ID = "snake_glider_live"
GRPC_PORT, WEB_PORT = 9876, 9090
#: Reliable and deep, as the recorder: a burst of a lockstep run is logged in full.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: Seconds a started rerun binary gets to open its gRPC port.
SERVER_START_TIMEOUT_S = 20.0
#: Seconds between checks that the viewer's gRPC port listens (nothing is sent to a port
#: where nothing listens: the rerun SDK would block for seconds in connect and for ever in a
#: flush), and how long one check may take.
PROBE_PERIOD_S, PROBE_TIMEOUT_S = 1.0, 0.3
#: Seconds the last states get to reach the viewer when a recording ends.
FLUSH_TIMEOUT_S = 2.0


#: The servers this process started (own process groups); stopped however it ends.
_SERVERS = []


def _stop_servers():
    from snake_glider_sim.ros.processes import stop_group

    while _SERVERS:
        stop_group(_SERVERS.pop(), (5.0, 3.0))


class ViewError(ValueError):
    """Bad arguments or no viewer to log to; the message says why (one line)."""


def _port_open(port):
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((BIND, port)) == 0


def _check_free(opt, port):
    check_free(opt, port, ViewError)


def endpoint(url):
    """(host, port) of a Rerun gRPC URL; raises ViewError."""
    from urllib.parse import urlsplit

    from snake_glider_sim.ros.bag import quote

    try:
        parts = urlsplit(url)
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise ViewError(f"--connect {quote(url)}: {exc}") from None
    if not host:
        raise ViewError(f"--connect {quote(url)}: no host in the URL")
    if port is None:
        port = 80 if parts.scheme == "rerun+http" else 443
    return host, port


def _reachable(host, port, timeout=PROBE_TIMEOUT_S):
    """Whether something accepts a TCP connection on host:port (a refused or silent port:
    no), and why not."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True, ""
    except OSError as exc:
        return False, exc.strerror or "timed out"


def parse_args(argv):
    """(options) from the non-ROS arguments; raises ViewError."""
    ap = argparse.ArgumentParser(prog="rerun_view", description="Live Rerun view of the glide")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--save", metavar="FILE.rrd", help="write the recording(s) to a file")
    where.add_argument("--serve", action="store_true",
                       help=f"serve the web viewer on {BIND} (--web-port, --grpc-port)")
    where.add_argument("--connect", metavar="URL",
                       help="log to a running viewer (rerun+http://HOST:PORT/proxy)")
    ap.add_argument("--grpc-port", type=int, default=GRPC_PORT,
                    help=f"gRPC port of a served or spawned viewer (default {GRPC_PORT})")
    ap.add_argument("--web-port", type=int, default=WEB_PORT,
                    help=f"--serve: web viewer port (default {WEB_PORT})")
    ap.add_argument("--no-forces", action="store_true", help="no lift/drag arrows")

    def error(message):
        raise ViewError(message)
    ap.error = error
    args = ap.parse_args(argv)
    check_ports({"--grpc-port": args.grpc_port}, ViewError)
    check_ports({"--web-port": args.web_port}, ViewError)
    if args.serve:
        check_ports({"--grpc-port": args.grpc_port, "--web-port": args.web_port}, ViewError)
    if args.save is not None:
        if not args.save.endswith(".rrd"):
            raise ViewError(f"--save {args.save}: give a file name ending in .rrd")
        if os.path.isdir(args.save):
            raise ViewError(f"--save {args.save} is a directory")
        parent = os.path.dirname(os.path.abspath(args.save))
        if not os.path.isdir(parent):
            raise ViewError(f"--save {args.save}: no directory {parent}")
        if not os.access(parent, os.W_OK):
            raise ViewError(f"--save {args.save}: directory {parent} is not writable")
    elif args.connect is not None:
        if not args.connect.startswith(("rerun+http://", "rerun+https://", "rerun://")):
            from snake_glider_sim.ros.bag import quote

            raise ViewError(f"--connect {quote(args.connect)}: a Rerun gRPC URL looks like "
                            f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy")
        endpoint(args.connect)
    elif not args.serve and not (os.environ.get("DISPLAY") or
                                 os.environ.get("WAYLAND_DISPLAY")):
        raise ViewError("no display to spawn the viewer on (DISPLAY unset); use --serve, "
                        "--connect URL or --save FILE.rrd")
    return args


def save_path(path, k):
    """The file of the k-th recording (1-based) of ``--save path``."""
    return path if k == 1 else f"{path[:-4]}_{k}.rrd"


class RerunViewNode(Node):
    def __init__(self, args):
        super().__init__("rerun_view")
        from snake_glider_msgs.msg import ChainState

        self.args = args
        self.rec = None
        self.trail = None
        self.last = None       # (sim time s, n_links) of the last state logged
        self.recordings = 0
        self.logged = 0
        self.server = None
        self.url = None
        self.viewer_up = None   # whether the viewer's port listened at the last check
        self.not_drawn = 0      # states that came while no viewer listened
        self.undelivered = False  # a recording ended with states the viewer did not take
        # (the subscription first: once a server runs, nothing slow or failing comes after)
        self.create_subscription(ChainState, names.STATE_TOPIC,
                                 runtime.guarded(self, self._on_state), STATE_QOS)
        from snake_glider_msgs.msg import HeadingStatus

        from snake_glider_sim.ros.rerun_layout import HEADING_STATUS_TOPIC

        # the heading controller's goal and error, when one runs (rerun_log.log_heading_status)
        self.create_subscription(HeadingStatus, HEADING_STATUS_TOPIC,
                                 runtime.guarded(self, self._on_heading_status), STATE_QOS)
        if args.serve:
            _check_free("--grpc-port", args.grpc_port)
            _check_free("--web-port", args.web_port)
            self.server = self._start_rerun(
                ["--serve-web", "--bind", BIND, "--port", str(args.grpc_port),
                 "--web-viewer-port", str(args.web_port)], own_group=True)
            self.url = f"rerun+http://{BIND}:{args.grpc_port}/proxy"
            where = f"web viewer on http://{BIND}:{args.web_port} (gRPC {self.url})"
        elif args.connect:
            self.url = args.connect
            where = self.url
        elif args.save:
            where = args.save
        else:  # spawn the native viewer, or use the one already there
            self.url = f"rerun+http://{BIND}:{args.grpc_port}/proxy"
            if _port_open(args.grpc_port):
                where = f"the viewer already on {self.url}"
            else:
                # Its own session: the window is the user's and stays open after the node.
                self._start_rerun(["--bind", BIND, "--port", str(args.grpc_port)],
                                  own_group=False)
                where = f"a native viewer ({self.url})"
        self.get_logger().info(f"logging {self.resolve_topic_name(names.STATE_TOPIC)} to "
                               f"{where}")
        if self.url is not None:
            self.endpoint = endpoint(self.url)
            self.get_logger().info(f"connecting to {self.url}")
            self._probe()
            self.create_timer(PROBE_PERIOD_S, runtime.guarded(self, self._probe))

    def _probe(self):
        """Check that the viewer listens; say so when that changes. A viewer that went away
        (its window closed) ends the recording: the next state after it is back starts a new
        one."""
        up, why = _reachable(*self.endpoint)
        if up == self.viewer_up:
            return
        host, port = self.endpoint
        if up:
            self.get_logger().info(f"connected: a viewer listens on {host}:{port}")
        elif self.viewer_up is None:
            self.get_logger().warning(
                f"nothing listens on {host}:{port} ({why}); still connecting (checked every "
                f"{PROBE_PERIOD_S:g} s): states are not drawn until a viewer is there")
        else:
            self.get_logger().warning(
                f"the viewer on {host}:{port} is gone ({why}); its recording ended, "
                f"reconnecting (checked every {PROBE_PERIOD_S:g} s)")
            self._end_recording()
        self.viewer_up = up

    def _start_rerun(self, opts, own_group):
        from snake_glider_sim.ros.processes import die_with_parent
        from snake_glider_sim.ros.rerun_env import analytics_off_env

        env = analytics_off_env(dict(os.environ, CI="1"))  # analytics off (rerun_env)
        # A server of ours: its own group, stopped with the node (SIGTERM from the kernel even
        # if the node is SIGKILLed). The native viewer: its own session, the user's window.
        kwargs = ({"process_group": 0, "preexec_fn": die_with_parent()} if own_group
                  else {"start_new_session": True})
        p = subprocess.Popen([rerun_binary(), *opts], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                             **kwargs)
        if own_group:
            _SERVERS.append(p)
        try:
            deadline = time.monotonic() + SERVER_START_TIMEOUT_S
            while not _port_open(self.args.grpc_port):
                if p.poll() is not None:
                    raise ViewError(f"the rerun viewer exited with code {p.returncode} at "
                                    f"start-up")
                if time.monotonic() > deadline:
                    raise ViewError(f"the rerun viewer did not open {BIND}:"
                                    f"{self.args.grpc_port} within "
                                    f"{SERVER_START_TIMEOUT_S:g} s")
                time.sleep(0.1)
        except BaseException:  # (a Ctrl-C too): a server of ours is not left behind
            _stop_servers()
            raise
        return p

    def _new_recording(self, msg):
        import rerun as rr

        from snake_glider_sim.ros import rerun_layout, rerun_log
        self._end_recording()
        self.recordings += 1
        rec = rr.RecordingStream(APP_ID)
        if self.args.save:
            rec.save(save_path(self.args.save, self.recordings))
        else:
            rec.connect_grpc(self.url)
        rec.send_recording_name(f"live {self.recordings}: n = {msg.n_links}, "
                                f"from t = {cdr.msg_to_time(msg.header.stamp):.2f} s")
        rerun_layout.send_blueprint(rec)  # (a live stream: the viewer follows the newest data)
        self.rec, self.trail = rec, rerun_log.Trail()
        self.get_logger().info(f"recording {self.recordings} (n_links {msg.n_links})")

    def _end_recording(self):
        """Flush (a viewer: for at most FLUSH_TIMEOUT_S, one that is gone takes nothing) and
        let go of the recording; never raises (a closed viewer is no error of the node)."""
        if self.rec is None:
            return
        rec, self.rec = self.rec, None
        try:
            # (a file, --save, takes everything however long that takes)
            rec.flush(**({"timeout_sec": FLUSH_TIMEOUT_S} if self.url is not None else {}))
        except Exception:  # noqa: BLE001  (the SDK says why only in words)
            self.undelivered = True
        try:
            rec.disconnect()
        except Exception:  # noqa: BLE001
            self.undelivered = True

    def _on_state(self, msg):
        from snake_glider_sim.ros import rerun_log
        from snake_glider_sim.ros.bag import valid_chain_state

        if not valid_chain_state(msg):
            self.get_logger().warning("state that is not a consistent, finite ChainState "
                                      "(arrays of n_links, positions within bounds, plain "
                                      "joint names) ignored", throttle_duration_sec=5.0)
            return
        if self.url is not None and not self.viewer_up:
            self.not_drawn += 1
            if self.not_drawn == 1:
                self.get_logger().info(f"first state received; no viewer on {self.url} yet: "
                                       f"not drawn until one listens")
            return
        t = cdr.msg_to_time(msg.header.stamp)
        if self.rec is None or t < self.last[0] - 1e-9 or msg.n_links != self.last[1]:
            self._new_recording(msg)
        self.last = (t, msg.n_links)
        rerun_log.log_state(self.rec, msg, self.trail, forces=not self.args.no_forces)
        self.logged += 1

    def _on_heading_status(self, msg):
        import math

        from snake_glider_sim.ros import rerun_log

        if self.rec is None or not all(math.isfinite(v) for v in (
                msg.goal_heading, msg.heading_error)):
            return  # (before the first state, or a status no viewer can draw)
        rerun_log.log_heading_status(self.rec, msg, self.trail.heading)

    def close(self):
        self._end_recording()
        _stop_servers()
        self.server = None
        extra = ""
        if self.not_drawn:
            extra += f"; {self.not_drawn} states not drawn (no viewer on {self.url})"
        if self.undelivered:
            extra += "; the viewer was gone, its last states may not have reached it"
        print(f"rerun_view: logged {self.logged} states in {self.recordings} recording(s)"
              f"{extra}", flush=True)


def main(argv=None):
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    # (before the rerun SDK is imported) no usage analytics; and none of the SDK's own
    # (Rust) log lines, multi-line and repeated while a viewer is away: the node says what
    # happens itself, in one line each (set RUST_LOG to see them).
    os.environ.setdefault("RERUN_ANALYTICS", "0")
    os.environ.setdefault("RUST_LOG", "off")
    try:
        args = parse_args(remove_ros_args(argv)[1:])
    except ViewError as exc:
        print(f"rerun_view: error: {exc}", file=sys.stderr)
        return 2
    try:
        return runtime.run_node(lambda: RerunViewNode(args), argv)
    except KeyboardInterrupt:  # a stop signal while the node was being built
        print("rerun_view: interrupted during start-up", file=sys.stderr)
        return 130
    finally:
        _stop_servers()


if __name__ == "__main__":
    sys.exit(main())
