"""Real-time pacing of the simulator: sim time kept on wall time (issue #22).

A timer tick that comes late (the process was descheduled, a callback ran long) would, with
one period per tick, leave sim time behind wall time for good: at 1 kHz about 1 % of the
ticks came late and 990 states were published per wall second. :class:`WallPacer` keeps a
schedule of when each period is due on the wall clock; each tick takes every period that is
due (caught up, back to back), at most ``max_catch_up`` of them, and drops the rest of a
longer stall (skipped: the schedule jumps to now), counting both.
"""
from __future__ import annotations

import math

#: Most periods one timer tick takes (itself and the late ones caught up); a longer stall
#: is skipped, not replayed in a burst that would flood the readers.
MAX_CATCH_UP = 50


class WallPacer:
    """When the simulator's periods are due on the wall clock.

    Parameters
    ----------
    wall_period_s : float
        Wall time per publish period, s (> 0): ``1 / (rate_hz * real_time_factor)``.
    max_catch_up : int
        Most periods per tick (>= 1).
    """

    def __init__(self, wall_period_s, max_catch_up=MAX_CATCH_UP):
        if not (isinstance(wall_period_s, (int, float)) and math.isfinite(wall_period_s)
                and wall_period_s > 0):
            raise ValueError(f"wall_period_s must be a positive number, got {wall_period_s!r}")
        if isinstance(max_catch_up, bool) or not isinstance(max_catch_up, int) \
                or max_catch_up < 1:
            raise ValueError(f"max_catch_up must be an integer >= 1, got {max_catch_up!r}")
        self.wall_period_s = float(wall_period_s)
        self.max_catch_up = max_catch_up
        self._next = None    # wall time the next period is due, s

    def restart(self):
        """The schedule starts again at the next tick (after a pause, a wait, a reset)."""
        self._next = None

    def due(self, now_s):
        """Periods due at this tick (wall time ``now_s``, s).

        A tick up to half a period early takes its period (the timer's own jitter), so an
        on-time timer gives one period per tick.

        Returns
        -------
        take : int
            Periods to take now: 0, 1, or more (the late ones caught up), at most
            ``max_catch_up``.
        skipped : int
            Periods dropped beyond ``max_catch_up`` (sim time falls behind by these).
        """
        if self._next is None:
            self._next = now_s
        behind = now_s - self._next
        if behind < -0.5 * self.wall_period_s:
            return 0, 0
        periods = int(math.floor(behind / self.wall_period_s + 0.5)) + 1
        take = min(periods, self.max_catch_up)
        self._next += periods * self.wall_period_s
        return take, periods - take
