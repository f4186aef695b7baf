"""Controller nodes: ``ros2 run snake_glider_control lqr | torque_undulation |
kinematic_gait`` (and ``heading``: :mod:`.heading_node`).

Each subscribes to the simulator's ``state`` and answers every state with one
``joint_command`` (or, kinematic_gait with command_interface trajectory, one
``joint_trajectory``) stamped with that state's time: :class:`.controller_node.ControllerNode`.
"""
from __future__ import annotations

import math

import numpy as np
from snake_glider_msgs.msg import JointCommand

from snake_glider_sim.model import (ModelInputError, TravellingWaveGait, lqr_controller,
                                    torque_undulation_controller)
from snake_glider_sim.model.joint_trajectory import MAX_POINTS as MAX_TRAJECTORY_POINTS
from snake_glider_sim.ros import cdr, names, parameters, runtime

from .controller_node import ControllerNode

#: The kinematic gait prepares the trajectory of the next state when the last two states
#: were at most this far apart in sim time, ns (the simulator's slowest rate: 0.1 Hz).
MAX_PREPARED_PERIOD_NS = 10_000_000_000
#: Largest stamp second a message carries (int32).
MAX_STAMP_SEC = 2**31 - 1


class LQRNode(ControllerNode):
    """Equation (5) about the model's default fixed point."""

    min_links = 3

    def __init__(self, name="lqr"):
        super().__init__(name)

    def build(self, model):
        self.law = lqr_controller(model)

    def values(self, t, x):
        """(joint torques, N m,) of the law at (t, x)."""
        return (np.asarray(self.law(t, x), dtype=float),)


class TorqueUndulationNode(LQRNode):
    """Equation (6): LQR plus alpha_u h sin(2 pi f t); parameters amplitude, frequency_hz
    (both applied at run time: the law is rebuilt with the same gain)."""

    #: Largest amplitude (normalised: 1 gives the library's max_effort, 0.0005 N m RMS joint
    #: torque) and frequency, Hz, the node accepts.
    MAX_AMPLITUDE = 10.0
    MAX_FREQUENCY_HZ = 20.0

    @classmethod
    def rules(cls):
        return dict(super().rules(), **{
            "amplitude": parameters.ParameterRule(
                0.5, "normalised torque-undulation amplitude (1 = 0.0005 N m RMS joint torque)",
                0.0, cls.MAX_AMPLITUDE),
            "frequency_hz": parameters.ParameterRule(1.4, "torque-undulation frequency, Hz", 0.0,
                                                     cls.MAX_FREQUENCY_HZ, "Hz")})

    def __init__(self):
        super().__init__("torque_undulation")

    def build(self, model):
        self.law = torque_undulation_controller(
            model, amplitude=float(self.cfg["amplitude"]),
            frequency_hz=float(self.cfg["frequency_hz"]))

    def rebuild(self, model, law, gait, cfg):
        from snake_glider_sim.model import LQRController

        # The same gain and fixed point: only the periodic term changes.
        return LQRController(model, law.fixed_point, law.K, law.A, law.B, law.Q, law.R,
                             amplitude=float(cfg["amplitude"]),
                             frequency_hz=float(cfg["frequency_hz"]),
                             max_effort=law.max_effort), gait


class KinematicGaitNode(ControllerNode):
    """Equation (7) as position commands (joint angles, rates and accelerations); parameters
    frequency_hz, amplitude_rad, link1_in_wave (applied at run time: the wave is rebuilt, the
    next command is of the new wave at the state's time).

    ``command_interface`` ``joint_trajectory`` (default): for each state a
    trajectory_msgs/JointTrajectory on ``joint_trajectory`` stamped with the state's time,
    points every ``trajectory_step_s`` from the state's time to ``trajectory_horizon_s``
    ahead, which the simulator samples at its periods (a late answer costs nothing while the
    trajectory lasts); its first point is the state's command, so a lockstep glide is the
    same as with ``joint_command`` (one JointCommand per state)."""

    mode = JointCommand.MODE_POSITION
    #: Largest gait frequency the node accepts, Hz (the simulator's passive gait: 0.01..20).
    MAX_FREQUENCY_HZ = 20.0
    INTERFACES = ("joint_trajectory", "joint_command")

    @classmethod
    def rules(cls):
        restart = "cannot change at run time; restart the controller with the new value"
        return dict(super().rules(), **{
            "frequency_hz": parameters.ParameterRule(1.6, "travelling-wave frequency, Hz", 0.0,
                                                     cls.MAX_FREQUENCY_HZ, "Hz"),
            "amplitude_rad": parameters.ParameterRule(float(np.pi / 2), "wave amplitude A, rad "
                                                      "(pi/2 in the paper)", 0.0, float(np.pi),
                                                      "rad"),
            "link1_in_wave": parameters.ParameterRule(False, "link 1 takes part in the wave"),
            "command_interface": parameters.ParameterRule(
                "joint_trajectory", "joint_trajectory (timed points ahead, ros2_control's "
                "convention) or joint_command (one command per state)",
                choices=cls.INTERFACES, runtime=restart),
            "trajectory_horizon_s": parameters.ParameterRule(
                0.3, "how far ahead each trajectory reaches, s of sim time", 0.0, 10.0, "s",
                runtime=restart),
            "trajectory_step_s": parameters.ParameterRule(
                0.05, "time between two trajectory points, s", 0.001, 10.0, "s",
                runtime=restart)})

    def __init__(self):
        super().__init__("kinematic_gait")
        if self.cfg["command_interface"] == "joint_trajectory":
            from trajectory_msgs.msg import JointTrajectory

            step, horizon = self.cfg["trajectory_step_s"], self.cfg["trajectory_horizon_s"]
            count = 1 + int(math.ceil(horizon / step - 1e-9))
            if count > MAX_TRAJECTORY_POINTS:
                raise ModelInputError(
                    f"trajectory_horizon_s / trajectory_step_s gives {count} points per "
                    f"trajectory, more than {MAX_TRAJECTORY_POINTS}")
            self.ahead_s = step * np.arange(count)
            self.trajectory_pub = self.create_publisher(JointTrajectory,
                                                        names.TRAJECTORY_TOPIC, 10)
            self._trajectory_encoders = {}
            self._next = None  # (sec, nanosec, t, gait, model, bytes) of the expected state
            self._last_stamp_ns = None

    def build(self, model):
        self.gait = self._gait(model, self.cfg)

    @staticmethod
    def _gait(model, cfg):
        return TravellingWaveGait(model.n, float(cfg["frequency_hz"]),
                                  float(cfg["amplitude_rad"]), bool(cfg["link1_in_wave"]))

    def rebuild(self, model, law, gait, cfg):
        return law, self._gait(model, cfg)

    def values(self, t, x):
        """Joint angles, rates and accelerations (rad, rad/s, rad/s^2) of eq. (7) at t (s)."""
        th, thd, thdd = self.gait(t)
        L = self.model.joint_matrix
        return L @ th, L @ thd, L @ thdd

    def publish_command(self, sec, nanosec, t, x):
        if self.cfg["command_interface"] == "joint_command":
            return super().publish_command(sec, nanosec, t, x)
        # The wave depends on time only: the trajectory of the state expected next was made
        # after the last one was sent (_prepare_next), so that a lockstep simulator waiting
        # for it does not wait for the arithmetic too. Taken only when the stamp, the time
        # and the wave are the ones it was made for; else made now (the same bytes).
        ready, self._next = self._next, None
        if ready is not None and ready[:3] == (sec, nanosec, t) and ready[3] is self.gait \
                and ready[4] is self.model:
            data = ready[5]
        else:
            data = self._trajectory_bytes(sec, nanosec, t)
        if data is None:
            return self._refuse("law", "the law gives a non-finite command for this state")
        self.trajectory_pub.publish(data)
        self.after_command(sec, nanosec)
        self._prepare_next(sec, nanosec)

    def _trajectory_bytes(self, sec, nanosec, t):
        """The JointTrajectory bytes for a state stamped (sec, nanosec) at time t (s): points
        every trajectory_step_s from t, the first the state's command; None if non-finite."""
        # (all points at once: row k the same numbers as values() at t + ahead_s[k]; the
        # joint matrix applied as one product)
        L_T = self.model.joint_matrix.T
        arrays = [v @ L_T for v in self.gait.at_times(t + self.ahead_s)]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return None
        enc = self._trajectory_encoders.get(self.model.n)
        if enc is None:
            enc = self._trajectory_encoders[self.model.n] = cdr.TrajectoryEncoder(
                self.model.joint_names, self.ahead_s)
        return enc.encode(sec, nanosec, *arrays)

    def _prepare_next(self, sec, nanosec):
        """Make the trajectory of the state one period (the last two stamps apart) later."""
        stamp_ns = sec * 1_000_000_000 + nanosec
        last, self._last_stamp_ns = self._last_stamp_ns, stamp_ns
        if last is None or not 0 < stamp_ns - last <= MAX_PREPARED_PERIOD_NS:
            return
        next_sec, next_nanosec = divmod(2 * stamp_ns - last, 1_000_000_000)
        if next_sec > MAX_STAMP_SEC:
            return
        # (the time as the node computes it from a state's stamp: _on_state_values)
        t = next_sec + next_nanosec * 1e-9
        self._next = (next_sec, next_nanosec, t, self.gait, self.model,
                      self._trajectory_bytes(next_sec, next_nanosec, t))


def lqr_main(argv=None):
    return runtime.run_node(LQRNode, argv)


def torque_undulation_main(argv=None):
    return runtime.run_node(TorqueUndulationNode, argv)


def kinematic_gait_main(argv=None):
    return runtime.run_node(KinematicGaitNode, argv)
