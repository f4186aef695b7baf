"""The simulator's core, without ROS: the chain flown one fixed publish period at a time.

:class:`ChainSimulator` holds what a fixed-rate simulator integrates: the model (with its
wind), the state ``x``, the time ``t`` on the grid of periods, the number of periods taken
and whether it still runs. :meth:`~ChainSimulator.advance` takes one period with the input
held over it (zero-order hold: joint torques, or in prescribed-shape mode the shape
acceleration), integrated by the classical RK4 of :func:`~.simulate.rk4_period` (one
compiled call per period, the wind at each stage's time), and stops the chain at its
divergence (|phi| or |psi| at the divergence angle, section 3) or at a non-finite state.
:meth:`~ChainSimulator.outputs` gives the numbers a state message carries, from the same
compiled kernels.

The ROS simulator node (:mod:`snake_glider_sim.nodes.sim`) hosts one: parameters become its
arguments, commands the held input, its outputs messages. :func:`~.zoh.simulate_zoh`,
the library's 100 Hz zero-order-hold loop, flies a controller with the same core, so the two
cannot drift apart.
"""
from __future__ import annotations

import math

import numpy as np

from . import kernels
from .errors import ModelInputError
from .simulate import rk4_period
from .wind import Gust, Wind

#: The status of a :class:`ChainSimulator` (the values of snake_glider_msgs/ChainState's).
RUNNING, DIVERGED, FAILED = 0, 1, 3

#: The flat wind encoding of still air (what the message kernels take for "no wind").
_STILL = np.zeros(3)


class ChainSimulator:
    """A chain flown one publish period at a time (the stepping rules of the sim node).

    Parameters
    ----------
    model : ChainModel
        The chain and its wind (``model.wind``; change it with :meth:`set_wind`).
    x0 : array_like, (model.state_size,)
        The state at t = 0.

    Attributes
    ----------
    x : ndarray
        The state now (the last finite one if integration failed).
    t : float
        Sim time, s: a whole number of periods since the start, on the grid of periods.
    steps : int
        Periods integrated since the start.
    status : int
        :data:`RUNNING`, :data:`DIVERGED` or :data:`FAILED` (integration stopped).
    """

    def __init__(self, model, x0):
        self.model = model
        self.x = model.check_state(x0, "x0").copy()
        self.t = 0.0
        self.steps = 0
        self.status = RUNNING
        self.failed_state = None
        self.set_wind(model.wind)

    # ------------------------------------------------------------------ wind
    def set_wind(self, wind):
        """Fly in ``wind`` (a :class:`~.wind.Wind`; None: still air) from now on."""
        self.model.wind = wind
        # The kernels' wind argument: None in still air (their windless specialisation, as
        # rk4_period passes it); the message numbers take the flat encoding (zeros: still).
        self._wind_array = self.model._wind_array(self.model.wind)
        self._wind_out = _STILL if self._wind_array is None else self._wind_array

    # ------------------------------------------------------------------ time
    @staticmethod
    def next_time(t, period_s):
        """``t + period_s`` on the grid of periods (repeated addition would drift: 600000
        additions of 1 ms miss 600 s by ~1e-8 s)."""
        return round(t / period_s + 1.0) * period_s

    @staticmethod
    def substeps(period_s, step_dt_s):
        """``(n_sub, dt)``: the RK4 steps of a period, the largest number of whole steps of
        at most ``step_dt_s`` (at least one) and their length, s."""
        n_sub = max(1, int(round(period_s / step_dt_s)))
        return n_sub, period_s / n_sub

    def tick_frozen(self, period_s):
        """One period of time with the state held (a stopped chain keeps the clock going)."""
        self.t = self.next_time(self.t, period_s)

    # ------------------------------------------------------------------ stepping
    def advance(self, period_s, step_dt_s, divergence_deg, tau=None, shape=None):
        """Integrate one period of ``period_s`` (RK4 steps of about ``step_dt_s``) with the
        input held, and stop the chain if it topples.

        Parameters
        ----------
        period_s, step_dt_s : float
            The publish period and the largest RK4 step, s (the caller has checked them).
        divergence_deg : float
            |phi| or |psi| at which the chain has toppled, deg.
        tau : array_like, (n - 1,), optional
            Joint torques, N m (torque mode).
        shape : tuple of three arrays, optional
            ``(theta, theta_dot, theta_ddot)`` at the period's start (prescribed-shape mode:
            the shape acceleration held).

        Returns
        -------
        str
            ``"stepped"``; ``"diverged"`` (stepped into a topple: status DIVERGED, the
            caller may reset instead); or ``"failed"`` (a step gave a non-finite state:
            status FAILED, ``x`` and ``t`` unchanged, the last finite state reached within
            the period in ``failed_state``).

        Raises
        ------
        ModelInputError
            The chain is stopped already (status not RUNNING).
        """
        if self.status != RUNNING:
            raise ModelInputError("the chain is stopped (diverged or failed): reset it")
        n_sub, dt = self.substeps(period_s, step_dt_s)
        # One compiled call per period: n_sub RK4 steps, the input held (zero-order).
        if shape is None:
            x, done = rk4_period(self.model, self.x, dt, n_sub, tau=tau, t0=self.t)
        else:
            x, done = rk4_period(self.model, self.x, dt, n_sub, shape=shape, t0=self.t)
        if done < n_sub:
            self.status = FAILED
            self.failed_state = x
            return "failed"
        self.x = x
        self.t = self.next_time(self.t, period_s)
        self.steps += 1
        limit = math.radians(divergence_deg)
        if abs(x[3]) >= limit or abs(x[4]) >= limit:
            self.status = DIVERGED
            return "diverged"
        return "stepped"

    # ------------------------------------------------------------------ outputs
    def prescribed_torque(self, x, theta_ddot):
        """Joint torques (N m) that realise ``theta_ddot`` at state ``x`` and the time now
        (inverse dynamics, compiled; the wind at ``t``)."""
        return kernels.prescribed_torque_wind(
            self.model._plant, np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(theta_ddot, dtype=np.float64), float(self.t),
            self._wind_array)

    def outputs(self, x, effort, out):
        """Fill ``out`` with the numbers of a state message for ``x`` at the time now, in
        the layout of :func:`output_layout` followed by the wind velocity at ``t``
        (inertial, m/s: 3 numbers); ``effort`` (N m) is the joint torque it reports.

        Returns
        -------
        bool
            Whether every number is finite (``out`` is then what a message may carry).
        """
        t = float(self.t)
        # The wind at the stamp (inertial, m/s: steady part plus the gusts blowing now) first:
        # the kernel checks every number of ``out`` (a fresh buffer's leftovers would count).
        out[-3:] = 0.0 if self._wind_array is None else self.model.wind.velocity(t)
        ok = kernels.outputs_wind(self.model._plant, np.ascontiguousarray(x, dtype=np.float64),
                                  np.ascontiguousarray(effort, dtype=np.float64), out, t,
                                  self._wind_out)
        return bool(ok)

    def load_kernels(self):
        """Load every compiled kernel a period and its message use now (from Numba's disk
        cache, ~0.1 s each on the first call), not in the first periods; both wind
        specialisations, since a gust may start later."""
        m, x = self.model, self.x
        zero = np.zeros(m.n_joints)
        s = m.slices
        rk4_period(m, x, 1e-4, 1, tau=zero, t0=self.t)
        rk4_period(m, x, 1e-4, 1, shape=(x[s["theta"]], x[s["theta_dot"]], zero), t0=self.t)
        self.prescribed_torque(x, zero)
        self.outputs(x, zero, np.empty(output_size(m.n)))
        if self._wind_array is None:
            gusty = Wind((0.0, 0.0, 0.0), (Gust(0.0, 1.0, 1.0),)).to_array()
            kernels.rk4_period_torque(m._plant, x, zero, 1e-4, 1, 0.0, gusty)
            kernels.rk4_period_prescribed(m._plant, x, x[s["theta"]], x[s["theta_dot"]], zero,
                                          1e-4, 1, 0.0, gusty)
            kernels.prescribed_torque_wind(m._plant, x, zero, 0.0, gusty)


def output_layout(n_links):
    """Slices of the vector :meth:`ChainSimulator.outputs` fills (before the wind, its last
    three numbers), by the name of the ChainState field each fills."""
    return kernels.output_layout(n_links)


def output_size(n_links):
    """Length of the vector :meth:`ChainSimulator.outputs` fills (the layout and the wind)."""
    return max(s.stop for s in output_layout(n_links).values()) + 3


def kernels_cached():
    """Whether the compiled kernels are in Numba's on-disk cache already (True), will be
    compiled on first use (False: about a minute on 2 cores, e.g. a fresh installation's
    first start), or None if that cannot be told."""
    return kernels.kernels_cached()
