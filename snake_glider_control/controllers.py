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
        # (all points at once, the first at t itself: row k the same numbers as values() at
        # t + ahead_s[k], the state's command first; the joint matrix applied as one product)
        L_T = self.model.joint_matrix.T
        arrays = [v @ L_T for v in self.gait.at_times(t + self.ahead_s)]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return self._refuse("law", "the law gives a non-finite command for this state")
        enc = self._trajectory_encoders.get(self.model.n)
        if enc is None:
            enc = self._trajectory_encoders[self.model.n] = cdr.TrajectoryEncoder(
                self.model.joint_names, self.ahead_s)
        self.trajectory_pub.publish(enc.encode(sec, nanosec, *arrays))
        self.after_command(sec, nanosec)


def lqr_main(argv=None):
    return runtime.run_node(LQRNode, argv)


def torque_undulation_main(argv=None):
    return runtime.run_node(TorqueUndulationNode, argv)


def kinematic_gait_main(argv=None):
    return runtime.run_node(KinematicGaitNode, argv)
