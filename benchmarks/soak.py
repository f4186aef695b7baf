"""Soak test (not part of the default test run): the simulator publishing at 1 kHz of sim time
with LQR flying the 3-link chain and the recorder on, for --sim-seconds (default 600).

    .venv/bin/python benchmarks/soak.py [--sim-seconds 600] [--real-time-factor 0] [--out build/soak]

--real-time-factor 0 (default): lockstep, as fast as possible (each step waits for the
controller's command); > 0: paced by the simulator's timer, the controller's commands applied
as they come. The chain starts 10 deg off the fixed point in roll and pitch and the controller
keeps it gliding, so every period integrates a moving chain (it does not topple and freeze).

Prints the resident memory (VmRSS) of the simulator and the recorder over the run, the
message rates, the simulator's period breakdown and jitter, and checks that the MCAP holds
every state the simulator published (count and gap-free steps).
"""
import argparse
import os
import re
import signal
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def rss_mib(pid):
    with open(f"/proc/{pid}/status") as fh:
        return int(re.search(r"VmRSS:\s+(\d+)", fh.read()).group(1)) / 1024.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim-seconds", type=float, default=600.0)
    ap.add_argument("--out", default=os.path.join(REPO, "build", "soak"))
    ap.add_argument("--domain-id", type=int, default=199)
    ap.add_argument("--sample-s", type=float, default=15.0)
    ap.add_argument("--real-time-factor", type=float, default=0.0)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTDDS_DEFAULT_PROFILES_FILE=os.path.join(REPO, "snake_glider_sim", "data",
                                                          "fastdds_localhost.xml"),
               ROS_LOG_DIR=os.path.join(REPO, "build", "ros_log"))
    bag = os.path.join(args.out, "soak_bag")  # a rosbag2 bag folder (the recorder's output)
    import shutil

    shutil.rmtree(bag, ignore_errors=True)
    mcap_path = os.path.join(bag, "soak_bag_0.mcap")

    def launch(exe, params, log):
        cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_sim", exe,
               "--ros-args"] + sum((["-p", f"{k}:={v}"] for k, v in params.items()), [])
        return subprocess.Popen(cmd, env=env, cwd=REPO, stdout=open(log, "w"),
                                stderr=subprocess.STDOUT)

    rec = launch("record", {"output": bag, "topics": "['state','joint_states','/clock']"},
                 os.path.join(args.out, "record.log"))
    ctl_cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_control",
               "lqr"]
    ctl = subprocess.Popen(ctl_cmd, env=env, cwd=REPO,
                           stdout=open(os.path.join(args.out, "lqr.log"), "w"),
                           stderr=subprocess.STDOUT)
    time.sleep(2.0)
    sim_log = os.path.join(args.out, "sim.log")
    rtf = args.real_time_factor
    sim = launch("sim", {"rate_hz": 1000.0, "step_dt": 0.001, "real_time_factor": rtf,
                         "lockstep": str(rtf == 0).lower(), "phi_i_deg": 10.0,
                         "psi_i_deg": 10.0, "min_subscribers": 2,
                         "end_time_s": args.sim_seconds}, sim_log)
    t0 = time.monotonic()
    samples = []
    while True:
        time.sleep(args.sample_s)
        text = open(sim_log).read()
        samples.append((time.monotonic() - t0, rss_mib(sim.pid), rss_mib(rec.pid)))
        print(f"t_wall = {samples[-1][0]:7.1f} s  RSS sim {samples[-1][1]:7.1f} MiB  "
              f"record {samples[-1][2]:7.1f} MiB", flush=True)
        if "run complete" in text or sim.poll() is not None:
            break
    wall = time.monotonic() - t0
    time.sleep(2.0)
    for p in (sim, ctl, rec):
        p.send_signal(signal.SIGINT)
        p.wait(timeout=60)
    timing = re.findall(r"sim: (timing over .*)", open(sim_log).read())
    print(f"sim {timing[-1] if timing else '(no timing line)'}")
    published = int(re.findall(r"published (\d+) state messages", open(sim_log).read())[-1])
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        ids = {c.topic: cid for cid, c in summary.channels.items()}
        recorded = summary.statistics.channel_message_counts.get(ids["/state"], 0)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}["snake_glider_run"]
    first, last = samples[0], samples[-1]
    print()
    print(f"| sim time | wall time | states published | states in MCAP | dropped (gaps) | "
          f"RSS sim first/last | RSS record first/last |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    print(f"| {args.sim_seconds:g} s at 1 kHz | {wall:.0f} s ({published / wall:.0f} states/s) | "
          f"{published} | {recorded} | {meta['dropped_states']} | "
          f"{first[1]:.1f} / {last[1]:.1f} MiB | {first[2]:.1f} / {last[2]:.1f} MiB |")
    ok = recorded == published and meta["dropped_states"] == "0"
    print("PASS: nothing lost" if ok else "FAIL: messages lost")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
