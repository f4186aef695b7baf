"""Controller nodes: ``ros2 run snake_glider_control lqr | torque_undulation | kinematic_gait``.

Each subscribes to the simulator's ``state`` and answers every state with one
``joint_command`` stamped with that state's time (so a lockstep simulator can advance). The
controller law comes from the model library; this file only moves numbers between messages
and that law. Joints are addressed by name.
"""
from __future__ import annotations

import numpy as np

from snake_glider_sim.nodes import common

from rclpy.node import Node  # noqa: E402

from snake_glider_msgs.msg import ChainState, JointCommand  # noqa: E402

from snake_glider_sim.model import (ChainModel, ModelInputError, TravellingWaveGait,  # noqa: E402
                                    lqr_controller, torque_undulation_controller)


class ControllerNode(Node):
    """Base: lazily builds the law for the n_links of the first state (or the parameter)."""

    mode = JointCommand.MODE_EFFORT

    def __init__(self, name):
        super().__init__(name)
        self.declare_parameter("n_links", 0)  # 0: take it from the first state message
        n = self.get_parameter("n_links").value
        if not isinstance(n, int) or (n != 0 and n < self.min_links):
            raise ModelInputError(f"parameter n_links must be 0 (from the state) or an integer "
                                  f">= {self.min_links}, got {n!r}")
        self.model = None
        self.pub = self.create_publisher(JointCommand, common.COMMAND_TOPIC, 10)
        self.create_subscription(ChainState, common.STATE_TOPIC, self._on_state, 10)
        if n:
            self._build(n)

    min_links = 2

    def _build(self, n):
        self.model = ChainModel(n)
        self.build(self.model)
        self.get_logger().info(f"{self.get_name()}: ready for n_links={n}")

    def _on_state(self, msg):
        if msg.status != ChainState.STATUS_RUNNING:
            return
        if self.model is None:
            try:
                self._build(int(msg.n_links))
            except ModelInputError as exc:
                self.get_logger().error(str(exc), throttle_duration_sec=5.0)
                return
        if msg.n_links != self.model.n:
            self.get_logger().error(f"state has n_links={msg.n_links}, this controller was "
                                    f"built for {self.model.n}; rebuilding")
            self._build(int(msg.n_links))
        t = common.msg_to_time(msg.header.stamp)
        cmd = JointCommand()
        cmd.header.stamp = msg.header.stamp
        cmd.mode = self.mode
        cmd.joint_names = list(self.model.joint_names)
        try:
            self.fill(cmd, t, common.state_from_msg(self.model, msg))
        except ModelInputError as exc:
            self.get_logger().error(f"state refused: {exc}", throttle_duration_sec=5.0)
            return
        self.pub.publish(cmd)


class LQRNode(ControllerNode):
    """Equation (5) about the model's default fixed point."""

    min_links = 3

    def __init__(self, name="lqr"):
        super().__init__(name)

    def build(self, model):
        self.law = lqr_controller(model)

    def fill(self, cmd, t, x):
        tau = self.law(t, x)
        cmd.effort = [float(v) for v in tau]


class TorqueUndulationNode(LQRNode):
    """Equation (6): LQR plus alpha_u h sin(2 pi f t); parameters amplitude, frequency_hz."""

    def __init__(self):
        self._amplitude = None
        super().__init__("torque_undulation")

    def build(self, model):
        if self._amplitude is None:
            self.declare_parameter("amplitude", 0.5)
            self.declare_parameter("frequency_hz", 1.4)
            self._amplitude = True
        self.law = torque_undulation_controller(
            model, amplitude=float(self.get_parameter("amplitude").value),
            frequency_hz=float(self.get_parameter("frequency_hz").value))


class KinematicGaitNode(ControllerNode):
    """Equation (7) as position commands (joint angles, rates and accelerations)."""

    mode = JointCommand.MODE_POSITION

    def __init__(self):
        self._declared = False
        super().__init__("kinematic_gait")

    def build(self, model):
        if not self._declared:
            self.declare_parameter("frequency_hz", 1.6)
            self.declare_parameter("amplitude_rad", float(np.pi / 2))
            self.declare_parameter("link1_in_wave", False)
            self._declared = True
        self.gait = TravellingWaveGait(
            model.n, float(self.get_parameter("frequency_hz").value),
            float(self.get_parameter("amplitude_rad").value),
            bool(self.get_parameter("link1_in_wave").value))

    def fill(self, cmd, t, x):
        th, thd, thdd = self.gait(t)
        L = self.model.joint_matrix
        cmd.position = (L @ th).tolist()
        cmd.velocity = (L @ thd).tolist()
        cmd.acceleration = (L @ thdd).tolist()


def lqr_main(argv=None):
    return common.run_node(LQRNode, argv)


def torque_undulation_main(argv=None):
    return common.run_node(TorqueUndulationNode, argv)


def kinematic_gait_main(argv=None):
    return common.run_node(KinematicGaitNode, argv)
