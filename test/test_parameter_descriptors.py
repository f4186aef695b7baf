"""Every node's parameters describe themselves (issue #19, item 3), over real processes, by
rcl_interfaces' ListParameters, DescribeParameters and GetParameters (what
``ros2 param describe`` calls): a description, the right type, the range of every number
that has one (FloatingPointRange / IntegerRange, as the node's own rule table says), and
read_only exactly for the parameters read at start-up only; rclpy then refuses a read-only
or out-of-range change itself, with its standard reason."""
import math

import pytest

from ros_helpers import Monitor, call_service, new_domain, start, stop

pytestmark = pytest.mark.ros

#: Parameters every rclpy node declares itself (not ours to describe).
RCLPY_OWN = ("use_sim_time", "start_type_description_service")


def _expected():
    """node name -> {parameter: (type, (lo, hi) or None, read_only)} from the nodes' tables."""
    from rcl_interfaces.msg import ParameterType as T

    from snake_glider_control import controllers as c, heading_node
    from snake_glider_sim.nodes import markers, record, sim

    types = {bool: T.PARAMETER_BOOL, int: T.PARAMETER_INTEGER, float: T.PARAMETER_DOUBLE,
             str: T.PARAMETER_STRING, list: T.PARAMETER_STRING_ARRAY}

    def entry(default, lo, hi, zero, read_only):
        rng = None
        if lo is not None and hi is not None and not isinstance(default, bool):
            rng = (min(lo, 0) if zero else lo, hi)
        return types[type(default)], rng, read_only

    out = {"sim": {n: entry(s.default, s.lo, s.hi, s.zero,
                            s.runtime not in (None, sim.NEXT_RESET))
                   for n, s in sim.PARAMETERS.items()}}
    out["sim"]["robot_description"] = (T.PARAMETER_STRING, None, False)
    for name, cls in (("lqr", c.LQRNode), ("torque_undulation", c.TorqueUndulationNode),
                      ("kinematic_gait", c.KinematicGaitNode), ("heading", heading_node.HeadingNode)):
        out[name] = {n: entry(r.default, r.lo, r.hi, r.zero, r.runtime is not None)
                     for n, r in cls.rules().items()}
    out["markers"] = {n: entry(d, lo, hi, False, True)
                      for n, (d, lo, hi, _) in markers.PARAMETERS.items()}
    out["markers"]["forces"] = (T.PARAMETER_BOOL, None, True)
    out["record"] = {n: entry(d, lo, hi, False, True)
                     for n, (d, lo, hi, _) in record.PARAMETER_DESCRIPTIONS.items()}
    return out


def test_every_node_describes_its_parameters(tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import (DescribeParameters, GetParameters, ListParameters,
                                    SetParameters)

    domain = new_domain()
    expected = _expected()
    procs = [start("snake_glider_sim", "sim", {}, domain, tmp_path / "sim.log"),
             start("snake_glider_sim", "record", {"output": str(tmp_path / "bag")}, domain,
                   tmp_path / "record.log"),
             start("snake_glider_sim", "markers", {}, domain, tmp_path / "markers.log")]
    procs += [start("snake_glider_control", name, {"n_links": 3}, domain,
                    tmp_path / f"{name}.log")
              for name in ("lqr", "torque_undulation", "kinematic_gait", "heading")]
    mon = Monitor(domain)
    try:
        for node, table in expected.items():
            listed = call_service(mon, ListParameters, f"/{node}/list_parameters",
                           ListParameters.Request()).result.names
            ours = sorted(n for n in listed if n not in RCLPY_OWN and "." not in n)
            assert ours == sorted(table), (node, set(ours) ^ set(table))
            described = call_service(mon, DescribeParameters, f"/{node}/describe_parameters",
                              DescribeParameters.Request(names=ours)).descriptors
            values = call_service(mon, GetParameters, f"/{node}/get_parameters",
                           GetParameters.Request(names=ours)).values
            for name, d, v in zip(ours, described, values):
                kind, rng, read_only = table[name]
                what = f"{node}.{name}"
                assert d.name == name and len(d.description) > 10, what
                assert d.type == kind == v.type, (what, d.type, kind, v.type)
                assert d.read_only == read_only, what
                got = d.integer_range or d.floating_point_range
                if rng is None:
                    assert not got, what
                else:
                    assert len(got) == 1, what
                    assert (got[0].from_value, got[0].to_value) == pytest.approx(rng), what
                    assert got[0].step == 0 or kind == ParameterType.PARAMETER_INTEGER
        # rclpy itself refuses, with its reasons: a read-only parameter, and a number out of
        # its range (the node's own rules still judge everything inside the range).
        r = call_service(mon, SetParameters, "/sim/set_parameters", SetParameters.Request(parameters=[
            Parameter(name="n_links", value=ParameterValue(
                type=ParameterType.PARAMETER_INTEGER, integer_value=4))]))
        assert not r.results[0].successful and "read-only" in r.results[0].reason
        r = call_service(mon, SetParameters, "/sim/set_parameters", SetParameters.Request(parameters=[
            Parameter(name="rate_hz", value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=1e300))]))
        assert not r.results[0].successful and "rate_hz out of range" in r.results[0].reason
        r = call_service(mon, SetParameters, "/sim/set_parameters", SetParameters.Request(parameters=[
            Parameter(name="rate_hz", value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=50.0))]))
        assert r.results[0].successful, r.results[0].reason
        got = call_service(mon, GetParameters, "/sim/get_parameters",
                    GetParameters.Request(names=["rate_hz"])).values[0].double_value
        assert math.isclose(got, 50.0)
    finally:
        mon.close()
        codes = [stop(p) for p in procs]
    assert codes == [0] * len(procs), codes
