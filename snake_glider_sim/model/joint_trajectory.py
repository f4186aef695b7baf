"""Timed joint trajectories: what a position-controlled joint follows between commands.

ros2_control's convention for position-controlled joints (trajectory_msgs/JointTrajectory, as
its joint_trajectory_controller takes it): points with absolute times, each with the joint
positions, velocities and accelerations; between two points the joints follow the quintic
polynomial that meets both points' position, velocity and acceleration; after the last point
they hold its position (velocity and acceleration zero); before the first, the trajectory has
nothing to say. A controller that sends the shape ahead (the kinematic gait sends
``horizon_s`` of it with each state) keeps a real-time simulator on the intended shape while
its next message is late, instead of the held last command drifting off and snapping back.

Pure NumPy (no ROS): the simulator node turns messages into a :class:`JointTrajectory` and
samples it at the start of every publish period.
"""
from __future__ import annotations

import numpy as np

from .errors import ModelInputError

#: Most points one trajectory may have (the gait sends 7; 10 s at 100 Hz is 1000).
MAX_POINTS = 1000
#: Times this close are one time, s: a message stamp has whole nanoseconds, so a sim time
#: sent in a stamp and read back may differ from the original by a rounding.
TIME_TOLERANCE_S = 1e-9


class JointTrajectory:
    """Points of a joint trajectory, in the joint order of the model.

    Parameters
    ----------
    times_s : array_like, shape (K,)
        Absolute times of the points (s of sim time), strictly increasing, finite.
    positions, velocities, accelerations : array_like, shape (K, n_joints)
        Joint angles (rad), rates (rad/s) and accelerations (rad/s^2) at the points, finite.

    Raises
    ------
    ModelInputError
        Shapes that disagree, no points or more than MAX_POINTS, non-finite numbers, times
        that do not increase.
    """

    def __init__(self, times_s, positions, velocities, accelerations):
        t = np.asarray(times_s, dtype=float)
        arrays = [np.asarray(a, dtype=float) for a in (positions, velocities, accelerations)]
        if t.ndim != 1 or not 1 <= t.size <= MAX_POINTS:
            raise ModelInputError(f"a trajectory has 1..{MAX_POINTS} points, got "
                                  f"{t.size if t.ndim == 1 else t.shape}")
        shape = arrays[0].shape
        if len(shape) != 2 or shape[0] != t.size or any(a.shape != shape for a in arrays):
            raise ModelInputError("positions, velocities and accelerations must each hold one "
                                  "row of joint values per point")
        if not (np.all(np.isfinite(t)) and all(np.all(np.isfinite(a)) for a in arrays)):
            raise ModelInputError("trajectory has NaN or infinite values")
        if t.size > 1 and not np.all(np.diff(t) > TIME_TOLERANCE_S):
            raise ModelInputError("trajectory point times must increase strictly")
        self.times_s = t
        self.positions, self.velocities, self.accelerations = arrays

    @property
    def start_s(self):
        """Time of the first point, s."""
        return float(self.times_s[0])

    @property
    def end_s(self):
        """Time of the last point, s."""
        return float(self.times_s[-1])

    def sample(self, t_s):
        """(positions, velocities, accelerations) at time ``t_s`` (s), or None before the
        first point. Within TIME_TOLERANCE_S of a point's time: that point's values exactly
        (a time that went through a message stamp, whole nanoseconds, is the same time);
        between points: the quintic that meets both points' values; after the last: its
        position held."""
        times = self.times_s
        k = int(np.searchsorted(times, t_s + TIME_TOLERANCE_S, side="right")) - 1
        if k < 0:
            return None
        if abs(t_s - times[k]) <= TIME_TOLERANCE_S:
            return (self.positions[k].copy(), self.velocities[k].copy(),
                    self.accelerations[k].copy())
        if k == times.size - 1:
            zeros = np.zeros_like(self.positions[k])
            return self.positions[k].copy(), zeros, zeros.copy()
        return quintic(times[k], times[k + 1], t_s,
                       (self.positions[k], self.velocities[k], self.accelerations[k]),
                       (self.positions[k + 1], self.velocities[k + 1],
                        self.accelerations[k + 1]))


def quintic(t0_s, t1_s, t_s, start, end):
    """(position, velocity, acceleration) at ``t_s`` of the quintic polynomial on
    [t0_s, t1_s] that has ``start`` = (p0, v0, a0) at t0_s and ``end`` = (p1, v1, a1) at
    t1_s (arrays of joint values; the unique polynomial of degree 5 with these six
    conditions, written in s = (t - t0) / h)."""
    p0, v0, a0 = (np.asarray(v, dtype=float) for v in start)
    p1, v1, a1 = (np.asarray(v, dtype=float) for v in end)
    h = float(t1_s - t0_s)
    s = (float(t_s) - float(t0_s)) / h
    d = p1 - p0
    c1, c2 = v0 * h, 0.5 * a0 * h * h
    c3 = 10 * d - (6 * v0 + 4 * v1) * h - (1.5 * a0 - 0.5 * a1) * h * h
    c4 = -15 * d + (8 * v0 + 7 * v1) * h + (1.5 * a0 - a1) * h * h
    c5 = 6 * d - 3 * (v0 + v1) * h - 0.5 * (a0 - a1) * h * h
    p = p0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    dp = c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
    ddp = 2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
    return p, dp / h, ddp / (h * h)
