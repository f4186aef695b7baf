"""The markers node's parameters at run time: read at start-up only, so a change is refused
with the reason (before: reported successful, with no effect); the old value stays."""
import pytest

from ros_helpers import Monitor, new_domain, start, stop
from test_attacks import _param_msg, _Services, _value

pytestmark = pytest.mark.ros


def test_markers_refuses_runtime_changes_with_the_reason(tmp_path):
    from rcl_interfaces.srv import GetParameters, SetParameters

    domain = new_domain()
    proc = start("snake_glider_sim", "markers", {"rate_hz": 20.0}, domain,
                 tmp_path / "markers.log")
    mon = Monitor(domain)
    srv = _Services(mon)
    try:
        for name, value in (("rate_hz", 50.0), ("trail_length", 10), ("forces", False),
                            ("force_scale_m_per_n", 1e300)):
            r = srv.call(SetParameters, "/markers/set_parameters",
                         SetParameters.Request(parameters=[_param_msg(name, value)]), 60)
            assert not r.results[0].successful, (name, r)
            # (read at start-up only: read-only parameters, refused by rclpy)
            assert f"read-only parameter: {name}" in r.results[0].reason, r.results[0].reason
        got = srv.call(GetParameters, "/markers/get_parameters",
                       GetParameters.Request(names=["rate_hz"]), 60)
        assert _value(got.values[0]) == 20.0
        assert proc.poll() is None
    finally:
        mon.close()
        assert stop(proc) == 0
