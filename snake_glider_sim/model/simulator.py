"""The simulator core, ROS-free: one chain's run as the simulator node hosts it.

:class:`Simulator` joins the parts the node used to hold itself: the integration core
(:class:`.stepper.ChainSimulator`: state, time, one period at a time, divergence), the held
command (:class:`.command_hold.CommandHold`), the wind and its gusts
(:class:`.wind_schedule.WindSchedule`); and the rules of a run: the initial condition of a
reset, pause, an end time, the freeze at the last state that gave a finite message, and, in
lockstep, no step without the command of the current state. The node (snake_glider_sim.nodes.sim) turns parameters into ``cfg``, messages
and services into these calls, and :meth:`Simulator.state_values` into message bytes.

``cfg`` is the simulator's parameter dict (names and units: docs/ros_interface.md), checked
by the node's rules before it gets here.
"""
from __future__ import annotations

import numpy as np

from . import stepper
from .chain import ChainModel
from .command_hold import CommandHold
from .gait import TravellingWaveGait
from .heading import heading as chain_heading
from .simulate import initial_state, passive_initial_state
from .wind_schedule import WindSchedule

#: A run ends at end_time_s when the sim time is within this of it, s.
END_SLACK_S = 1e-9


class Simulator:
    """One simulated chain under a held command, as the simulator node runs it.

    Parameters
    ----------
    cfg : dict
        The simulator's parameters (n_links, initial_condition, command_mode, rate_hz,
        step_dt, divergence_deg, on_divergence, end_time_s, lockstep, wait_for_command,
        wind_x_m_s/_y_/_z_, phi_i_deg, psi_i_deg, velocity_deviation, passive_frequency_hz).
    params : Parameters
        The chain's physical parameters (a reset uses the ones set last).
    gusts_of : callable
        ``gusts_of(heading_rad)``: the scheduled gusts of the run (model.wind.Gust), a
        lateral direction resolved against the initial state's heading.

    Attributes
    ----------
    model, core, hold, wind
        The plant, the integration core, the held command, the wind schedule (new at each
        reset).
    paused : bool
        Paused by the user: time stands still (the state is still published).
    """

    def __init__(self, cfg, params, gusts_of):
        self.cfg, self.params, self._gusts_of = cfg, params, gusts_of
        self.paused = False
        self.reset(cfg["n_links"], cfg["initial_condition"])

    # The chain's state, time, period count and status: the core's.
    x = property(lambda self: self.core.x, lambda self, v: setattr(self.core, "x", v))
    t = property(lambda self: self.core.t)
    steps = property(lambda self: self.core.steps)
    status = property(lambda self: self.core.status,
                      lambda self, v: setattr(self.core, "status", v))

    def reset(self, n_links, initial_condition, phi_i_deg=None, psi_i_deg=None,
              velocity_deviation=None):
        """A new chain of ``n_links`` at time 0 from ``initial_condition`` ("perturbed":
        the fixed point with link 1 rotated by phi_i, psi_i deg and the velocity scaled by 1
        + velocity_deviation, each the parameter's unless given; "fixed_point"; "passive":
        the kinematic gait's shape at passive_frequency_hz). Clears the gusts started while
        running; the held command is the new state's (zero torques, its shape held).

        Raises
        ------
        ModelInputError
            A chain or an initial state the model refuses (nothing changes).
        """
        cfg = self.cfg
        model = ChainModel(n_links, self.params)
        if initial_condition == "passive":
            x = passive_initial_state(model, TravellingWaveGait(n_links,
                                                                cfg["passive_frequency_hz"]))
        else:
            fp = model.fixed_point()
            if initial_condition == "fixed_point":
                x = fp.state.copy()
            else:
                x = initial_state(
                    model, fp,
                    cfg["phi_i_deg"] if phi_i_deg is None else phi_i_deg,
                    cfg["psi_i_deg"] if psi_i_deg is None else psi_i_deg,
                    cfg["velocity_deviation"] if velocity_deviation is None
                    else velocity_deviation)
        self.model = model
        self.core = stepper.ChainSimulator(model, x)
        self.hold = CommandHold(model, cfg["command_mode"], x)
        self.initial_heading_rad = float(chain_heading(model, x))
        self.wind = WindSchedule(self.steady_wind(), self._gusts_of(self.initial_heading_rad))
        self.core.set_wind(self.wind.wind())
        self._good_x = x  # the last state known to give a finite message (the freeze point)
        self.values = np.empty(stepper.output_size(n_links))

    def steady_wind(self):
        """The parameters' steady wind, inertial, m/s."""
        return [self.cfg[f"wind_{c}_m_s"] for c in "xyz"]

    def update_wind(self):
        """The parameters' wind and scheduled gusts again (after a change); the gusts
        started while running stay."""
        self.wind.steady_m_s = tuple(self.steady_wind())
        self.wind.scheduled = list(self._gusts_of(self.initial_heading_rad))
        self.core.set_wind(self.wind.wind())

    def start_gust(self, delay_s, peak_m_s, length_m, direction, encounter_speed_m_s=0.0):
        """A gust from ``delay_s`` after now (WindSchedule.start; ModelInputError when
        refused, nothing started); the gust."""
        gust = self.wind.start(self.t, delay_s, peak_m_s, length_m, direction,
                               encounter_speed_m_s)
        self.core.set_wind(self.wind.wind())
        return gust

    # ------------------------------------------------------------------ the rules of a run
    def at_end(self):
        """Whether the run has reached end_time_s (0: it never ends)."""
        end = self.cfg["end_time_s"]
        return end > 0 and self.t >= end - END_SLACK_S

    def waiting(self, commanded):
        """No step yet: no first command (wait_for_command; ``commanded``: whether one came)
        or, in lockstep, none for the current state."""
        return (self.cfg["wait_for_command"] and not commanded) or \
            (self.cfg["lockstep"] and not self.hold.answered(self.t))

    def flying(self):
        """Running and not paused: a period may be integrated."""
        return not self.paused and self.status == stepper.RUNNING

    def advance(self):
        """Integrate one publish period with the held command: the core's outcome
        ("stepped", "diverged", "failed"). (What a toppled chain does next, freeze or reset,
        is the host's: on_divergence.)"""
        cfg = self.cfg
        return self.hold.advance(self.core, 1.0 / cfg["rate_hz"], cfg["step_dt"],
                                 cfg["divergence_deg"])

    def tick_frozen(self):
        """A period of a stopped chain: the clock goes on, the state stays."""
        self.core.tick_frozen(1.0 / self.cfg["rate_hz"])

    def status_now(self):
        """The state's status: PAUSED (2) while paused and running, else the core's."""
        return 2 if (self.paused and self.status == stepper.RUNNING) else self.status

    def output_values(self, x):
        """The numbers of the state message for ``x`` (ChainSimulator.outputs with the held
        command's torques; the wind filled in), or None if any would be non-finite."""
        out = self.values
        try:
            ok = self.core.outputs(x, self.hold.torque(self.core, x), out)
        except (ValueError, FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError):
            return None
        return out if ok else None

    def state_values(self):
        """``(values, status, failed_now)`` of the state to publish: no non-finite number is
        ever published (docs/failure_behaviour.md): a state that would give one freezes the
        chain at the last state that gave a finite message, status FAILED (``failed_now``:
        this call found it). ``values`` None only if even that state cannot (not for a
        checked initial state)."""
        values = self.output_values(self.x)
        status = self.status_now()
        failed_now = False
        if values is None:
            failed_now = True
            self.status = stepper.FAILED
            self.x = self._good_x
            values = self.output_values(self.x)
            if values is None:
                return None, stepper.FAILED, failed_now
            status = stepper.FAILED
        self._good_x = self.x
        return values, status, failed_now
