"""The joint command a simulator holds between its periods (zero-order hold), ROS-free.

ros2_control's command interfaces, one per mode: ``effort`` (joint torques, N m, clamped to
a limit) or ``position`` (joint angles with their rates and accelerations: the prescribed
shape, rad, rad/s, rad/s^2), the latter also as a timed joint trajectory sampled at each
period's start (:mod:`.joint_trajectory`). Joints are addressed by name, in any order. A
command that cannot be taken raises :class:`CommandRefused` with its kind (one of REFUSALS)
and what is wrong; the held command is then unchanged.

The simulator node (snake_glider_sim.nodes.sim) turns messages into these calls; the
integration of a period with the held command is :meth:`CommandHold.advance` over a
:class:`.stepper.ChainSimulator`.
"""
from __future__ import annotations

import math

import numpy as np

from . import joint_trajectory
from .errors import ModelInputError

#: Kinds of refused (or clamped) commands (the simulator counts them on its diagnostics).
REFUSALS = ("wrong_joint_count", "unknown_joint_names", "non_finite", "wrong_mode",
            "out_of_order_stamp", "effort_clamped", "oversized", "malformed",
            "bad_trajectory")
#: A command stamped this much before the last accepted one is out of order, s.
STAMP_SLACK_S = 1e-9


class CommandRefused(Exception):
    """A command that was not taken: ``kind`` (one of REFUSALS) and ``detail`` (why)."""

    def __init__(self, kind, detail):
        super().__init__(f"{kind}: {detail}")
        self.kind, self.detail = kind, detail


#: The refusal of a trajectory point without one value per joint.
_PER_JOINT = "every trajectory point must hold one position, velocity and acceleration per joint"


class CommandHold:
    """The command held for a chain from its state ``x`` on (a reset makes a new one).

    Parameters
    ----------
    model : ChainModel
        The plant (its joint names and shape maps).
    mode : {"effort", "position"}
        The command interface.
    x : ndarray
        The state the hold starts from: zero torques, or the state's own shape held with
        zero acceleration.

    Attributes
    ----------
    effort : ndarray
        Joint torques in model order, N m (effort mode).
    shape : tuple of ndarray
        Prescribed shape angles, rates and accelerations (rad, rad/s, rad/s^2; position mode).
    trajectory : JointTrajectory or None
        The joint trajectory being followed (position mode).
    last_stamp_s : float
        Stamp of the newest accepted command, s of sim time (capped at the sim time).
    """

    def __init__(self, model, mode, x):
        if mode not in ("effort", "position"):
            raise ModelInputError(f"mode must be 'effort' or 'position', got {mode!r}")
        self.model = model
        self.position_mode = mode == "position"
        n_j = model.n_joints
        s = model.slices
        self.effort = np.zeros(n_j)
        self.shape = (x[s["theta"]].copy(), x[s["theta_dot"]].copy(), np.zeros(n_j))
        self.trajectory = None
        self.last_stamp_s = -math.inf
        self._index = {name: i for i, name in enumerate(model.joint_names)}

    # ------------------------------------------------------------------ taking commands
    def joint_order(self, names, what=""):
        """Model indices of the joints ``names`` (each joint once, any order).

        Raises
        ------
        CommandRefused
            ``wrong_joint_count`` or ``unknown_joint_names``.
        """
        names, n_j = list(names), self.model.n_joints
        if len(names) != n_j:
            raise CommandRefused("wrong_joint_count", f"{what}{len(names)} joint names for "
                                 f"{n_j} joints")
        if sorted(names) != sorted(self.model.joint_names):
            raise CommandRefused("unknown_joint_names", f"{what}joint names {names} are not "
                                 f"{list(self.model.joint_names)}")
        return [self._index[name] for name in names]

    def _check_stamp(self, stamp_s, what):
        if stamp_s < self.last_stamp_s - STAMP_SLACK_S:
            raise CommandRefused("out_of_order_stamp", f"{what} {stamp_s:.3f} s is older than "
                                 f"the last accepted command ({self.last_stamp_s:.3f} s)")

    def take_command(self, names, mode, arrays, stamp_s, max_effort, mode_label=None):
        """Hold a command of ``mode`` ("effort", "position"; anything else is refused, shown
        as ``mode_label``): ``arrays`` = (effort,) in effort mode, (position, velocity,
        acceleration) in position mode, each one value per joint of ``names``; stamped
        ``stamp_s`` (s of sim time). A position command replaces a trajectory.

        Returns
        -------
        str or None
            Why the torques were clamped to ``max_effort`` (N m), or None: the command is
            taken either way.

        Raises
        ------
        CommandRefused
            The command is not taken (kinds: joint count or names, mode, non-finite values,
            out-of-order stamp).
        """
        n_j = self.model.n_joints
        order = self.joint_order(names)
        mine = "position" if self.position_mode else "effort"
        if mode != mine:
            raise CommandRefused("wrong_mode", f"mode {mode if mode_label is None else mode_label}"
                                 f" while the simulator is in '{mine}' mode")
        arrays = [np.asarray(a, dtype=float) for a in arrays]
        if any(a.size != n_j for a in arrays):
            raise CommandRefused("wrong_joint_count", "value arrays must hold one value per "
                                 "joint (position mode: position, velocity and acceleration)")
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise CommandRefused("non_finite", "NaN or infinite values")
        self._check_stamp(stamp_s, "stamp")
        clamped = None
        if mode == "effort":
            values = arrays[0]
            if np.any(np.abs(values) > max_effort):
                clamped = f"|effort| above max_effort = {max_effort:g} N m"
            effort = np.empty(n_j)
            effort[order] = np.clip(values, -max_effort, max_effort)
            self.effort = effort
        else:
            q, qd, qdd = (np.empty(n_j) for _ in range(3))
            q[order], qd[order], qdd[order] = arrays
            self.set_shape(q, qd, qdd)
            self.trajectory = None  # (the latest message commands: this one)
        return clamped

    def take_trajectory(self, names, points, stamp_s, t):
        """Follow a joint trajectory from now on (position mode): ``points`` a sequence of
        (positions, velocities, accelerations, time_from_start_s), each point at ``stamp_s``
        + time_from_start (a zero stamp: the sim time ``t``, ros2_control's "start now").
        It replaces the trajectory or command before it.

        Raises
        ------
        CommandRefused
            Not taken (joint names, mode, number of points, values per point, non-finite
            or non-increasing times, out-of-order stamp).
        """
        n_j = self.model.n_joints
        order = self._check_trajectory_head(names, len(points))
        if any(len(p[0]) != n_j or len(p[1]) != n_j or len(p[2]) != n_j for p in points):
            raise CommandRefused("wrong_joint_count", _PER_JOINT)
        values = np.empty((3, len(points), n_j))
        for k, p in enumerate(points):
            values[0, k], values[1, k], values[2, k] = p[0], p[1], p[2]
        self._take_trajectory(order, np.array([p[3] for p in points]), values, stamp_s, t)

    def take_trajectory_values(self, names, times_from_start_s, values, stamp_s, t):
        """:meth:`take_trajectory` with the points as arrays: ``times_from_start_s`` (K,)
        and ``values`` (3, K, n_joints), positions, velocities and accelerations in the
        order of ``names`` (the simulator's fast path: no per-point objects)."""
        order = self._check_trajectory_head(names, len(times_from_start_s))
        if values.shape != (3, len(times_from_start_s), self.model.n_joints):
            raise CommandRefused("wrong_joint_count", _PER_JOINT)
        self._take_trajectory(order, times_from_start_s, values, stamp_s, t)

    def _take_trajectory(self, order, times_from_start_s, values, stamp_s, t):
        """The end of both: ``values`` (message order, checked) to the model's joint order,
        the trajectory built and its stamp checked (CommandRefused), then followed."""
        if order != list(range(len(order))):  # (in the message's order: to the model's)
            ordered = np.empty_like(values)
            ordered[:, :, order] = values
            values = ordered
        start = t if stamp_s == 0.0 else stamp_s
        times = start + np.asarray(times_from_start_s, dtype=float)
        try:
            trajectory = joint_trajectory.JointTrajectory(times, *values)
        except ModelInputError as exc:
            kind = "non_finite" if "NaN" in str(exc) else "bad_trajectory"
            raise CommandRefused(kind, str(exc)) from None
        self._check_stamp(start, "trajectory stamp")
        self.trajectory = trajectory

    def _check_trajectory_head(self, names, count):
        """The joint order of a trajectory's ``names`` (model index of each), once its names,
        the mode and its number of points ``count`` are checked (CommandRefused)."""
        order = self.joint_order(names, "trajectory: ")
        if not self.position_mode:
            raise CommandRefused("wrong_mode", "a joint trajectory while the simulator is in "
                                 "'effort' mode (trajectories are position commands)")
        if not 1 <= count <= joint_trajectory.MAX_POINTS:
            raise CommandRefused("bad_trajectory", f"{count} points (1.."
                                 f"{joint_trajectory.MAX_POINTS})")
        return order

    def book(self, stamp_s, t):
        """An accepted command stamped ``stamp_s`` at sim time ``t``: the newest stamp, capped
        at ``t`` (a command still in flight from before a reset, stamped ahead of the
        restarted clock, must not make every later one look old)."""
        self.last_stamp_s = max(self.last_stamp_s, min(stamp_s, t))

    def answered(self, t):
        """Whether a command for the state at sim time ``t`` has been accepted (lockstep)."""
        return self.last_stamp_s >= t - STAMP_SLACK_S

    def set_shape(self, q, qd, qdd):
        """The prescribed shape from joint angles, rates and accelerations (model order)."""
        m = self.model
        self.shape = (m.shape_from_joint_positions(q), m.shape_from_joint_positions(qd),
                      m.shape_from_joint_positions(qdd))

    def safe_state(self):
        """The watchdog's command: limp joints (zero torques), or the last shape held still
        (zero rates and accelerations); the trajectory dropped."""
        self.trajectory = None
        zeros = np.zeros(self.model.n_joints)
        self.effort = zeros.copy()
        self.shape = (self.shape[0], zeros, zeros.copy())

    # ------------------------------------------------------------------ the periods
    def advance(self, core, period_s, step_dt, divergence_deg):
        """One period of ``core`` (a ChainSimulator) with the held command: the torques, or
        the shape (the trajectory's at the period's start, when one is followed); after a
        position-mode period the shape held is the one reached. The core's outcome."""
        if not self.position_mode:
            return core.advance(period_s, step_dt, divergence_deg, tau=self.effort)
        if self.trajectory is not None:
            sample = self.trajectory.sample(core.t)
            if sample is not None:  # (none before its first point: the shape held)
                self.set_shape(*sample)
        outcome = core.advance(period_s, step_dt, divergence_deg, shape=self.shape)
        if outcome != "failed":
            s = self.model.slices
            self.shape = (core.x[s["theta"]].copy(), core.x[s["theta_dot"]].copy(),
                          self.shape[2])
        return outcome

    def torque(self, core, x):
        """The joint torques of state ``x`` under this command, N m (the state message's):
        the held ones, or those the prescribed shape's acceleration takes."""
        return self.effort if not self.position_mode else \
            core.prescribed_torque(x, self.shape[2])
