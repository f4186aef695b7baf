"""Pictures of a replay in the Rerun web viewer, for the README (``make screenshots``).

    .venv/bin/python tools/screenshots.py [--bag bags/example/lqr_n3_3s] [--out docs/screenshots]

For each shot it writes a Rerun recording of the bag's states up to the shot's sim time
(``rerun_log.log_states``, so exactly what ``replay`` logs, with the shot's layout), serves it
with the rerun binary on 127.0.0.1 (``rerun --serve-web``), opens the web viewer in headless
Chromium (Debian's ``/usr/bin/chromium``, driven by Playwright; WebGL rendered in software by
SwiftShader), waits until the chain is drawn and saves a PNG. The check that the chain is
visible: enough chain-coloured pixels (the links' dorsal orange, ventral cream, sides brown)
inside the follow view (for the robot model shot: its URDF colours, orange and green); a shot
without them fails the script (exit 1).

Needs Chromium and Playwright (not part of ``make setup``):
    apt-get install -y chromium
    .venv/bin/pip install -r requirements-screenshots.txt
No browser is downloaded: Playwright drives the system Chromium. Analytics of the rerun
binary are off (CI=1, and XDG config/data dirs under build/rerun_home where
'rerun analytics disable' was run).
"""
from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--ignore-gpu-blocklist", "--no-sandbox"]
VIEWPORT = {"width": 1600, "height": 1000}
#: (file name, sim time s, layout, region of the follow view as fractions x0, y0, x1, y1)
SHOTS = [
    ("follow_t0.5s.png", 0.5, "follow", (0.05, 0.05, 0.95, 0.95)),
    ("follow_t1.5s.png", 1.5, "follow", (0.05, 0.05, 0.95, 0.95)),
    ("follow_t3.0s.png", 3.0, "follow", (0.05, 0.05, 0.95, 0.95)),
    ("layout_t2.0s.png", 2.0, "layout", (0.02, 0.08, 0.58, 0.55)),
    ("robot_t1.5s.png", 1.5, "robot", (0.05, 0.05, 0.95, 0.95)),
]
#: Fraction of the follow view's pixels that must be chain-coloured.
MIN_CHAIN_FRACTION = 0.002
LOAD_TIMEOUT_S = 180.0


def chain_fraction(png, region, robot=False):
    """Fraction of the pixels of ``region`` (fractions of the image) that have the chain's
    colours: warm (red > green > blue), clearly saturated, not dark: the lit and shaded
    dorsal orange, ventral cream and brown sides of the links (the plots, grid, trail and
    background are grey, blue, green or dark). With ``robot``, the URDF's colours
    (robot_description: an orange head link, green body links): warm or clearly green."""
    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    h, w, _ = img.shape
    x0, y0, x1, y1 = region
    sub = img[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)]
    r, g, b = sub[..., 0], sub[..., 1], sub[..., 2]
    warm = (r > g) & (g > b) & (r - b > 50) & (r > 90)
    if robot:
        warm |= (g > r + 30) & (g > b + 20) & (g > 80)
    return float(warm.mean())


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rerun_env():
    """Analytics off: XDG dirs where 'rerun analytics disable' was run (nodes/rerun_env.py,
    under build/ here), and CI=1."""
    from snake_glider_sim.ros.rerun_env import analytics_off_env

    return analytics_off_env(dict(os.environ, CI="1", SNAKE_GLIDER_RERUN_HOME=os.path.join(
        REPO, "build", "rerun_home")))


def write_rrd(states, t_s, layout, path, descriptions=()):
    import rerun as rr
    import rerun.blueprint as rrb

    from snake_glider_sim.ros import rerun_layout, rerun_log
    upto = [m for m in states if m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            <= t_s + 1e-9]
    panels = [rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed")]
    if layout in ("follow", "robot"):
        view = rerun_layout.follow_view() if layout == "follow" else rerun_layout.robot_view()
        bp = rrb.Blueprint(view, *panels,
                           rrb.TimePanel(state="collapsed", play_state="following"))
    else:
        bp = rerun_layout.blueprint(*panels, rrb.TimePanel(state="collapsed", play_state="following"))
    rec = rr.RecordingStream("snake_glider_replay")
    rec.save(path)
    rerun_log.log_states(rec, upto, bp, descriptions=list(descriptions))
    rec.flush()
    rec.disconnect()
    return len(upto)


def shoot(browser, rrd, png, region, log, robot=False):
    """Serve ``rrd``, open the web viewer, wait for the chain, save ``png``; returns the
    chain-pixel fraction of the follow view."""
    from snake_glider_sim.ros.processes import stop_group
    from snake_glider_sim.ros.rerun_env import rerun_binary

    grpc, web = free_port(), free_port()
    cmd = [rerun_binary(), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc),
           "--web-viewer-port", str(web), rrd]
    server = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log,
                              stderr=subprocess.STDOUT, env=rerun_env(), process_group=0)
    try:
        url = (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}"
               f"%2Fproxy")
        page = browser.new_page(viewport=VIEWPORT)
        try:
            deadline = time.monotonic() + LOAD_TIMEOUT_S
            while True:
                try:
                    page.goto(url, timeout=60000)
                    break
                except Exception:  # the server still starting
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(1.0)
            frac = 0.0
            seen = 0
            while time.monotonic() < deadline:
                time.sleep(5.0)
                page.screenshot(path=png)
                frac = chain_fraction(png, region, robot)
                if frac >= MIN_CHAIN_FRACTION:
                    seen += 1
                    if seen >= 2:  # drawn, and settled for one more round
                        break
            return frac
        finally:
            page.close()
    finally:
        stop_group(server, (5.0, 3.0))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", default=os.path.join(REPO, "bags", "example", "lqr_n3_3s"))
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "screenshots"))
    ap.add_argument("--only", action="append", metavar="NAME",
                    help="take only this shot (a file name of SHOTS; repeatable)")
    args = ap.parse_args(argv)
    shots = [s for s in SHOTS if not args.only or s[0] in args.only]
    if not shots:
        print(f"screenshots: error: no shot named {args.only}; shots: "
              f"{', '.join(s[0] for s in SHOTS)}", file=sys.stderr)
        return 2
    if not os.access(CHROMIUM, os.X_OK):
        print(f"screenshots: error: no {CHROMIUM}; install it with "
              f"'apt-get install -y chromium'", file=sys.stderr)
        return 2
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("screenshots: error: no playwright; install it with "
              "'.venv/bin/pip install -r requirements-screenshots.txt'", file=sys.stderr)
        return 2
    from snake_glider_sim.ros.bag import ReplayError, read_states
    from snake_glider_sim.ros.rerun_log import robot_descriptions

    try:
        states, _, warnings = read_states(args.bag)
        descriptions = robot_descriptions(args.bag, warnings)
    except ReplayError as exc:
        print(f"screenshots: error: {exc}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix="snake_glider_shots_")
    failed = []
    try:
        with open(os.path.join(tmp, "rerun.log"), "w") as log, sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                        args=CHROMIUM_ARGS)
            try:
                for name, t_s, layout, region in shots:
                    rrd = os.path.join(tmp, name.replace(".png", ".rrd"))
                    n = write_rrd(states, t_s, layout, rrd, descriptions)
                    png = os.path.join(args.out, name)
                    t0 = time.monotonic()
                    frac = shoot(browser, rrd, png, region, log, robot=layout == "robot")
                    ok = frac >= MIN_CHAIN_FRACTION
                    print(f"screenshots: {png}: t = {t_s:g} s ({n} states), {layout}, chain "
                          f"pixels {100 * frac:.2f} % of the follow view "
                          f"({'ok' if ok else 'NOT VISIBLE'}; {time.monotonic() - t0:.0f} s)",
                          flush=True)
                    if not ok:
                        failed.append(png)
            finally:
                browser.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if failed:
        print(f"screenshots: error: the chain is not visible in {', '.join(failed)} (fewer "
              f"than {100 * MIN_CHAIN_FRACTION:g} % chain-coloured pixels)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
