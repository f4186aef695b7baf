"""Every run-time parameter of the simulator, switched back and forth many times in lockstep
and in paced mode with a controller running: the states keep coming after every switch.

(Before: a lockstep sim at real_time_factor 1.0 switched to 0.0 stopped for good when the
controller's answer to the current state had already arrived: nothing asked again.)
"""
import pytest

from ros_helpers import Monitor, new_domain, start, stamp, stop
from ros_helpers import spin_for as _spin_for
from test_attacks import _param_msg, _Services

pytestmark = pytest.mark.ros

#: (parameter, values to cycle through); the run's own value last, so every switch pair
#: returns to the starting configuration.
SWITCHES = [
    ("real_time_factor", [0.0, 1.0]),
    ("real_time_factor", [0.0, 5.0]),
    ("lockstep", None),               # (flipped: the other mode and back)
    ("rate_hz", [50.0, 100.0]),
    ("step_dt", [0.0005, 0.001]),
    ("wait_for_command", [False, True]),
    ("min_subscribers", [1, 0]),
    ("wait_for_nodes", ["test_monitor", ""]),
    ("command_timeout_s", [0.2, 0.5]),
    ("max_effort", [0.02, 0.05]),
    ("divergence_deg", [85.0, 80.0]),
    ("on_divergence", ["reset", "freeze"]),
    ("wind_x_m_s", [1.0, 0.0]),
    ("gusts", ["1.0,4,lateral,0", ""]),
    ("end_time_s", [1e9, 0.0]),
]
REPEATS = 4


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "paced"])
def test_every_runtime_switch_keeps_the_states_coming(tmp_path, lockstep):
    from rcl_interfaces.srv import SetParameters

    domain = new_domain()
    sim = start("snake_glider_sim", "sim", {"lockstep": str(lockstep).lower(),
                                            "initial_condition": "fixed_point",
                                            "on_divergence": "freeze"},
                domain, tmp_path / "sim.log")
    lqr = start("snake_glider_control", "lqr", {}, domain, tmp_path / "lqr.log")
    mon = Monitor(domain)
    srv = _Services(mon)
    try:
        assert mon.spin_until(lambda m: stamp(m) > 0.2, 90), (tmp_path / "sim.log").read_text()
        switches = 0
        for name, values in SWITCHES:
            if values is None:
                values = [not lockstep, lockstep]
            for _ in range(REPEATS):
                for value in values:
                    r = srv.call(SetParameters, "/sim/set_parameters",
                                 SetParameters.Request(parameters=[_param_msg(name, value)]))
                    assert all(x.successful for x in r.results), (name, value, r)
                    switches += 1
                    # States keep coming: time moves on by at least three periods after the
                    # switch (a deadlocked sim publishes nothing, or the same stamp again).
                    t0 = stamp(mon.states[-1])
                    ok = mon.spin_until(lambda m: stamp(m) >= t0 + 0.03 - 1e-9, 30)
                    assert ok, (f"no new state within 30 s after {name} := {value!r} "
                                f"(switch {switches}); sim alive: {sim.poll() is None}\n"
                                + (tmp_path / "sim.log").read_text()[-2000:])
            _spin_for(mon, 0.01)
        assert sim.poll() is None and lqr.poll() is None
        log = (tmp_path / "sim.log").read_text()
        assert "Traceback" not in log and "callback error" not in log.lower()
    finally:
        mon.close()
        assert stop(lqr) == 0
        assert stop(sim) == 0
