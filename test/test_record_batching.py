"""The recorder takes its messages in batches (issue #12) without changing what it stores.

A real ``record`` process; this test publishes /clock and /diagnostics from its own rclpy
node, alternately, about 1 kHz, each diagnostics message stamped with the clock value sent
just before it. The recorder polls its queues POLL_HZ (100) times a second, so one batch holds
~10 pairs:

* use_sim_time: every message's log time is the sim time at its reception (the clock sent
  before it), exactly, not the clock value at the time of the poll (which would be up to ~10
  messages later);
* wall time: the log time is the reception time (a few ms after the source timestamp), not
  the poll's (up to 1 / POLL_HZ later); in the file, log times never go back;
* nothing is lost (counts), and a parameter change at run time is refused with a reason (the
  parameters are read once), the recording going on.
"""
import time

import pytest

from ros_helpers import Monitor, bag_mcap, executor, new_domain, start, stop

pytestmark = pytest.mark.ros

PAIRS = 600


def _publish_pairs(mon, pairs, clock_readers, first=0):
    """PAIRS x (/clock, /diagnostics) at ~1 kHz; returns the sim times sent (ns)."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock

    node = mon.node
    clock_pub = node.create_publisher(Clock, "/clock", 1000)
    diag_pub = node.create_publisher(DiagnosticArray, "/diagnostics", 1000)
    t0 = time.monotonic()
    while (clock_pub.get_subscription_count() < clock_readers or
           diag_pub.get_subscription_count() < 1) and time.monotonic() - t0 < 60:
        time.sleep(0.05)
    assert diag_pub.get_subscription_count() >= 1, "the recorder did not subscribe"
    time.sleep(0.5)
    sent = []
    for k in range(pairs):
        ns = 100_000_000_000 + (first + k) * 10_000_000  # 100 s + 10 ms steps of sim time
        stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        clock_pub.publish(Clock(clock=stamp))
        msg = DiagnosticArray()
        msg.header.stamp = stamp
        diag_pub.publish(msg)
        sent.append(ns)
        time.sleep(0.001)
    time.sleep(0.5)
    return sent


def _records(folder, topic):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = []
    with open(bag_mcap(folder), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(
                topics=[topic], log_time_order=False):
            out.append((message.log_time, message.publish_time, decoded))
    return out


def _set_parameter_refused(mon, name, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = mon.node.create_client(SetParameters, "/record/set_parameters")
    assert client.wait_for_service(timeout_sec=30)
    future = client.call_async(SetParameters.Request(parameters=[Parameter(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value))]))
    ex = executor(mon)
    ex.spin_until_future_complete(future, timeout_sec=30)
    ex.remove_node(mon.node)
    assert future.done()
    return future.result().results[0]


@pytest.mark.parametrize("sim_time", [True, False], ids=["use_sim_time", "wall_time"])
def test_batched_recorder_keeps_reception_time_and_order(tmp_path, sim_time):
    domain = new_domain()
    out = tmp_path / "bag"
    rec = start("snake_glider_sim", "record",
                {"output": str(out), "use_sim_time": str(sim_time).lower()},
                domain, tmp_path / "rec.log")
    mon = Monitor(domain)
    try:
        # (the recorder's /clock reader, and with use_sim_time rclpy's own)
        readers = 2 if sim_time else 1
        sent = _publish_pairs(mon, PAIRS, readers)
        refused = _set_parameter_refused(mon, "use_sim_time", not sim_time)
        assert not refused.successful
        assert "start-up only" in refused.reason and "use_sim_time" in refused.reason
        # (still recording after the refusal)
        _publish_pairs(mon, 5, readers, first=PAIRS)
    finally:
        mon.close()
        code = stop(rec)
    assert code == 0, (tmp_path / "rec.log").read_text()
    diags = _records(out, "/diagnostics")
    clocks = _records(out, "/clock")
    assert len(diags) == PAIRS + 5 and len(clocks) == PAIRS + 5, (len(diags), len(clocks))
    logs = [log for log, _, _ in diags]
    assert logs == sorted(logs), "log times go back in the file"
    if sim_time:
        stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                  for _, _, m in diags]
        assert stamps[:PAIRS] == sent
        # exactly the clock sent before each message (a poll-time clock would be up to ~10
        # pairs = 100 ms of sim time later for most messages)
        assert logs == stamps
        assert [log for log, _, _ in clocks] == [c.clock.sec * 1_000_000_000 + c.clock.nanosec
                                                 for _, _, c in clocks]
    else:
        lags_ms = sorted((log - pub) / 1e6 for log, pub, _ in diags)
        assert lags_ms[0] >= 0.0, lags_ms[:5]
        # reception, not the poll: stamped at the poll, the lags would spread evenly over a
        # poll interval, half of them more than half of it
        from snake_glider_sim.nodes.record import POLL_HZ

        assert lags_ms[len(lags_ms) // 2] < 0.35e3 / POLL_HZ, lags_ms[len(lags_ms) // 2]
