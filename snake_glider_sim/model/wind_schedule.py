"""The wind of a simulator run, ROS-free: a steady wind plus two sources of 1-cosine gusts,
those scheduled from the start (the sim's ``gusts`` parameter: times since the last reset,
they come back after every reset) and those started while it runs (the ``start_gust``
service: a reset clears them). Gusts that have ended are dropped when a new one starts;
at most MAX_GUSTS at a time bounds the cost of a period.
"""
from __future__ import annotations

import math

from .errors import ModelInputError
from .wind import Gust, Wind

#: Most gusts one simulator holds at a time (both sources together).
MAX_GUSTS = 100
#: Latest start of a gust after the current sim time, s.
MAX_GUST_DELAY_S = 1.0e6


class WindSchedule:
    """Steady wind ``steady_m_s`` (inertial, m/s) and the ``scheduled`` gusts (model.wind.Gust,
    start times in sim time since the reset); :meth:`start` adds one while the run goes on.

    Parameters
    ----------
    steady_m_s : sequence of 3 float
        Steady wind, inertial frame, m/s.
    scheduled : sequence of Gust
        Gusts of the run from its start.
    """

    def __init__(self, steady_m_s, scheduled=()):
        self.steady_m_s = tuple(steady_m_s)
        self.scheduled = list(scheduled)
        self.started = []

    def wind(self):
        """The model.wind.Wind of the steady wind and every gust of both sources."""
        return Wind(list(self.steady_m_s), tuple(self.scheduled) + tuple(self.started))

    def start(self, t, delay_s, peak_m_s, length_m, direction, encounter_speed_m_s=0.0):
        """Start a gust ``delay_s`` after the sim time ``t`` (s), model.wind.Gust's numbers
        (``encounter_speed_m_s`` 0: Gust's default); the ended gusts of this source dropped.

        Returns
        -------
        Gust
            The gust started.

        Raises
        ------
        ModelInputError
            A delay outside 0..MAX_GUST_DELAY_S, numbers Gust refuses, or more than
            MAX_GUSTS gusts at a time (nothing is started).
        """
        delay = float(delay_s)
        if not (math.isfinite(delay) and 0.0 <= delay <= MAX_GUST_DELAY_S):
            raise ModelInputError(f"delay_s must be in 0..{MAX_GUST_DELAY_S:g} s, got "
                                  f"{delay!r}")
        speed = float(encounter_speed_m_s)
        extra = {} if speed == 0.0 else {"encounter_speed_m_s": speed}
        gust = Gust(t + delay, float(peak_m_s), float(length_m),
                    tuple(float(v) for v in direction), **extra)
        started = [g for g in self.started if g.end_s > t] + [gust]
        if len(self.scheduled) + len(started) > MAX_GUSTS:
            self.started = started[:-1]
            raise ModelInputError(f"at most {MAX_GUSTS} gusts at a time (the gusts "
                                  "parameter's and this service's together)")
        self.started = started
        return gust
