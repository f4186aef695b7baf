"""A forged /clock against the nodes that live by sim time (use_sim_time:=true), over real
processes: negative, far ahead, back again. rclpy's time source raised on a negative time
and the node died with a traceback; now the clock is refused (logged once, counted) and the
node goes on. (The recorder's own log times: test_attacks_record.py.)"""
import pytest

from ros_helpers import Monitor, call_service, new_domain, start, stop
from ros_helpers import spin_for as _spin_for

pytestmark = pytest.mark.ros

NODES = [("snake_glider_control", "lqr"), ("snake_glider_control", "kinematic_gait"),
         ("snake_glider_sim", "markers")]


@pytest.mark.parametrize("package, exe", NODES, ids=[e for _, e in NODES])
def test_forged_clock_is_refused_and_the_node_lives(tmp_path, package, exe):
    from rcl_interfaces.srv import ListParameters
    from rosgraph_msgs.msg import Clock

    domain = new_domain()
    log = tmp_path / f"{exe}.log"
    proc = start(package, exe, {"use_sim_time": "true"}, domain, log)
    mon = Monitor(domain)
    pub = mon.node.create_publisher(Clock, "/clock", 10)
    try:
        while pub.get_subscription_count() < 1 and proc.poll() is None:
            _spin_for(mon, 0.1)
        # The node spins (it answers a service) and takes /clock from us (a second of
        # plausible clocks first): rclpy's /clock reader is best effort with one message
        # kept, and what came while the node was still being built, or before its reader
        # knew our writer, was lost (seen once on a loaded machine: the first three values,
        # -5 s among them, never reached the node).
        call_service(mon, ListParameters, f"/{exe}/list_parameters", ListParameters.Request())
        for _ in range(10):
            msg = Clock()
            msg.clock.sec = 1
            pub.publish(msg)
            _spin_for(mon, 0.1)
        for sec in (5, -5, 2**31 - 1, 3, -2**31, 4):
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = sec, 0
            pub.publish(msg)
            _spin_for(mon, 0.2)
        text = ""
        for _ in range(150):            # (until the logs are there, on a loaded machine)
            text = log.read_text()
            if "/clock refused" in text and "/clock went back" in text:
                break
            _spin_for(mon, 0.2)
        assert proc.poll() is None, text[-3000:]
        assert "Traceback" not in text, text[-3000:]
        assert text.count("/clock refused") == 1, text          # logged once
        assert "negative time -5 s" in text
        assert text.count("/clock went back") == 1, text
    finally:
        mon.close()
        assert stop(proc) == 0
