"""A forged /clock against the nodes that live by sim time (use_sim_time:=true), over real
processes: negative, far ahead, back again. rclpy's time source raised on a negative time
and the node died with a traceback; now the clock is refused (logged once, counted) and the
node goes on. (The recorder's own log times: test_attacks_record.py.)"""
import pytest

from ros_helpers import Monitor, new_domain, start, stop
from ros_helpers import spin_for as _spin_for

pytestmark = pytest.mark.ros

NODES = [("snake_glider_control", "lqr"), ("snake_glider_control", "kinematic_gait"),
         ("snake_glider_sim", "markers")]


@pytest.mark.parametrize("package, exe", NODES, ids=[e for _, e in NODES])
def test_forged_clock_is_refused_and_the_node_lives(tmp_path, package, exe):
    from rosgraph_msgs.msg import Clock

    domain = new_domain()
    log = tmp_path / f"{exe}.log"
    proc = start(package, exe, {"use_sim_time": "true"}, domain, log)
    mon = Monitor(domain)
    pub = mon.node.create_publisher(Clock, "/clock", 10)
    try:
        while pub.get_subscription_count() < 1 and proc.poll() is None:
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
