"""Soak test (not part of the default test run): the simulator publishing at 1 kHz of sim time,
as fast as possible, with the recorder on, for --sim-seconds (default 600) of sim time.

    .venv/bin/python benchmarks/soak.py [--sim-seconds 600] [--out build/soak]

Prints the resident memory (VmRSS) of the simulator and the recorder over the run, the
message rates, and checks that the MCAP holds every state the simulator published (count and
gap-free steps). The chain starts at the fixed point with no controller, so after it topples
the state is frozen; the messages keep their full size and rate.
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
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               FASTDDS_DEFAULT_PROFILES_FILE=os.path.join(REPO, "snake_glider_sim", "data",
                                                          "fastdds_localhost.xml"),
               ROS_LOG_DIR=os.path.join(REPO, "build", "ros_log"))
    mcap_path = os.path.join(args.out, "soak.mcap")

    def launch(exe, params, log):
        cmd = [sys.executable, "-m", "snake_glider_sim.ros2_run", "run", "snake_glider_sim", exe,
               "--ros-args"] + sum((["-p", f"{k}:={v}"] for k, v in params.items()), [])
        return subprocess.Popen(cmd, env=env, cwd=REPO, stdout=open(log, "w"),
                                stderr=subprocess.STDOUT)

    rec = launch("record", {"output": mcap_path, "topics": "['state','joint_states','/clock']"},
                 os.path.join(args.out, "record.log"))
    time.sleep(2.0)
    sim_log = os.path.join(args.out, "sim.log")
    sim = launch("sim", {"rate_hz": 1000.0, "step_dt": 0.001, "real_time_factor": 0.0,
                         "initial_condition": "fixed_point", "wait_for_command": "false",
                         "min_subscribers": 1, "end_time_s": args.sim_seconds}, sim_log)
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
    for p in (sim, rec):
        p.send_signal(signal.SIGINT)
        p.wait(timeout=60)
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
