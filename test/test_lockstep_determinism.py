"""Lockstep is deterministic: the same run twice gives the same bag (issue #12).

sim (lockstep, as fast as possible, the step taken on the arrival of each command) + a
controller + the recorder, as real processes, twice; every ChainState in the two bags is the
same message (every field, bit for bit; only wall-clock things such as the MCAP's write
times may differ), and the steps run 0, 1, 2, ... without a gap. Torque mode with LQR for
n = 3, and position mode with the kinematic gait for n = 20.
"""
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import (bag_mcap, new_domain, published_count, ros_env, start, stop,
                         without_repeats)

pytestmark = pytest.mark.ros


def _run(tmp, name, controller, sim_params, end_time_s):
    domain = new_domain()
    out = tmp / name
    rec = start("snake_glider_sim", "record", {"output": str(out), "use_sim_time": "true"},
                domain, tmp / f"{name}_rec.log")
    ctl = start("snake_glider_control", controller, {}, domain, tmp / f"{name}_ctl.log")
    sim_log = tmp / f"{name}_sim.log"
    sim = start("snake_glider_sim", "sim", {"lockstep": "true", "real_time_factor": 0.0,
                                            "end_time_s": end_time_s, "min_subscribers": 2,
                                            **sim_params}, domain, sim_log)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 180 and "run complete" not in sim_log.read_text():
            time.sleep(0.2)
        assert "run complete" in sim_log.read_text(), sim_log.read_text()
        time.sleep(0.5)
    finally:
        codes = [stop(sim), stop(ctl), stop(rec)]
    assert codes == [0, 0, 0], codes
    return out, published_count(sim_log)


def _states(folder):
    """Every /state message of a bag, as a tuple of all its fields (lists for arrays)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    def plain(v):
        if hasattr(v, "__slots__"):
            return tuple(plain(getattr(v, k)) for k in v.__slots__)
        if isinstance(v, (list, tuple, np.ndarray)):
            return tuple(plain(e) for e in v)
        return v

    out = []
    with open(bag_mcap(folder), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=["/state"]):
            out.append(plain(msg))
    return out


@pytest.mark.parametrize("controller,n,params,end", [
    ("lqr", 3, {}, 2.0),
    ("kinematic_gait", 20, {"n_links": 20, "command_mode": "position",
                            "initial_condition": "passive"}, 0.5),
])
def test_same_bag_twice(tmp_path, controller, n, params, end):
    (a, na), (b, nb) = (_run(tmp_path, f"run{k}", controller, params, end) for k in (1, 2))
    sa, sb = _states(a), _states(b)
    assert na == len(sa) and nb == len(sb)
    # While it waits for a command the sim repeats its state every 0.2 s of wall time: the
    # initial state until the controller's first command (how many times depends on
    # start-up), and any state whose answer is that late (a loaded machine), the same
    # message each time. Without the repeats: one message per step, the same in both runs.
    sa, sb = without_repeats(sa), without_repeats(sb)
    assert [s[2] for s in sa] == [s[2] for s in sb] == list(range(int(round(end * 100)) + 1))
    assert sa == sb
    assert Path(a).name != Path(b).name
    # The robot's /tf and /odom too, byte for byte (their templates' padding is zeroed:
    # rclpy leaves its buffer's leftovers there), published with each state.
    for topic in ("/tf", "/odom"):
        ra, rb = (without_repeats(_payloads(x, topic)) for x in (a, b))
        assert len(ra) == len(rb) == len(sa) and ra == rb, topic


def _payloads(folder, topic):
    """The serialised messages of ``topic``, in file order."""
    from mcap.reader import make_reader

    with open(bag_mcap(folder), "rb") as fh:
        return [m.data for _, _, m in make_reader(fh).iter_messages(topics=[topic])]


def test_the_ros_glide_is_the_librarys_zero_order_hold_loop_bit_for_bit(tmp_path):
    """The sim node is a host over the library's core (model/stepper.py): a lockstep glide
    through DDS (sim + lqr node + recorder, started by glide) flies exactly the library's
    ``simulate_zoh`` with the same LQR, 100 Hz, 1 ms RK4 steps: every recorded state equals
    the library's, bit for bit (the controller node's law takes the message's float64
    numbers, the sim holds its float64 torques)."""
    from snake_glider_sim.model import ChainModel, initial_state, lqr_controller
    from snake_glider_sim.model.zoh import simulate_zoh

    ros2 = os.path.join(os.path.dirname(sys.executable), "ros2")
    r = subprocess.run([ros2, "run", "snake_glider_sim", "glide", "--duration", "1",
                        "--output", "g", "--no-rrd", "--no-markers"], cwd=tmp_path,
                       env=ros_env(new_domain()), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    recorded = {}
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(bag_mcap(tmp_path / "g"), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, m in reader.iter_decoded_messages(topics=["/state"]):
            v = (m.head_position, m.head_velocity, m.angular_velocity)
            recorded[m.step] = np.concatenate([[v[0].x, v[0].y, v[0].z], m.euler,
                                               [v[1].x, v[1].y, v[1].z],
                                               [v[2].x, v[2].y, v[2].z],
                                               m.shape_angle, m.shape_rate])
    model = ChainModel(3)
    x0 = initial_state(model, model.fixed_point(), 30.0, 40.0, 0.02)  # glide's defaults
    run = simulate_zoh(model, x0, 1.0, lqr_controller(model))
    assert sorted(recorded) == list(range(len(run.x))) == list(range(101))
    differ = [k for k in range(len(run.x)) if not np.array_equal(run.x[k], recorded[k])]
    assert not differ, (differ[:5], np.max(np.abs(run.x[differ[0]] - recorded[differ[0]])))
