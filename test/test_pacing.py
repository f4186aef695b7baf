"""Real-time pacing (ros/pacing.py, issue #22): periods due on the wall clock, late ticks
caught up, a long stall skipped and counted. Synthetic wall times: no sleeping, no timing."""
import pytest

from snake_glider_sim.ros.pacing import WallPacer


def _ticks(pacer, times):
    return [pacer.due(t) for t in times]


def test_an_on_time_timer_takes_one_period_per_tick_with_jitter():
    p = WallPacer(1e-3)
    # ticks every 1 ms, each up to 0.4 ms early or late
    jitter = [0.0, 0.4, -0.4, 0.3, -0.2, 0.0, 0.45, -0.45]
    times = [(k + j) * 1e-3 for k, j in enumerate(jitter)]
    assert _ticks(p, times) == [(1, 0)] * len(times)


def test_late_ticks_are_caught_up_so_periods_equal_wall_time():
    p = WallPacer(1e-3)
    # a tick 3.2 ms late (the timer skipped the ones in between), then on time again
    times = [0.0, 1e-3, 2e-3, 5.2e-3, 6e-3, 7e-3]
    got = _ticks(p, times)
    assert got == [(1, 0), (1, 0), (1, 0), (3, 0), (1, 0), (1, 0)]
    # every period up to 7 ms is taken: 8 periods for 8 ms of wall time
    assert sum(t for t, _ in got) == 8


def test_a_stall_longer_than_the_catch_up_bound_is_skipped_and_counted():
    p = WallPacer(1e-3, max_catch_up=5)
    assert p.due(0.0) == (1, 0)
    assert p.due(0.1) == (5, 95)          # 100 periods due, 5 taken, 95 dropped
    assert p.due(0.101) == (1, 0)         # on the new schedule
    assert p.due(0.1012) == (0, 0)        # too early for the next one


def test_restart_starts_the_schedule_at_the_next_tick():
    p = WallPacer(1e-3)
    p.due(0.0)
    p.restart()                           # e.g. paused for 10 s
    assert p.due(10.0) == (1, 0)
    assert p.due(10.001) == (1, 0)


def test_bad_arguments_are_refused():
    for bad in (0.0, -1.0, float("nan"), float("inf"), "1"):
        with pytest.raises(ValueError, match="wall_period_s"):
            WallPacer(bad)
    for bad in (0, True, 1.5):
        with pytest.raises(ValueError, match="max_catch_up"):
            WallPacer(1e-3, bad)
