"""Real-time position mode under load, by hand (issue #19, item 6): does the 20-link kinematic
gait fly, and how late do its commands come?

    .venv/bin/python tools/realtime_check.py [--interface joint_trajectory|joint_command]
        [--busy] [--no-viewer] [--duration 20] [--n-links 20]

Runs ``glide --controller kinematic_gait`` in real time (``--real-time-factor 1
--no-lockstep``, markers on) with, beside it, the live Rerun view (``rerun_view --serve``)
open in the web viewer in headless Chromium (software WebGL: the viewer's drawing costs the
cores as a person's viewer would) and, with ``--busy``, an unrelated loop keeping one core
busy. Prints one line: toppled or not, at what time, and the simulator's own count of how
late the commands came (its log: "commands late by ..."), and saves a screenshot of the
viewer at the end (``--screenshot``). Exit 0 when the glide reached its end without a topple.

Needs Chromium and Playwright, as ``tools/screenshots.py`` (not part of ``make setup``).
Timing on a shared machine says what happened on that machine: this is a measurement, not a
test (the suite's ``test_joint_trajectory.py`` checks the mechanism).
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, "tools"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--interface", choices=("joint_trajectory", "joint_command"),
                    default="joint_trajectory")
    ap.add_argument("--busy", action="store_true", help="keep one core busy with a loop")
    ap.add_argument("--no-viewer", action="store_true")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--n-links", type=int, default=20)
    ap.add_argument("--screenshot", default=None, help="PNG of the viewer at the end")
    args = ap.parse_args(argv)

    import screenshots as shots  # (Chromium flags, free ports, analytics-off env)

    from snake_glider_sim.ros.processes import stop_group

    tmp = tempfile.mkdtemp(prefix="snake_glider_rt_")
    domain = 150 + os.getpid() % 50
    env = dict(shots.rerun_env(), ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    started = []
    browser = page = pw = None
    try:
        if args.busy:
            started.append(subprocess.Popen(
                [sys.executable, "-c", "import signal, time\n"
                 "signal.signal(signal.SIGINT, lambda *a: exit(0))\n"
                 "t = time.time()\nwhile time.time() - t < 3600: pass"], process_group=0))
        if not args.no_viewer:
            grpc, web = shots.free_port(), shots.free_port()
            viewer_log = open(os.path.join(tmp, "rerun_view.log"), "w")
            started.append(subprocess.Popen(
                [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_sim",
                 "rerun_view", "--serve", "--grpc-port", str(grpc), "--web-port", str(web)],
                env=env, cwd=REPO, stdout=viewer_log, stderr=subprocess.STDOUT,
                process_group=0))
            from playwright.sync_api import sync_playwright

            pw = sync_playwright().start()
            browser = pw.chromium.launch(executable_path=shots.CHROMIUM, headless=True,
                                         args=shots.CHROMIUM_ARGS)
            page = browser.new_page(viewport=shots.VIEWPORT)
            url = (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}"
                   "%2Fproxy")
            deadline = time.monotonic() + 120
            while True:
                try:
                    page.goto(url, timeout=30000)
                    break
                except Exception:  # noqa: BLE001  (the server still starting)
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(1.0)
        out = os.path.join(tmp, "bag")
        glide = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_sim",
                 "glide", "--controller", "kinematic_gait", "--n-links", str(args.n_links),
                 "--duration", str(args.duration), "--real-time-factor", "1", "--no-lockstep",
                 "--no-rrd", "--output", out, "--domain-id", str(domain),
                 "--command-interface", args.interface]
        t0 = time.monotonic()
        r = subprocess.run(glide, env=env, cwd=REPO, capture_output=True, text=True)
        wall = time.monotonic() - t0
        text = r.stdout + r.stderr
        status = re.search(r": (\w+) at t = ([\d.]+) s", text)
        sim_log_path = os.path.join(out + "_logs", "sim.log")
        sim_log = open(sim_log_path).read() if os.path.exists(sim_log_path) else ""
        late = re.search(r"commands late by (.*)", sim_log)
        topple = re.search(r"chain toppled at t = ([\d.]+) s", sim_log)
        print(f"realtime_check: n = {args.n_links}, {args.interface}, "
              f"{'viewer' if not args.no_viewer else 'no viewer'}, markers, "
              f"{'one core busy' if args.busy else 'no busy loop'}: "
              f"{'TOPPLED at t = ' + topple.group(1) + ' s' if topple else 'flew'} "
              f"({status.group(1) + ' at t = ' + status.group(2) + ' s' if status else r.returncode}"
              f", {wall:.0f} s wall); commands late by {late.group(1) if late else '?'}",
              flush=True)
        if page is not None and args.screenshot:
            try:
                page.screenshot(path=args.screenshot, timeout=120000)
            except Exception as exc:  # noqa: BLE001  (the measurement stands without it)
                print(f"realtime_check: no screenshot: {type(exc).__name__}", flush=True)
        return 0 if (status and not topple and r.returncode == 0) else 1
    finally:
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
        for p in reversed(started):
            stop_group(p, (5.0, 3.0))
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
