"""The main job: ``ros2 run snake_glider_sim glide`` (what ``make glide`` runs).

Starts the recorder, the markers node (unless --no-markers), the simulator and a controller
as separate processes on one ROS domain (and, with ``--namespace NS`` or ``--ros-args -r
__ns:=NS``, in one namespace), runs the glide for ``--duration`` seconds of sim time, stops
them (SIGINT, sim first, recorder last), converts the bag to a Rerun recording and prints a
summary.

glide owns what it starts: every child runs in its own process group and gets SIGTERM from the
kernel if glide dies; SIGINT, SIGTERM or SIGHUP to glide at any moment (start-up, spawning,
importing rclpy, the glide, the .rrd conversion) stops every child (SIGINT, then SIGTERM, then
SIGKILL, each after a timeout; a second signal skips to the next step), and glide exits with one
line and 128 + the signal number (130 for SIGINT, 143 for SIGTERM), no traceback.

Domain: ``--domain-id``, else ``ROS_DOMAIN_ID``, else a private one (pid % 200 + 1); the
summary says which. Output: a rosbag2 bag folder (default ``bags/glide_<controller>_n<N>_<time>
_<pid>``, never an existing one), the Rerun recording next to it (``<folder>.rrd``) and the
processes' logs in ``<folder>_logs``.

The stages of a glide, as a library: :mod:`snake_glider_sim.ros.glide_run`.
"""
from __future__ import annotations

# Only the standard library here: main() installs the signal handlers first thing, and the
# modules it imports before that must load fast.
import argparse
import os
import re
import signal
import sys

from snake_glider_sim.ros.glide_run import (CONTROLLERS, DEFAULT_STALL_TIMEOUT_S,
                                            DEFAULT_STARTUP_TIMEOUT_S, GAIT_INTERFACES,
                                            HEADING_LAWS, run_glide)
from snake_glider_sim.ros.launch import Interrupted, Signals, normalise_namespace


def _split_ros_args(argv):
    """(glide's own arguments, the namespace of ``--ros-args -r __ns:=NS`` or None)."""
    own, ns, in_ros, i = [], None, False, 0
    while i < len(argv):
        a = argv[i]
        if a == "--ros-args":
            in_ros = True
        elif in_ros and a == "--":
            in_ros = False
        elif in_ros:
            rule = argv[i + 1] if a in ("-r", "--remap") and i + 1 < len(argv) else None
            m = re.fullmatch(r"__ns:=(.*)", rule or "")
            if not m:
                raise ValueError(f"--ros-args {a} {rule or ''}".rstrip() + ": glide understands "
                                 "only '-r __ns:=NAMESPACE' (it moves the whole stack)")
            if ns is not None and normalise_namespace(ns) != normalise_namespace(m.group(1)):
                raise ValueError(f"two namespaces given: {ns} and {m.group(1)}")
            ns = m.group(1)
            i += 1
        else:
            own.append(a)
        i += 1
    return own, ns


def _interrupted_line(exc):
    name = signal.Signals(exc.signum).name
    s = exc.summary or {}
    phase = s.get("interrupted_during", "start-up")
    where = f"during {phase}"
    if phase == "the glide" and s.get("final_time_s") is not None:
        where += f" (t = {s['final_time_s']:.2f} s)"
    started = s.get("started") or []
    if not started:
        return f"glide: interrupted by {name} {where}; nothing was started"
    codes = s.get("exit_codes") or {}
    done = ", ".join(f"{n} ({codes.get(n)})" for n in reversed(started))
    rec = s.get("recorded")
    bag = (f"bag {s['bag']} ({rec} messages)" if rec is not None
           else f"no finished bag at {s['bag']}")
    rrd = (f"; no .rrd (replay {s['bag']} writes it)" if phase == "writing the .rrd" else "")
    return (f"glide: interrupted by {name} {where}; stopped {done}; {bag}{rrd}; "
            f"logs in {s.get('logs')}")


def main(argv=None):
    signals = Signals()
    signals.install()  # before anything is started
    try:
        return _main(argv if argv is not None else sys.argv[1:], signals)
    except Interrupted as exc:
        with signals.deferred(raise_after=False):
            print(_interrupted_line(exc), file=sys.stderr, flush=True)
        return 128 + exc.signum


def _main(argv, signals):
    ap = argparse.ArgumentParser(
        description="Glide: sim + controller + recorder as ROS 2 processes",
        epilog="Also: --ros-args -r __ns:=NS (the same as --namespace NS).")
    ap.add_argument("--controller", choices=CONTROLLERS, default="lqr")
    ap.add_argument("--n-links", type=int, default=3)
    ap.add_argument("--duration", type=float, default=15.0, help="sim seconds")
    ap.add_argument("--phi-deg", type=float, default=30.0)
    ap.add_argument("--psi-deg", type=float, default=40.0)
    ap.add_argument("--output", default=None,
                    help="bag folder to write (default bags/glide_<controller>_n<N>_<time>_<pid>)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing --output")
    ap.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    ap.add_argument("--real-time-factor", type=float, default=0.0)
    ap.add_argument("--no-lockstep", action="store_true")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain (default: ROS_DOMAIN_ID, else a private one)")
    ap.add_argument("--namespace", default=None,
                    help="namespace of sim, controller and recorder (/clock stays global)")
    ap.add_argument("--no-markers", action="store_true",
                    help="do not start the markers node (visualization_msgs/MarkerArray on "
                         "markers, for RViz and Foxglove)")
    ap.add_argument("--markers-rate-hz", type=float, default=30.0,
                    help="display rate of the markers, Hz of sim time (default 30)")
    ap.add_argument("--goal-deg", type=float, default=None,
                    help="--controller heading: turn by this many degrees from the heading of "
                         "the initial state (+ left, counter-clockwise seen from above); "
                         "default 0 (hold the initial heading). From the default perturbed "
                         "start the LQR's recovery alone turns the 3-chain by about 24 deg; "
                         "--phi-deg 0 --psi-deg 0 starts at the fixed point's attitude")
    ap.add_argument("--heading-law", choices=HEADING_LAWS, default=None,
                    help="--controller heading: 'undulation' (torque undulation switched by "
                         "the heading error, the paper's proposal; default) or 'yaw_feedback' "
                         "(LQR with a yaw term)")
    ap.add_argument("--gust", action="append", default=[], metavar="PEAK,LENGTH,DIRECTION,START",
                    help="a 1-cosine gust: peak speed m/s, full length m (duration = length / "
                         "9 m/s), direction lateral (horizontal, 90 deg left of the initial "
                         "heading), vertical (up), -lateral, -vertical, or X,Y,Z (inertial, Z "
                         "up; e.g. 3,10,0,1,0,4), start in s of sim time; repeat for more "
                         "(e.g. --gust 3,10,lateral,4)")
    ap.add_argument("--command-interface", choices=GAIT_INTERFACES, default=None,
                    help="--controller kinematic_gait: joint_trajectory (default: the shape "
                         "0.3 s ahead with each state, trajectory_msgs/JointTrajectory) or "
                         "joint_command (one command per state)")
    ap.add_argument("--stall-timeout-s", type=float, default=DEFAULT_STALL_TIMEOUT_S,
                    help="give up when the sim time has not moved for this many wall seconds "
                         f"(a paused sim excepted; default {DEFAULT_STALL_TIMEOUT_S:g}); there "
                         "is no limit on the glide's total wall time")
    ap.add_argument("--startup-timeout-s", type=float, default=DEFAULT_STARTUP_TIMEOUT_S,
                    help="give up when no state came within this many wall seconds of the "
                         f"start (default {DEFAULT_STARTUP_TIMEOUT_S:g}: a fresh install "
                         "compiles the model's kernels first)")
    ap.add_argument("--no-clock", action="store_true",
                    help="the sim does not publish /clock (another sim on the domain does); "
                         "the recorder then stamps with wall time")
    try:
        own, ros_ns = _split_ros_args(list(argv))
    except ValueError as exc:
        print(f"glide: error: {exc}", file=sys.stderr)
        return 2
    args = ap.parse_args(own)
    ns = args.namespace
    try:
        if ns is not None and ros_ns is not None and \
                normalise_namespace(ns) != normalise_namespace(ros_ns):
            raise ValueError(f"--namespace {ns} and --ros-args -r __ns:={ros_ns} disagree")
        s = run_glide(args.controller, args.n_links, args.duration, args.phi_deg, args.psi_deg,
                      args.output, not args.no_rrd, args.domain_id, args.real_time_factor,
                      not args.no_lockstep, namespace=ns if ns is not None else ros_ns,
                      publish_clock=not args.no_clock, overwrite=args.overwrite,
                      signals=signals, markers=not args.no_markers,
                      markers_rate_hz=args.markers_rate_hz, gusts=";".join(args.gust),
                      goal_deg=args.goal_deg, heading_law=args.heading_law,
                      command_interface=args.command_interface,
                      stall_timeout_s=args.stall_timeout_s,
                      startup_timeout_s=args.startup_timeout_s)
    except ValueError as exc:
        print(f"glide: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"glide: error: {exc}", file=sys.stderr)
        return 1
    print(f"glide ({args.controller}, n = {args.n_links}) from phi_i = {args.phi_deg:g}, "
          f"psi_i = {args.psi_deg:g} deg: {s['status']} at t = {s['final_time_s']:.2f} s")
    print(f"  final roll {s['roll_deg']:.2f} deg, pitch {s['pitch_deg']:.2f} deg "
          f"(link 1: phi {s['phi_deg']:.2f}, psi {s['psi_deg']:.2f} deg), heading "
          f"{s['heading_deg']:.1f} deg")
    print(f"  ROS domain {s['domain_id']} ({s['domain_source']}), namespace {s['namespace']}")
    rec = s.get("recorded")
    bag = _shown_path(s["bag"])
    print(f"  bag:   {bag}" + (f"  ({rec} messages)" if rec is not None else ""))
    print(f"  logs:  {_shown_path(s['logs'])}")
    if "rrd" in s:
        rrd = _shown_path(s["rrd"])
        print(f"  Rerun: {rrd}   view: {_command('rerun')} {rrd}")
    print(f"  replay: {_command('ros2')} run snake_glider_sim replay {bag} --output out.rrd")
    if "rrd_error" in s:
        print(f"glide: error: .rrd not written: {s['rrd_error']}", file=sys.stderr)
        return 1
    return 0 if s["status"] not in ("diverged", "failed") else 1


def _shown_path(path):
    """``path`` as the summary prints it: relative to the current directory when it lies
    under it, else absolute (so that every command printed works from here), shell-quoted."""
    import shlex

    full = os.path.abspath(path)
    rel = os.path.relpath(full)
    return shlex.quote(rel if not rel.startswith("..") else full)


def _command(name):
    """The command ``name`` (rerun, ros2) of this environment, the venv's next to this
    Python, as a path that works from here; else the bare name (found on PATH)."""
    here = os.path.join(os.path.dirname(sys.executable), name)
    return _shown_path(here) if os.access(here, os.X_OK) else name


if __name__ == "__main__":
    sys.exit(main())
