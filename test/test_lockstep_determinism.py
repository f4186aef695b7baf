"""Lockstep is deterministic: the same run twice gives the same bag (issue #12).

sim (lockstep, as fast as possible, the step taken on the arrival of each command) + a
controller + the recorder, as real processes, twice; every ChainState in the two bags is the
same message (every field, bit for bit; only wall-clock things such as the MCAP's write
times may differ), and the steps run 0, 1, 2, ... without a gap. Torque mode with LQR for
n = 3, and position mode with the kinematic gait for n = 20.
"""
import time
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import bag_mcap, new_domain, published_count, start, stop, without_repeats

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
