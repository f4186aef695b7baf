"""Stack benchmark: the ROS 2 stack against the speed of its physics. Not a test: prints.

    make bench        (runs bench_model.py, then this)
    .venv/bin/python benchmarks/bench_stack.py [--quick]

Prints, in one run on this machine, side by side:
  * lockstep (as fast as possible) real-time factor (RTF: sim seconds per wall second) of
    ``glide`` for n = 3 (LQR) and n = 20 (kinematic gait), recorder on, and the same stack
    (sim + controller) with the recorder off; measured by the simulator over its periods
    (between consecutive steps, start-up excluded), and glide's total wall time;
  * the library alone on the same trajectory: the compiled Dormand-Prince integrator
    (simulate), and the simulator's own fixed-step integration (rk4_period, 100 Hz, 1 ms RK4
    steps) called from a Python loop: the RTF the node's physics would allow;
  * a bare rclpy round trip between two processes (a state-sized message there and back,
    raw bytes, the executor the nodes use): the floor of one lockstep period;
  * the breakdown of the simulator's period (integrate, build the message numbers and bytes,
    publish, deserialise and check the command, and the rest: waiting for the command while
    the controller and the recorder run, and the executor);
  * real-time mode (real_time_factor 1) at 1 kHz for n = 3 with LQR flying the chain and the
    recorder on: states per wall second, lost states (MCAP count and step gaps), period jitter
    p50 / p99;
  * time from glide's start to the first state.
"""
import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
OUT = os.path.join(REPO, "build", "bench_stack")
TIMING = re.compile(r"timing over (\d+) periods, mean us per period: integrate ([\d.]+), "
                    r"build ([\d.]+), publish ([\d.]+), command ([\d.]+), rest ([-\d.]+) .*?"
                    r"period mean ([\d.]+) us, p50 (\d+) us, p99 (\d+) us, max (\d+) us")


def env_for(domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTDDS_DEFAULT_PROFILES_FILE=os.path.join(REPO, "snake_glider_sim", "data",
                                                          "fastdds_localhost.xml"),
               ROS_LOG_DIR=os.path.join(REPO, "build", "ros_log"), RERUN_ANALYTICS="0", CI="1")
    return env


def launch(package, exe, params, log, domain):
    cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", package, exe,
           "--ros-args"] + sum((["-p", f"{k}:={v}"] for k, v in params.items()), [])
    return subprocess.Popen(cmd, env=env_for(domain), cwd=REPO, stdout=open(log, "w"),
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def stop_all(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def wait_for(path, text, timeout):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if text in open(path, errors="replace").read():
            return True
        time.sleep(0.1)
    return False


def timing_of(log_text):
    m = TIMING.findall(log_text)
    if not m:
        return None
    v = [float(a) for a in m[-1]]
    return dict(periods=int(v[0]), integrate=v[1], build=v[2], publish=v[3], command=v[4],
                rest=v[5], period=v[6], p50=v[7], p99=v[8], max=v[9])


def first_state_wall(log_text):
    """Epoch seconds of the sim's 'first state published' log line."""
    m = re.search(r"\[INFO\] \[(\d+\.\d+)\] \[[^\]]*sim\]: first state published", log_text)
    return float(m.group(1)) if m else None


# ---------------------------------------------------------------------------- CPU per process
class CpuSampler:
    """Samples, every ``every_s``, the CPU time (user + system) of this process and of every
    child process it started (the nodes), by name; ``per_period`` gives the CPU each spent
    between two wall times (epoch s), e.g. the first state and the end of the run."""

    TICK = os.sysconf("SC_CLK_TCK")

    def __init__(self, every_s=0.1):
        import threading

        self.samples = []  # (epoch s, {name: cpu s})
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(every_s,), daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def _name(self, pid):
        try:
            args = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
        except OSError:
            return None
        args = [a.decode(errors="replace") for a in args if a]
        if "--ros-args" in args:  # ... run <package> <exe> --ros-args ... / lib/<pkg>/<exe>
            exe = args[args.index("--ros-args") - 1]
            return os.path.basename(exe)
        return None

    def _cpu(self, pid):
        try:
            fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        except OSError:
            return None
        return (int(fields[11]) + int(fields[12])) / self.TICK, int(fields[1])

    def _run(self, every_s):
        me = os.getpid()
        nodes = {}  # pid -> node name: this process's children that run a node
        next_scan = 0.0
        while not self._stop.is_set():
            now = time.time()
            if now >= next_scan:
                # (new children: a walk over /proc, ~100 entries, once a second; every 0.1 s
                # it cost the sampled run a few per cent of a core)
                next_scan = now + 1.0
                for name in os.listdir("/proc"):
                    if name.isdigit() and int(name) not in nodes:
                        got = self._cpu(int(name))
                        exe = self._name(int(name)) if got and got[1] == me else None
                        if exe:
                            nodes[int(name)] = exe
            cpu = {"this process (glide's monitor)": sum(os.times()[:2])}
            for pid, exe in nodes.items():
                got = self._cpu(pid)
                if got is not None:
                    cpu[exe] = cpu.get(exe, 0.0) + got[0]
            self.samples.append((now, cpu))
            self._stop.wait(every_s)

    def per_period(self, t0, t1, periods):
        """{name: CPU us per period} between epoch times t0 and t1 (nearest samples)."""
        if not self.samples or t0 is None or t1 is None or periods <= 0:
            return {}
        a = min(self.samples, key=lambda s: abs(s[0] - t0))[1]
        b = min(self.samples, key=lambda s: abs(s[0] - t1))[1]
        return {k: (b[k] - a.get(k, 0.0)) / periods * 1e6 for k in b if k in a}


def run_window(log_text):
    """Epoch seconds of the sim's first state and of its 'run complete' line."""
    m = re.search(r"\[INFO\] \[(\d+\.\d+)\] \[[^\]]*sim\]: run complete", log_text)
    return first_state_wall(log_text), (float(m.group(1)) if m else None)


# ---------------------------------------------------------------------------- runs
CASES = {  # name: (controller, n_links, sim seconds, sim params)
    "n3_lqr": ("lqr", 3, 20.0, {}),
    "n20_gait": ("kinematic_gait", 20, 10.0, {"n_links": 20, "command_mode": "position",
                                              "initial_condition": "passive"}),
}


def glide_case(name, quick):
    """glide (run_glide: record + controller + sim + glide's monitor), lockstep."""
    from snake_glider_sim.ros.glide_run import run_glide

    controller, n, duration, _ = CASES[name]
    duration = duration / 4 if quick else duration
    out = os.path.join(OUT, f"glide_{name}")
    for path in (out, out + "_logs"):
        shutil.rmtree(path, ignore_errors=True)
    t0_epoch, t0 = time.time(), time.monotonic()
    with CpuSampler() as cpu:
        s = run_glide(controller, n, duration, output=out, rrd=False, domain_id=171, quiet=True)
    wall = time.monotonic() - t0
    text = open(os.path.join(out + "_logs", "sim.log")).read()
    timing = timing_of(text)
    cpu_us = cpu.per_period(*run_window(text), timing["periods"] if timing else 0)
    first = first_state_wall(text)
    # Start-up timeline: each process's first log line (the sim's and a controller's are
    # written when the node is built and its law ready), relative to glide's start.
    ready = {}
    for log in sorted(os.listdir(out + "_logs")):
        m = re.search(r"\[(?:INFO|WARN)\] \[(\d+\.\d+)\]",
                      open(os.path.join(out + "_logs", log), errors="replace").read())
        if m:
            ready[log[:-4]] = float(m.group(1)) - t0_epoch
    return dict(timing=timing, wall=wall, duration=duration, status=s["status"],
                recorded=s.get("recorded"), first_state_s=first - t0_epoch if first else None,
                ready=ready, cpu=cpu_us)


BUSY = "while True: pass"


def glide_runs(name, quick, runs, busy):
    """``runs`` glide cases (median by RTF reported), with one core kept busy by an
    unrelated loop (a separate process spinning) when ``busy``."""
    spinner = subprocess.Popen([sys.executable, "-c", BUSY]) if busy else None
    try:
        results = [glide_case(name, quick) for _ in range(runs)]
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()
    ok = [r for r in results if r["timing"]]
    ok.sort(key=lambda r: r["timing"]["period"])
    median = ok[len(ok) // 2] if ok else results[0]
    return dict(median, all_rtf=[10_000.0 / r["timing"]["period"] for r in ok])


def floor_of(cpu, controller, cores):
    """The lockstep period the processes' CPU implies, us: the sim and the controller run in
    series (one waits for the other), and all of them share the cores."""
    series = cpu.get("sim", 0.0) + cpu.get(controller, 0.0)
    shared = sum(cpu.values()) / cores
    return series, shared, max(series, shared)


def bare_case(name, quick, domain=172):
    """sim + controller only (recorder off), lockstep."""
    controller, n, duration, params = CASES[name]
    duration = duration / 4 if quick else duration
    os.makedirs(OUT, exist_ok=True)
    sim_log = os.path.join(OUT, f"bare_{name}_sim.log")
    # (n_links given, as glide does: the law is built at start-up, not in the first period)
    ctl = launch("snake_glider_control", controller, {"n_links": n},
                 os.path.join(OUT, f"bare_{name}_ctl.log"), domain)
    sim = launch("snake_glider_sim", "sim", {"lockstep": "true", "real_time_factor": 0.0,
                                             "end_time_s": duration, "min_subscribers": 1,
                                             **params}, sim_log, domain)
    try:
        with CpuSampler() as cpu:
            wait_for(sim_log, "run complete", 600)
            time.sleep(0.3)
    finally:
        stop_all([sim, ctl])
    text = open(sim_log).read()
    timing = timing_of(text)
    cpu_us = cpu.per_period(*run_window(text), timing["periods"] if timing else 0)
    cpu_us.pop("this process (glide's monitor)", None)
    return dict(timing=timing, duration=duration, cpu=cpu_us)


def realtime_case(quick, domain=173):
    """real_time_factor 1, 1 kHz, n = 3, LQR flying the chain (not lockstep), recorder on."""
    from mcap.reader import make_reader

    seconds = 5.0 if quick else 20.0
    bag = os.path.join(OUT, "rt_1khz")
    shutil.rmtree(bag, ignore_errors=True)
    logs = {k: os.path.join(OUT, f"rt_{k}.log") for k in ("rec", "ctl", "sim")}
    rec = launch("snake_glider_sim", "record", {"output": bag, "use_sim_time": "true"},
                 logs["rec"], domain)
    ctl = launch("snake_glider_control", "lqr", {"n_links": 3}, logs["ctl"], domain)
    sim = launch("snake_glider_sim", "sim", {"rate_hz": 1000.0, "step_dt": 0.001,
                                             "real_time_factor": 1.0, "lockstep": "false",
                                             "end_time_s": seconds, "min_subscribers": 2,
                                             "phi_i_deg": 10.0, "psi_i_deg": 10.0},
                 logs["sim"], domain)
    try:
        with CpuSampler() as cpu:
            wait_for(logs["sim"], "run complete", 120 + 4 * seconds)
            time.sleep(1.0)
    finally:
        stop_all([sim, ctl, rec])
    text = open(logs["sim"]).read()
    timing = timing_of(text)
    cpu_us = cpu.per_period(*run_window(text), timing["periods"] if timing else 0)
    cpu_us.pop("this process (glide's monitor)", None)
    published = int(re.findall(r"published (\d+) state messages", text)[-1])
    paced = re.findall(r"paced, (\d+) late periods caught up, (\d+) skipped", text)
    caught_up, skipped = (int(paced[-1][0]), int(paced[-1][1])) if paced else (None, None)
    steps, status = [], []
    from mcap_ros2.decoder import DecoderFactory

    mcap_file = os.path.join(bag, os.path.basename(bag) + "_0.mcap")
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/state"]):
            steps.append(msg.step)
            status.append(msg.status)
            last_phi_psi = np.degrees(msg.euler[:2])
    running = [s for s in steps if s > 0]
    gaps = sum(1 for a, b in zip(running, running[1:]) if b != a + 1)
    return dict(timing=timing, cpu=cpu_us, seconds=seconds, published=published,
                recorded=len(steps), gaps=gaps, last_status=status[-1] if status else None,
                last_phi_psi=last_phi_psi, running=len(running), caught_up=caught_up,
                skipped=skipped)


def library_case(name):
    """The same trajectory in the library: compiled Dormand-Prince, and the sim node's core
    (ChainSimulator.advance, one rk4_period call) from a Python loop at the node's 100 Hz /
    1 ms (ms of wall time per sim second)."""
    from snake_glider_sim.model import (ChainModel, TravellingWaveGait, initial_state,
                                        lqr_controller, simulate)
    from snake_glider_sim.model.simulate import passive_initial_state
    from snake_glider_sim.model.stepper import ChainSimulator

    controller, n, duration, _ = CASES[name]
    model = ChainModel(n)
    if controller == "lqr":
        law = lqr_controller(model)
        x0 = initial_state(model, model.fixed_point(), 30.0, 40.0)
        kw = dict(controller=law)
    else:
        gait = TravellingWaveGait(n, 1.6)
        x0 = passive_initial_state(model, gait)
        kw = dict(gait=gait)
    simulate(model, x0, 0.1, **kw)  # load the kernels
    t0 = time.perf_counter()
    tr = simulate(model, x0, duration, output_dt=0.01, **kw)
    t_dopri = (time.perf_counter() - t0) / max(tr.t[-1], 1e-9)
    # The simulator node's own core (model/stepper.py) from a Python loop: what a period costs
    # without ROS.
    core = ChainSimulator(model, x0)
    core.load_kernels()
    t0 = time.perf_counter()
    periods = int(duration * 100)
    for k in range(periods):
        if controller == "lqr":
            outcome = core.advance(0.01, 1e-3, 80.0, tau=law(core.t, core.x))
        else:
            outcome = core.advance(0.01, 1e-3, 80.0, shape=gait(core.t))
        if outcome != "stepped":
            break
    t_rk4 = (time.perf_counter() - t0) / ((k + 1) * 0.01)
    return dict(dopri_rtf=1.0 / t_dopri, rk4_rtf=1.0 / t_rk4, rk4_period_us=t_rk4 * 0.01 * 1e6)


ECHO = r"""
import sys
from snake_glider_sim.ros import environment, runtime
environment.apply_defaults()
import rclpy
from rclpy.node import Node
from snake_glider_msgs.msg import ChainState
rclpy.init()
node = Node("echo")
pub = node.create_publisher(ChainState, "pong", 10)
node.create_subscription(ChainState, "ping", lambda raw: pub.publish(raw), 10, raw=True)
runtime.spin_until_shutdown(node)
"""


SINK = r"""
import sys
from snake_glider_sim.ros import environment, runtime
environment.apply_defaults()
import rclpy
from rclpy.node import Node
from snake_glider_msgs.msg import ChainState
rclpy.init()
node = Node("sink" + sys.argv[1])
for k in range(int(sys.argv[1]), FANOUT_MAX + 1):  # topic fan_k: sinks 1..k read it
    node.create_subscription(ChainState, f"fan_{k}", lambda raw: None, 1000, raw=True)
runtime.spin_until_shutdown(node)
"""
#: Readers in the fan-out measurement: topic fan_k has k of them (sink processes 1..k).
FANOUT_MAX = 4


def fanout(node, ex, raw, quick):
    """What one more reader of a topic costs: mean wall time of the publisher's publish()
    (synchronous in Fast DDS: it hands the sample to every matched reader before it returns)
    for 0..FANOUT_MAX reader processes, and the readers' CPU time per message received."""
    sinks = [subprocess.Popen([sys.executable, "-c", SINK.replace("FANOUT_MAX", str(FANOUT_MAX)),
                               str(i)], env=dict(os.environ), cwd=REPO,
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
             for i in range(1, FANOUT_MAX + 1)]
    from snake_glider_msgs.msg import ChainState

    sampler = CpuSampler.__new__(CpuSampler)  # (only its /proc reader)
    try:
        pubs = [node.create_publisher(ChainState, f"fan_{k}", 1000)
                for k in range(FANOUT_MAX + 1)]
        t0 = time.monotonic()
        while any(p.get_subscription_count() < k for k, p in enumerate(pubs)) and \
                time.monotonic() - t0 < 30:
            ex.spin_once(timeout_sec=0.05)
        count = 500 if quick else 3000
        out = {}
        for k, pub in enumerate(pubs):
            cpu0 = sum(sampler._cpu(p.pid)[0] for p in sinks)
            times = []
            for _ in range(count):
                t = time.perf_counter()
                pub.publish(raw)
                times.append(time.perf_counter() - t)
                time.sleep(0.001)  # ~1 kHz: the readers keep up, as in the stack
            time.sleep(0.3)
            cpu1 = sum(sampler._cpu(p.pid)[0] for p in sinks)
            out[k] = dict(publish_us=float(np.mean(times[20:]) * 1e6),
                          receive_us=(cpu1 - cpu0) / (count * k) * 1e6 if k else 0.0)
        return out
    finally:
        for p in sinks:
            p.send_signal(signal.SIGINT)
        for p in sinks:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def round_trip_case(quick, domain=174):
    """State-sized raw message there and back between two processes (SingleThreadedExecutor,
    as the nodes spin)."""
    os.environ.update({k: v for k, v in env_for(domain).items() if k.startswith(("ROS_", "FAST"))})
    echo = subprocess.Popen([sys.executable, "-c", ECHO], env=env_for(domain), cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from snake_glider_msgs.msg import ChainState
    from snake_glider_sim.model import ChainModel
    from snake_glider_sim.ros import cdr, environment

    environment.apply_defaults()
    rclpy.init()
    try:
        node = Node("ping")
        got = []
        pub = node.create_publisher(ChainState, "ping", 10)
        node.create_subscription(ChainState, "pong", lambda raw: got.append(time.perf_counter()),
                                 10, raw=True)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        results = {}
        for n in (3, 20):
            m = ChainModel(n)
            enc = cdr.StateEncoder(n, m.joint_names)
            raw, _, _ = enc.encode(1.0, 0, 1, np.zeros(enc.size))
            t0 = time.monotonic()
            while pub.get_subscription_count() < 1 and time.monotonic() - t0 < 20:
                ex.spin_once(timeout_sec=0.05)
            rtts = []
            for k in range(300 if quick else 2000):
                got.clear()
                t = time.perf_counter()
                pub.publish(raw)
                t_end = time.monotonic() + 1.0
                while not got and time.monotonic() < t_end:
                    ex.spin_once(timeout_sec=0.1)
                if got:
                    rtts.append(got[0] - t)
            r = np.array(rtts[10:]) * 1e6
            results[n] = dict(bytes=len(raw), p50=np.percentile(r, 50), p99=np.percentile(r, 99),
                              mean=r.mean(), lost=len(range(300 if quick else 2000)) - len(rtts))
            if n == 3:
                results["fanout"] = fanout(node, ex, raw, quick)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        echo.send_signal(signal.SIGINT)
        try:
            echo.wait(timeout=20)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait()
    return results


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs (a smoke run)")
    ap.add_argument("--runs", type=int, default=3,
                    help="glide runs per case, quiet and with a core busy (median reported)")
    args = ap.parse_args()
    if not 1 <= args.runs <= 25:
        ap.error(f"--runs must be 1..25, got {args.runs}")
    os.makedirs(OUT, exist_ok=True)
    # The nodes run this checkout's code: started through the venv's entry scripts they
    # would import the checkout the venv was installed from (an editable install), which
    # is not this one when a second worktree is benchmarked with the first one's venv.
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [REPO] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    load0 = os.getloadavg()
    print(f"stack benchmark on {os.cpu_count()} cores; load average at start "
          f"{load0[0]:.2f} (1 min)", flush=True)
    lib = {k: library_case(k) for k in CASES}
    rt = round_trip_case(args.quick)
    glide = {k: glide_runs(k, args.quick, args.runs, busy=False) for k in CASES}
    busy = {k: glide_runs(k, args.quick, args.runs, busy=True) for k in CASES}
    bare = {k: bare_case(k, args.quick) for k in CASES}
    real = realtime_case(args.quick)
    load1 = os.getloadavg()

    def rtf(t):
        return 10_000.0 / t["period"] if t else float("nan")  # 10 ms of sim time per period

    print()
    print("Lockstep, as fast as possible (100 Hz publish, 1 ms RK4 steps), RTF = sim s / wall s")
    print(f"| case | glide, recorder on (median of {args.runs}) | the same, one core busy | "
          "recorder off | library: sim core loop | library: compiled Dormand-Prince | "
          "glide wall time |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for k in CASES:
        g, b, li, gb = glide[k], bare[k], lib[k], busy[k]
        runs = " ".join(f"{v:.1f}" for v in g["all_rtf"])
        runs_busy = " ".join(f"{v:.1f}" for v in gb["all_rtf"])
        print(f"| {k} | {rtf(g['timing']):.1f}x ({runs}) | {rtf(gb['timing']):.1f}x "
              f"({runs_busy}) | {rtf(b['timing']):.1f}x | "
              f"{li['rk4_rtf']:.0f}x ({li['rk4_period_us']:.0f} us/period) | "
              f"{li['dopri_rtf']:.0f}x | {g['wall']:.1f} s for {g['duration']:g} sim s "
              f"({g['status']}, {g['recorded']} messages) |")
    print()
    cores = os.cpu_count() or 1
    print("Floor of the lockstep period the CPU implies, microseconds (the median glide run): "
          f"sim + controller in series, all processes' CPU over {cores} cores; the period "
          "is at least about the larger (CPU sampled every 0.1 s: short runs are rough)")
    print("| case | sim + controller (series) | all / cores | floor | floor RTF | measured "
          "period | measured RTF |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for label, runs in (("quiet", glide), ("one core busy", busy)):
        for k in CASES:
            r = runs[k]
            if r["timing"] and r["cpu"]:
                series, shared, floor = floor_of(r["cpu"], CASES[k][0], cores)
                print(f"| {k}, {label} | {series:.0f} | {shared:.0f} | {floor:.0f} | "
                      f"{10_000.0 / floor:.1f}x | {r['timing']['period']:.0f} | "
                      f"{rtf(r['timing']):.1f}x |")
    print()
    print("Breakdown of the simulator's period, mean microseconds (rest: waiting for the "
          "command while the controller and recorder run, and the executor)")
    print("| case | integrate | build | publish | command | rest | period | p50 | p99 |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for label, runs in (("glide", glide), ("glide, core busy", busy), ("recorder off", bare)):
        for k in CASES:
            t = runs[k]["timing"]
            if t:
                print(f"| {k}, {label} | {t['integrate']:.0f} | {t['build']:.0f} | "
                      f"{t['publish']:.0f} | {t['command']:.0f} | {t['rest']:.0f} | "
                      f"{t['period']:.0f} | {t['p50']:.0f} | {t['p99']:.0f} |")
    print()
    print("CPU time per period of each process, microseconds (between the first state and the "
          "end of the run; on 2 cores a lockstep period cannot be shorter than about half the "
          "total, nor than the sim's own share plus one round trip)")
    rows = [(f"{k}, glide", glide[k]) for k in CASES] + \
        [(f"{k}, glide, core busy", busy[k]) for k in CASES] + \
        [(f"{k}, recorder off", bare[k]) for k in CASES] + [("real time 1 kHz, n3_lqr", real)]
    for label, r in rows:
        c = r.get("cpu") or {}
        total = sum(c.values())
        print(f"  {label}: " + ", ".join(f"{name} {v:.0f}" for name, v in
                                         sorted(c.items(), key=lambda kv: -kv[1]))
              + f"; total {total:.0f} (period {r['timing']['period']:.0f})"
              if r.get("timing") else f"  {label}: no timing")
    print()
    print("Bare rclpy round trip between two processes (raw state-sized message, "
          "SingleThreadedExecutor), microseconds")
    print("| message | bytes | p50 | p99 | mean | lost |")
    print("| --- | --- | --- | --- | --- | --- |")
    for n, r in rt.items():
        if n != "fanout":
            print(f"| ChainState n = {n} | {r['bytes']} | {r['p50']:.0f} | {r['p99']:.0f} | "
                  f"{r['mean']:.0f} | {r['lost']} |")
    print()
    print("What each reader of a topic costs (ChainState n = 3, raw, ~1 kHz; Fast DDS delivers "
          "synchronously inside publish()), microseconds")
    print("| reader processes | publisher: publish() | each reader: CPU per message |")
    print("| --- | --- | --- |")
    for k, r in rt["fanout"].items():
        print(f"| {k} | {r['publish_us']:.0f} | {r['receive_us']:.0f} |")
    print()
    t = real["timing"]
    # (the mean wall time between two consecutive steps: late ticks caught up count)
    wall_rate = 1e6 / t["period"] if t else float("nan")
    print(f"Real time (real_time_factor 1), 1 kHz, n = 3, LQR flying from phi_i = psi_i = 10 deg, "
          f"recorder on, {real['seconds']:g} sim s:")
    print(f"  states published {real['published']}, in the bag {real['recorded']} "
          f"(lost {real['published'] - real['recorded']}), step gaps {real['gaps']}; "
          f"final status {real['last_status']}, phi/psi {real['last_phi_psi'][0]:.2f}/"
          f"{real['last_phi_psi'][1]:.2f} deg")
    if t:
        print(f"  running periods {t['periods']}: {wall_rate:.1f} states per wall second; late periods caught up {real['caught_up']}, skipped "
              f"{real['skipped']}; period p50 {t['p50']:.0f} us, p99 {t['p99']:.0f} us, "
              f"max {t['max']:.0f} us; "
              f"integrate {t['integrate']:.0f}, build {t['build']:.0f}, publish "
              f"{t['publish']:.0f}, command {t['command']:.0f} us per period")
    print()
    for k in CASES:
        fs = glide[k]["first_state_s"]
        print(f"glide {k}: time from glide's start to the first state "
              f"{fs:.2f} s" if fs is not None else f"glide {k}: first state not found in the log")
        print("  node ready (first log line), s after glide's start: " + ", ".join(
            f"{name} {t:.2f}" for name, t in sorted(glide[k]["ready"].items(),
                                                    key=lambda kv: kv[1])))
    print(f"load average at the end {load1[0]:.2f} (1 min)")


if __name__ == "__main__":
    main()
