"""The simulator node: ``ros2 run snake_glider_sim sim``.

Each timer tick advances the model by one publish period (``1 / rate_hz`` of sim time, in
fixed RK4 steps of ``step_dt`` s, one compiled call per period) and publishes the state. In
lockstep as fast as possible (``lockstep`` with ``real_time_factor`` 0) the step is taken on
the arrival of the command for the current state instead (no timer polled meanwhile; a slow
timer keeps the watchdog, the repeats while waiting and the frozen states). Messages are
published as bytes built without Python message objects (common.StateEncoder). Like turtlesim it knows nothing
of who commands it: commands arrive on ``joint_command`` and are held (zero-order hold)
until the next one or until the watchdog fires.

Topics (relative names): publishes ``state`` (snake_glider_msgs/ChainState),
``joint_states`` (sensor_msgs/JointState), ``/clock`` (rosgraph_msgs/Clock); subscribes
``joint_command`` (snake_glider_msgs/JointCommand). Services: ``reset``
(snake_glider_msgs/Reset), ``pause`` and ``resume`` (std_srvs/Trigger), ``step``
(snake_glider_msgs/Step), ``start_gust`` (snake_glider_msgs/StartGust).
Parameters: docs/ros_interface.md.

Wind (snake_glider_sim.model.wind): the steady wind of the parameters ``wind_x_m_s``,
``wind_y_m_s``, ``wind_z_m_s`` (inertial, m/s; a change applies at once) plus 1-cosine gusts:
those of the ``gusts`` parameter (times in sim time since the last reset; they come back after
every reset) and those started by the ``start_gust`` service (a reset clears them). Each
period is integrated from its own start time (rk4_period t0=), so a gust is felt when it
blows; the state's ``wind_velocity`` is the wind at its stamp.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from . import common  # noqa: F401  (environment defaults before rclpy is imported)

import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402

from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from snake_glider_msgs.msg import ChainState, JointCommand  # noqa: E402
from snake_glider_msgs.srv import Reset, StartGust, Step  # noqa: E402

from snake_glider_sim.model import (ChainModel, ModelInputError, Parameters,  # noqa: E402
                                    TravellingWaveGait, initial_state)
from snake_glider_sim.model import stepper  # noqa: E402
from snake_glider_sim.model import joint_trajectory  # noqa: E402
from snake_glider_sim.model import robot_description as rd  # noqa: E402
from snake_glider_sim.model.heading import heading as chain_heading  # noqa: E402
from snake_glider_sim.model.wind import MAX_SPEED_M_S, Gust, Wind  # noqa: E402
from snake_glider_sim.model.simulate import (DIVERGENCE_ANGLE_DEG,  # noqa: E402
                                             passive_initial_state)

@dataclass(frozen=True)
class Spec:
    """One parameter: its default, meaning, allowed values and when a change takes effect.

    Numbers must be finite and lie in lo..hi (``zero`` also allows exactly 0, a special
    value outside that range); strings in ``choices`` if given. ``runtime``: None = a change
    through set_parameters takes effect at once; NEXT_RESET = it is stored and used at the
    next reset; any other string = the change is refused with that reason. The same rules
    check start-up values, params files, set_parameters and the reset service's fields.
    """

    default: object
    description: str
    lo: float = None
    hi: float = None
    zero: bool = False
    choices: tuple = ()
    runtime: str = None


NEXT_RESET = "next reset"
#: Wall-clock period of the publish timer, 1 / (rate_hz * real_time_factor), must lie in this
#: range (s): below it the timer cannot keep up anyway, above it the node looks dead.
WALL_PERIOD_RANGE_S = (1e-6, 3600.0)
#: Most RK4 steps per publish period (1/rate_hz / step_dt): one timer tick must stay short.
MAX_SUBSTEPS = 10000
#: History depth of the command subscription (messages): small, since the reader keeps the
#: memory of the largest sample in each slot (a flood of 8 MB commands: ~+7 MiB per slot).
COMMAND_DEPTH = 2
#: Lockstep, waiting for the current state's command, after a refused command: the state is
#: published again after this many wall seconds (else after REPEAT_WAITING_S), since the
#: controller's answer may have been pushed out of the reader's history by the bad one.
REREQUEST_S = 0.005
#: Waiting for a (first) command: the state is published again after this many seconds, so
#: that a newly started controller sees it.
REPEAT_WAITING_S = 0.2
#: Wall period of the housekeeping timer in lockstep as fast as possible (the steps themselves
#: follow the commands): watchdog, repeats while waiting, frozen states of a stopped chain, s.
LOCKSTEP_POLL_S = 5e-3
#: Why the simulator refuses use_sim_time: it would wait for a /clock that only it publishes.
USE_SIM_TIME_REASON = ("parameter use_sim_time must be false for the simulator: it is the "
                       "source of sim time (it publishes /clock)")
#: As fast as possible without lockstep, nothing but acknowledgements paces the sim: every
#: this many states it waits (at most ACK_WAIT_S) until its subscribers have taken them, so
#: that a slower recorder never falls a writer history (STATE_DEPTH) behind and loses states.
ACK_EVERY = 250
ACK_WAIT_S = 1.0
#: History depth of the state, joint_states and /clock publishers when started as fast as
#: possible (messages; paced: 10).
STATE_DEPTH = 1000
#: Longest wait for the subscribers to acknowledge the first state, s (see
#: SimNode._first_state_acked).
FIRST_ACK_WAIT_S = 2.0
#: Most publish periods one call of the step service may advance (each takes up to ~20 ms of
#: wall time at MAX_LINKS; all other callbacks wait meanwhile). Call again for more.
MAX_STEP_PERIODS = 1000
#: Least wall time between two states of one step-service call, s (the whole call blocks the
#: node anyway; ~1 ms is what a step cost before the compiled period and byte messages).
STEP_SPACING_S = 1e-3
_RESTART = "cannot change at run time; restart the simulator with the new value"

PARAMETERS = {
    "n_links": Spec(3, "number of links", 2, common.MAX_LINKS,
                    runtime="n_links cannot change at run time; use the reset service with "
                            "n_links"),
    "rate_hz": Spec(100.0, "state publish rate in sim time, Hz", 0.1, 10000.0),
    "step_dt": Spec(0.001, "fixed RK4 integration step, s (<= 1/rate_hz, at most "
                           f"{MAX_SUBSTEPS} steps per period)", 1e-6, 1.0),
    "real_time_factor": Spec(1.0, "sim seconds per wall second; 0 = as fast as possible "
                                  "(wall period 1/(rate_hz*real_time_factor) within "
                                  f"{WALL_PERIOD_RANGE_S[0]:g}..{WALL_PERIOD_RANGE_S[1]:g} s)",
                             1e-3, 1000.0, zero=True),
    "wait_for_command": Spec(True, "hold the initial state (time stopped) until the first "
                                   "command"),
    "min_subscribers": Spec(0, "publish nothing until the state topic has this many "
                               "subscribers", 0, 1000),
    "wait_for_nodes": Spec("", "comma-separated names of nodes (relative: in the simulator's "
                               "namespace) that must subscribe to the state topic before the "
                               "first state, e.g. 'record,lqr' (a count alone can be met by "
                               "an onlooker while the recorder is still connecting)"),
    "end_time_s": Spec(0.0, "stop integrating and publishing at this sim time, s (0: never)",
                       0.0, 1e9),
    "lockstep": Spec(False, "wait for a command stamped with the current state before each "
                            "step"),
    "command_mode": Spec("effort", "'effort' (joint torques) or 'position' (prescribed shape)",
                         choices=("effort", "position"),
                         runtime="command_mode " + _RESTART + " (the held command is for the "
                                 "other mode)"),
    "command_timeout_s": Spec(0.5, "watchdog: wall seconds without a command before the safe "
                                   "state (not in lockstep: no step without a command)",
                              1e-3, 3600.0),
    "max_effort": Spec(0.05, "|joint torque| limit, N m; larger commands are clamped",
                       1e-9, 100.0),
    "initial_condition": Spec("perturbed", "'perturbed', 'fixed_point' or 'passive' (fig. 8D); "
                                           "a change applies at the next automatic reset",
                              choices=("perturbed", "fixed_point", "passive"),
                              runtime=NEXT_RESET),
    "phi_i_deg": Spec(30.0, "initial roll offset of link 1 from the fixed point, deg",
                      -85.0, 85.0, runtime=NEXT_RESET),
    "psi_i_deg": Spec(40.0, "initial pitch offset of link 1 from the fixed point, deg",
                      -85.0, 85.0, runtime=NEXT_RESET),
    "velocity_deviation": Spec(0.02, "initial velocity scale - 1 (0.02 = 2 %)", -0.9, 10.0,
                               runtime=NEXT_RESET),
    "passive_frequency_hz": Spec(1.6, "gait frequency for the 'passive' initial shape, Hz",
                                 0.01, 20.0, runtime=NEXT_RESET),
    "divergence_deg": Spec(DIVERGENCE_ANGLE_DEG, "|phi| or |psi| at which the chain has "
                                                 "toppled, deg", 1.0, 90.0),
    "on_divergence": Spec("freeze", "'freeze' (stop integrating) or 'reset'",
                          choices=("freeze", "reset")),
    "rerun_rrd": Spec("", "log the run live to this Rerun .rrd file (empty: off)",
                      runtime="rerun_rrd " + _RESTART),
    "coefficient_file": Spec("", "CSV of aoa_deg, cl, cd (empty: Holden et al. 2014 Re 13000); "
                                 "a change applies at the next reset", runtime=NEXT_RESET),
    "wind_x_m_s": Spec(0.0, "steady wind, inertial X component, m/s (the wind's magnitude "
                            f"at most {MAX_SPEED_M_S:g} m/s); a change applies at once",
                       -MAX_SPEED_M_S, MAX_SPEED_M_S),
    "wind_y_m_s": Spec(0.0, "steady wind, inertial Y component, m/s", -MAX_SPEED_M_S,
                       MAX_SPEED_M_S),
    "wind_z_m_s": Spec(0.0, "steady wind, inertial Z component (up), m/s", -MAX_SPEED_M_S,
                       MAX_SPEED_M_S),
    "gusts": Spec("", "1-cosine gusts of the run: " + common.GUST_SYNTAX + "; START in sim "
                      "time since the last reset (they come back after a reset); lateral = "
                      "horizontal, 90 deg left of the initial state's heading; a change "
                      "replaces them at once (gusts of the start_gust service stay)"),
    "console_period_s": Spec(10.0, "wall seconds between two status lines on the console "
                                   "(sim time, states per second, real-time factor, what it "
                                   "does); 0: none", 0.1, 3600.0, zero=True,
                             runtime="console_period_s " + _RESTART),
    "publish_tf": Spec(True, "publish the chain as a robot: its frames on /tf and /tf_static "
                             "(world -> base_link -> link_1..n), its URDF on robot_description "
                             "and its odometry (nav_msgs/Odometry) on odom",
                       runtime="publish_tf " + _RESTART),
    "frame_prefix": Spec("", "prefix of the chain's frame names, e.g. 'r1/' (empty: the "
                             "node's namespace and '/', nothing at the root namespace; "
                             "'world' is never prefixed)",
                         runtime="frame_prefix " + _RESTART),
    "publish_clock": Spec(True, "publish sim time on /clock; false for a second simulator on "
                                "the same domain, which then relies on another sim's clock or "
                                "none", runtime="publish_clock " + _RESTART),
}
#: Longest string parameter, characters (a path, a gust list).
MAX_STRING = 4096


def _show(value):
    """repr of a value for an error message, cut short (a parameter may be megabytes)."""
    r = repr(value)
    return r if len(r) <= 60 else r[:57] + "..."


def check_value(name, value, what="parameter"):
    """``value`` if it is allowed for ``name`` by PARAMETERS, else ModelInputError naming
    ``what name``, the rule and the value."""
    spec = PARAMETERS[name]
    d = spec.default
    if isinstance(d, bool):
        if not isinstance(value, bool):
            raise ModelInputError(f"{what} {name} must be true or false, got {_show(value)}")
    elif isinstance(d, (int, float)):
        integer = isinstance(d, int)
        if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
            kind = "an integer" if integer else "a number"
            raise ModelInputError(f"{what} {name} must be {kind}, got {_show(value)}")
        rng = f"{spec.lo:g}..{spec.hi:g}" + (" or 0" if spec.zero else "")
        ok = math.isfinite(value) and (spec.lo <= value <= spec.hi or
                                       (spec.zero and value == 0))
        if not ok:
            raise ModelInputError(f"{what} {name} must be in {rng}, got {_show(value)}")
    elif isinstance(d, str):
        if not isinstance(value, str):
            raise ModelInputError(f"{what} {name} must be a string, got {_show(value)}")
        if spec.choices and value not in spec.choices:
            raise ModelInputError(f"{what} {name} must be one of {spec.choices}, "
                                  f"got {_show(value)}")
        if len(value) > MAX_STRING or "\0" in value:
            raise ModelInputError(f"{what} {name} must be a string of at most {MAX_STRING} "
                                  f"characters without NUL")
    return value


def validate(cfg):
    """Check every parameter of ``cfg`` and the rules between them; a checked copy."""
    for name in PARAMETERS:
        check_value(name, cfg[name])
    period = 1.0 / cfg["rate_hz"]
    if cfg["step_dt"] > period * (1 + 1e-9):
        raise ModelInputError(f"parameter step_dt ({cfg['step_dt']:g} s) must not exceed the "
                              f"publish period 1/rate_hz ({period:g} s)")
    if period / cfg["step_dt"] > MAX_SUBSTEPS * (1 + 1e-9):
        raise ModelInputError(f"parameter step_dt ({cfg['step_dt']:g} s) must be at least "
                              f"1/rate_hz / {MAX_SUBSTEPS} ({period / MAX_SUBSTEPS:g} s): at "
                              f"most {MAX_SUBSTEPS} RK4 steps per publish period")
    steady = [cfg[f"wind_{c}_m_s"] for c in "xyz"]
    if math.sqrt(sum(v * v for v in steady)) > MAX_SPEED_M_S:
        raise ModelInputError(f"parameters wind_x_m_s, wind_y_m_s, wind_z_m_s: the wind's "
                              f"magnitude must not exceed {MAX_SPEED_M_S:g} m/s, got "
                              f"{math.sqrt(sum(v * v for v in steady)):g}")
    # (the numbers of every gust; a lateral direction is resolved at the reset)
    common.check_gusts(common.parse_gusts(cfg["gusts"], "parameter gusts"), 0.0,
                       "parameter gusts")
    prefix = cfg["frame_prefix"]
    if len(prefix) > 200 or not all(c.isascii() and (c.isalnum() or c in "_/") for c in prefix):
        raise ModelInputError(f"parameter frame_prefix must be at most 200 characters of "
                              f"letters, digits, '_' and '/', got {_show(prefix)}")
    rtf = cfg["real_time_factor"]
    if rtf > 0:
        wall = period / rtf
        lo, hi = WALL_PERIOD_RANGE_S
        if not lo <= wall <= hi:
            raise ModelInputError(
                f"parameters rate_hz and real_time_factor give a wall-clock publish period "
                f"1/(rate_hz * real_time_factor) = {wall:g} s outside {lo:g}..{hi:g} s")
    return dict(cfg)


class SimNode(Node):
    def __init__(self):
        super().__init__("sim")
        from rcl_interfaces.msg import ParameterDescriptor

        for name, spec in PARAMETERS.items():
            self.declare_parameter(name, spec.default,
                                   ParameterDescriptor(description=spec.description))
        self.cfg = validate({name: self.get_parameter(name).value for name in PARAMETERS})
        if self.get_parameter("use_sim_time").value is not False:
            raise ModelInputError(USE_SIM_TIME_REASON)
        # The full descriptors (ranges, read-only) once the start-up values passed the rules.
        common.describe_parameters(self, {name: common.parameter_descriptor(
            spec.default, spec.description, spec.lo, spec.hi, spec.zero, spec.choices,
            read_only=spec.runtime not in (None, NEXT_RESET))
            for name, spec in PARAMETERS.items()})
        self._params = self._make_params(self.cfg["coefficient_file"])
        self.callback_errors = 0
        self.add_on_set_parameters_callback(
            common.guarded(self, self._on_set_parameters, parameters=True))

        # Reliable, KEEP_LAST: started as fast as possible (real_time_factor 0) nothing paces
        # the sim but its subscribers; a deep writer history (STATE_DEPTH) lets a recorder
        # that falls behind for a while (its own queue is 1000 deep) catch up instead of
        # losing states. Paced, the usual 10. (Chosen at start-up.)
        depth = STATE_DEPTH if self.cfg["real_time_factor"] == 0 else 10
        # Unpaced, wait for the acknowledgements well within the history: every ACK_EVERY
        # states, or half the history when started paced and switched to 0 at run time.
        self._ack_every = max(1, min(ACK_EVERY, depth // 2))
        self.state_pub = self.create_publisher(ChainState, common.STATE_TOPIC, depth)
        self.joint_pub = self.create_publisher(JointState, common.JOINT_STATES_TOPIC, depth)
        # One /clock per domain: a second simulator must not publish it (two clocks jump).
        self.clock_pub = (self.create_publisher(Clock, common.CLOCK_TOPIC, depth)
                          if self.cfg["publish_clock"] else None)
        self._robot_publishers(depth)
        # Raw (serialized) commands: the size is checked before rclpy builds Python lists
        # of a possibly enormous message (see _on_raw_command). Depth COMMAND_DEPTH: a flood
        # of invalid commands must not push the controller's command out of the reader's
        # history before it is taken (depth 1: a 720/s flood cut a lockstep glide to 5 % of
        # its rate and tripped the watchdog), while the history's memory stays bounded.
        self._command_sub = self.create_subscription(
            JointCommand, common.COMMAND_TOPIC, common.guarded(self, self._on_raw_commands),
            COMMAND_DEPTH, raw=True)
        # Position mode's timed commands (ros2_control's convention): the shape ahead, which
        # the simulator samples at each period's start (_on_trajectory); raw, as commands.
        from trajectory_msgs.msg import JointTrajectory

        self._trajectory_sub = self.create_subscription(
            JointTrajectory, common.TRAJECTORY_TOPIC,
            common.guarded(self, self._on_raw_trajectory), COMMAND_DEPTH, raw=True)
        self.create_service(Reset, "reset", common.guarded(self, self._on_reset))
        self.create_service(Trigger, "pause", common.guarded(self, self._on_pause))
        self.create_service(Trigger, "resume", common.guarded(self, self._on_resume))
        self.create_service(Step, "step", common.guarded(self, self._on_step))
        self.create_service(StartGust, "start_gust", common.guarded(self, self._on_start_gust))

        self._rerun = None
        if self.cfg["rerun_rrd"]:
            self._open_rerun(self.cfg["rerun_rrd"])
        from diagnostic_msgs.msg import DiagnosticArray

        self.diag_pub = self.create_publisher(DiagnosticArray, common.DIAGNOSTICS_TOPIC, 10)
        self.refused = {kind: 0 for kind in self.REFUSALS}
        self._oversized_trimmed = 0
        self._warned = set()
        self.accepted = 0
        self.watchdog_trips = 0
        # wall time, like diagnostic_updater
        self.create_timer(1.0, common.guarded(self, self._publish_diagnostics))
        self._console_last = None
        if self.cfg["console_period_s"] > 0:
            self.create_timer(self.cfg["console_period_s"], common.guarded(self, self._console))
        self.paused = False
        self.published = 0
        self._last_publish_wall = -math.inf
        self._refused_while_waiting = False
        self.timing = common.PeriodTiming()
        # How late commands come, in sim time: the sim's time when one is accepted minus its
        # stamp (the state it answers). 0 in lockstep; in real time, what a late controller
        # costs (count, sum, max, over 0.1 s).
        self.lag = {"count": 0, "sum_s": 0.0, "max_s": 0.0, "over_100ms": 0}
        self.finished = False
        self._named_ready = False
        cached = stepper.kernels_cached()
        if cached is False:
            self.get_logger().info(
                "compiling the model's kernels (the first start of this installation: about "
                "a minute on 2 cores; cached for the next starts; Ctrl-C stops it)")
        t0 = time.monotonic()
        self.reset_simulation(self.cfg["n_links"], self.cfg["initial_condition"])
        self._load_kernels()
        if cached is False or time.monotonic() - t0 > 5.0:
            self.get_logger().info(f"kernels ready in {time.monotonic() - t0:.1f} s")
        self._timer = None
        self._start_timer()
        self.get_logger().info(
            f"sim: n_links={self.model.n}, {self.cfg['rate_hz']:g} Hz, "
            f"step {self.cfg['step_dt'] * 1e3:g} ms, mode {self.cfg['command_mode']}, "
            f"real-time factor {self.cfg['real_time_factor']:g}"
            f"{', lockstep' if self.cfg['lockstep'] else ''}")

    def _load_kernels(self):
        """Load the compiled kernels of a period (integration, message numbers) now, from
        Numba's disk cache (~0.1 s each on first call), not in the first periods."""
        self.core.load_kernels()

    # The chain's state, time, period count and status: the core's (a reset makes a new one).
    x = property(lambda self: self.core.x, lambda self, v: setattr(self.core, "x", v))
    t = property(lambda self: self.core.t)
    steps = property(lambda self: self.core.steps)
    status = property(lambda self: self.core.status,
                      lambda self, v: setattr(self.core, "status", v))

    # ------------------------------------------------------------------ the robot (TF, URDF)
    def _robot_publishers(self, depth):
        """/tf, /tf_static, robot_description and odom (publish_tf), and the
        robot_description parameter (model.robot_description has the frames)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        from rcl_interfaces.msg import ParameterDescriptor

        self.robot_encoder = None
        self._description = None
        prefix = self.cfg["frame_prefix"]
        self.frame_prefix = prefix or rd.frame_prefix_for_namespace(self.get_namespace())
        self._setting_description = True  # (declaring it is a change the callback sees)
        self.declare_parameter("robot_description", "", ParameterDescriptor(
            description="URDF of the current chain (set by the simulator at start-up and at "
                        "each reset; publish_tf)", read_only=False))
        self._setting_description = False
        self.tf_pub = self.tf_static_pub = self.description_pub = self.odom_pub = None
        if not self.cfg["publish_tf"]:
            return
        from nav_msgs.msg import Odometry
        from tf2_msgs.msg import TFMessage

        # Latched (transient local, depth 1), as robot_state_publisher and tf2's static
        # broadcaster do: a reader that starts later still gets them.
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.tf_pub = self.create_publisher(TFMessage, common.TF_TOPIC, depth)
        self.tf_static_pub = self.create_publisher(TFMessage, common.TF_STATIC_TOPIC, latched)
        self.description_pub = self.create_publisher(String, common.ROBOT_DESCRIPTION_TOPIC,
                                                     latched)
        self.odom_pub = self.create_publisher(Odometry, common.ODOM_TOPIC, depth)
        self.tf_static_pub.publish(common.static_transforms_msg(0.0, self.frame_prefix))

    def _describe_robot(self, model):
        """A new chain: its encoder of frames and odometry, and (if the URDF changed) the
        robot_description topic and parameter."""
        if self.tf_pub is None:
            return
        from rclpy.parameter import Parameter
        from std_msgs.msg import String

        self.robot_encoder = common.RobotEncoder(model, self.encoder.layout, self.frame_prefix)
        text = rd.urdf(model, self.frame_prefix)
        if text != self._description:
            self._description = text
            self._setting_description = True
            try:
                self.set_parameters([Parameter("robot_description", value=text)])
            finally:
                self._setting_description = False
            self.description_pub.publish(String(data=text))

    # ------------------------------------------------------------------ configuration
    def _open_rerun(self, path):
        # Checked first: rerun's own failure on a bad path is a traceback from another thread.
        where = os.path.dirname(os.path.abspath(path))
        if os.path.isdir(path) or not os.path.isdir(where) or not os.access(where, os.W_OK) \
                or (os.path.exists(path) and not os.access(path, os.W_OK)):
            raise ModelInputError(f"parameter rerun_rrd: cannot write {path} (not a writable "
                                  f"file in an existing, writable directory)")
        import rerun as rr

        from .replay import send_blueprint

        self._rerun = rr.RecordingStream("snake_glider_sim")
        try:
            self._rerun.save(path)
        except Exception as exc:  # rerun's error types are not part of its API
            raise ModelInputError(f"parameter rerun_rrd: cannot write {path} "
                                  f"({type(exc).__name__})") from None
        from .replay import Trail

        send_blueprint(self._rerun)
        self._rerun_trail = Trail()  # (the trail and the ground under it so far)

    @staticmethod
    def _make_params(path):
        if not path:
            return Parameters()
        from snake_glider_sim.model import CoefficientTable

        try:
            return Parameters(coefficient_table=CoefficientTable.from_csv(path))
        except ModelInputError as exc:
            raise ModelInputError(f"parameter coefficient_file: {exc}") from None

    def _on_set_parameters(self, params):
        new = dict(self.cfg)
        for p in params:
            if p.name == "use_sim_time" and p.value is not False:
                return SetParametersResult(successful=False, reason=USE_SIM_TIME_REASON)
            if p.name == "robot_description" and not self._setting_description:
                return SetParametersResult(successful=False, reason=(
                    "robot_description is the simulator's description of its chain (set at "
                    "each reset); change the chain with the reset service"))
            if p.name not in PARAMETERS:
                continue  # (the other parameters rclpy declares: its business)
            runtime = PARAMETERS[p.name].runtime
            if p.value != self.cfg[p.name] and runtime not in (None, NEXT_RESET):
                return SetParametersResult(successful=False, reason=runtime)
            new[p.name] = p.value
        try:
            new = validate(new)
            params_obj = self._params
            if new["coefficient_file"] != self.cfg["coefficient_file"]:
                params_obj = self._make_params(new["coefficient_file"])
                # The table must admit a glide for the current n, or the next reset would fail.
                ChainModel(self.model.n, params_obj).fixed_point()
        except ModelInputError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._params = params_obj  # used by reset_simulation: applies at the next reset
        wind_changed = any(new[k] != self.cfg[k] for k in
                           ("wind_x_m_s", "wind_y_m_s", "wind_z_m_s", "gusts"))
        # (lockstep too: as fast as possible, it decides whether the timer or the commands
        # drive the steps)
        restart_timer = (new["rate_hz"], new["real_time_factor"], new["lockstep"]) != \
            (self.cfg["rate_hz"], self.cfg["real_time_factor"], self.cfg["lockstep"])
        if new["wait_for_nodes"] != self.cfg["wait_for_nodes"]:
            self._named_ready = False  # (before the next state: check the new names)
        self.cfg = new
        if wind_changed:
            self._scheduled = self._parameter_gusts()
            self._apply_wind()
            self.get_logger().info(f"wind now {self.model.wind!r}")
        if restart_timer:
            self._start_timer()
        return SetParametersResult(successful=True)

    def _start_timer(self):
        if self._timer is not None:
            self.destroy_timer(self._timer)
        period = 1.0 / self.cfg["rate_hz"]
        rtf = self.cfg["real_time_factor"]
        wall = period / rtf if rtf > 0 else 0.0  # (validate bounds it: 1e-6 s .. 1 h)
        # Lockstep as fast as possible: a step follows each command (_on_raw_command); the
        # timer only keeps house.
        self._step_on_command = self.cfg["lockstep"] and rtf == 0
        if self._step_on_command:
            wall = LOCKSTEP_POLL_S
        self._timer = self.create_timer(max(wall, 1e-5), common.guarded(self, self._on_timer))

    # ------------------------------------------------------------------ simulation state
    def reset_simulation(self, n_links, initial_condition, phi_i_deg=None, psi_i_deg=None,
                         velocity_deviation=None):
        cfg = self.cfg
        model = ChainModel(n_links, self._params)
        if initial_condition == "passive":
            gait = TravellingWaveGait(n_links, cfg["passive_frequency_hz"])
            x = passive_initial_state(model, gait)
            fp = None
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
        # The chain's state, time and status live in the core (ROS-free, model/stepper.py);
        # x, t, steps and status below are its.
        self.core = stepper.ChainSimulator(model, x)
        # Wind: the parameters' steady wind and gusts (a lateral gust relative to this initial
        # state's heading); the start_gust service's gusts are cleared.
        self._initial_heading = float(chain_heading(model, x))
        self._scheduled = self._parameter_gusts()
        self._started = []
        self._apply_wind()
        self.effort = np.zeros(model.n_joints)
        s = model.slices
        self.shape_cmd = (x[s["theta"]].copy(), x[s["theta_dot"]].copy(),
                          np.zeros(model.n_joints))
        self.last_command_wall = None
        self.last_command_stamp = -math.inf
        self.trajectory = None  # the joint trajectory being followed (position mode)
        self.watchdog_tripped = False
        self.joint_index = {name: i for i, name in enumerate(model.joint_names)}
        self._good_x = x  # the last state known to give a finite message (the freeze point)
        self._failure_logged = False
        n_j = model.n_joints
        # Largest serialized command a valid one can be (CDR: header with a frame_id of up to
        # ~500 bytes, the model's joint names, four float64 arrays of n_j): anything larger
        # has too many names or values and is refused unread.
        self.max_command_bytes = 1024 + n_j * (16 + max(map(len, model.joint_names))) \
            + 4 * (16 + 8 * n_j)
        # A trajectory: the same header and names, per point three arrays of n_j, an empty
        # effort array and time_from_start.
        self.max_trajectory_bytes = self.max_command_bytes + \
            joint_trajectory.MAX_POINTS * (4 * 16 + 3 * 8 * n_j + 16)
        self.encoder = common.StateEncoder(model.n, model.joint_names)
        self._out = np.empty(self.encoder.size)
        self._describe_robot(model)

    def _parameter_gusts(self):
        """The gusts of the gusts parameter, resolved against the initial heading."""
        return common.check_gusts(common.parse_gusts(self.cfg["gusts"], "parameter gusts"),
                                  self._initial_heading, "parameter gusts")

    def _apply_wind(self):
        """model.wind from the parameters' steady wind and the gusts of both sources."""
        steady = [self.cfg[f"wind_{c}_m_s"] for c in "xyz"]
        self.core.set_wind(Wind(steady, tuple(self._scheduled) + tuple(self._started)))

    # ------------------------------------------------------------------ commands
    #: Kinds of refused (or clamped) commands, counted on the diagnostics topic.
    REFUSALS = ("wrong_joint_count", "unknown_joint_names", "non_finite", "wrong_mode",
                "out_of_order_stamp", "effort_clamped", "oversized", "malformed",
                "bad_trajectory")

    def _refuse(self, kind, detail):
        """Count a bad command; log each kind once (then only on the diagnostics topic)."""
        self.refused[kind] += 1
        self._refused_while_waiting = True
        if kind not in self._warned:
            self._warned.add(kind)
            verb = "clamped" if kind == "effort_clamped" else "refused"
            self.get_logger().warning(f"command {verb} ({kind}): {detail}; further ones are "
                                      f"counted on '{common.DIAGNOSTICS_TOPIC}', not logged")

    def _on_raw_commands(self, raw):
        """The executor's callback: this command, then whatever else is queued already (taken
        here: one executor wake-up per message made a flood of junk cost the lockstep loop
        more than the junk itself)."""
        self._on_raw_command(raw)
        sub = self._command_sub
        for _ in range(COMMAND_DEPTH):
            with sub.handle:
                got = sub.handle.take_message(sub.msg_type, True)
            if got is None:
                break
            self._on_raw_command(got[0])

    def _on_raw_command(self, raw):
        """Size first, then deserialise: a command with a million names would otherwise cost
        seconds of callback time and hundreds of MiB before it could be refused."""
        self._take_raw(raw, JointCommand, self.max_command_bytes, self._on_command,
                       "command", f"for {self.model.n_joints} joints")

    def _take_raw(self, raw, msg_type, limit, handle, what, valid):
        """A serialised ``msg_type``: refused when over ``limit`` bytes (``valid`` says what
        the largest valid one is) or when it does not deserialise, else ``handle``d; then, in
        lockstep, the step it may allow."""
        if len(raw) > limit:
            return self._refuse("oversized", f"{what} of {len(raw)} bytes, more than any "
                                f"valid one {valid} ({limit} bytes): too many joint names "
                                "or values")
        from rclpy.serialization import deserialize_message

        t0 = time.perf_counter()
        try:
            msg = deserialize_message(raw, msg_type)
        except Exception as exc:  # (pybind11 raises plain RuntimeError / TypeError here)
            return self._refuse("malformed", f"{what} cannot be deserialised "
                                f"({type(exc).__name__})")
        handle(msg)
        self.timing.add("command", time.perf_counter() - t0)
        if self._step_on_command and self._may_step():
            self.step_and_publish()

    def _joint_order(self, names, what=""):
        """Model indices of the joints a message names (ros2_control: joints by name, in
        any order), or None (refused and counted) unless it names each joint once."""
        names, n_j = list(names), self.model.n_joints
        if len(names) != n_j:
            self._refuse("wrong_joint_count", f"{what}{len(names)} joint names for {n_j} "
                         "joints")
            return None
        if sorted(names) != sorted(self.model.joint_names):
            self._refuse("unknown_joint_names", f"{what}joint names {names} are not "
                         f"{list(self.model.joint_names)}")
            return None
        return [self.joint_index[name] for name in names]

    def _on_command(self, msg):
        n_j = self.model.n_joints
        order = self._joint_order(msg.joint_names)
        if order is None:
            return
        want = JointCommand.MODE_EFFORT if self.cfg["command_mode"] == "effort" \
            else JointCommand.MODE_POSITION
        if msg.mode != want:
            return self._refuse("wrong_mode", f"mode {msg.mode} while the simulator is in "
                                              f"'{self.cfg['command_mode']}' mode")
        if msg.mode == JointCommand.MODE_EFFORT:
            arrays = [np.asarray(msg.effort, dtype=float)]
        else:
            arrays = [np.asarray(a, dtype=float) for a in
                      (msg.position, msg.velocity, msg.acceleration)]
        if any(a.size != n_j for a in arrays):
            return self._refuse("wrong_joint_count", "value arrays must hold one value per "
                                "joint (position mode: position, velocity and acceleration)")
        if not all(np.all(np.isfinite(a)) for a in arrays):
            return self._refuse("non_finite", "NaN or infinite values")
        stamp = common.msg_to_time(msg.header.stamp)
        if stamp < self.last_command_stamp - 1e-9:
            return self._refuse("out_of_order_stamp", f"stamp {stamp:.3f} s is older than the "
                                f"last accepted command ({self.last_command_stamp:.3f} s)")
        if msg.mode == JointCommand.MODE_EFFORT:
            limit = self.cfg["max_effort"]
            values = arrays[0]
            if np.any(np.abs(values) > limit):
                self._refuse("effort_clamped", f"|effort| above max_effort = {limit:g} N m")
            effort = np.empty(n_j)
            effort[order] = np.clip(values, -limit, limit)
            self.effort = effort
        else:
            q, qd, qdd = (np.empty(n_j) for _ in range(3))
            q[order], qd[order], qdd[order] = arrays
            self._command_shape(q, qd, qdd)
            self.trajectory = None  # (the latest message commands: this one)
        self._accept(stamp)

    def _command_shape(self, q, qd, qdd):
        """The prescribed shape from joint angles, rates and accelerations (model order)."""
        m = self.model
        self.shape_cmd = (m.shape_from_joint_positions(q), m.shape_from_joint_positions(qd),
                          m.shape_from_joint_positions(qdd))

    def _on_raw_trajectory(self, raw):
        """A trajectory_msgs/JointTrajectory: size first, then deserialise (as commands)."""
        from trajectory_msgs.msg import JointTrajectory

        self._take_raw(raw, JointTrajectory, self.max_trajectory_bytes, self._on_trajectory,
                       "trajectory", f"({joint_trajectory.MAX_POINTS} points of "
                       f"{self.model.n_joints} joints)")

    def _on_trajectory(self, msg):
        """Follow ``msg`` from now on (position mode): each point at header.stamp +
        time_from_start (a zero stamp: the current sim time, as ros2_control's "start now"),
        with the joints' positions, velocities and accelerations; sampled at every period's
        start (model.joint_trajectory). It replaces the trajectory or command before it; in
        lockstep, one stamped with the state's time is that state's command."""
        n_j = self.model.n_joints
        order = self._joint_order(msg.joint_names, "trajectory: ")
        if order is None:
            return
        if self.cfg["command_mode"] != "position":
            return self._refuse("wrong_mode", "a joint trajectory while the simulator is in "
                                "'effort' mode (trajectories are position commands)")
        points = msg.points
        if not 1 <= len(points) <= joint_trajectory.MAX_POINTS:
            return self._refuse("bad_trajectory", f"{len(points)} points (1.."
                                f"{joint_trajectory.MAX_POINTS})")
        if any(len(p.positions) != n_j or len(p.velocities) != n_j or
               len(p.accelerations) != n_j for p in points):
            return self._refuse("wrong_joint_count", "every trajectory point must hold one "
                                "position, velocity and acceleration per joint")
        stamp = common.msg_to_time(msg.header.stamp)
        start = self.t if stamp == 0.0 else stamp
        values = np.empty((3, len(points), n_j))
        for k, p in enumerate(points):
            values[0, k, order] = p.positions
            values[1, k, order] = p.velocities
            values[2, k, order] = p.accelerations
        times = start + np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                                  for p in points])
        try:
            trajectory = joint_trajectory.JointTrajectory(times, *values)
        except ModelInputError as exc:
            kind = "non_finite" if "NaN" in str(exc) else "bad_trajectory"
            return self._refuse(kind, str(exc))
        if start < self.last_command_stamp - 1e-9:
            return self._refuse("out_of_order_stamp", f"trajectory stamp {start:.3f} s is "
                                "older than the last accepted command "
                                f"({self.last_command_stamp:.3f} s)")
        self.trajectory = trajectory
        # (booked at its stamp: a zero stamp starts now but is not, in lockstep, the command
        # of a state after time zero; e.g. a late answer to the first state, stamped 0)
        self._accept(stamp, self._trajectory_sub)

    def _follow_trajectory(self):
        """At a period's start: the shape of the trajectory at this time (none before its
        first point: the shape held)."""
        sample = self.trajectory.sample(self.t)
        if sample is not None:
            self._command_shape(*sample)

    def _accept(self, stamp, sub=None):
        """Book an accepted command (or trajectory, ``sub`` its subscription) stamped
        ``stamp`` (s)."""
        sub = sub or self._command_sub
        self.accepted += 1
        if stamp > 0.0:  # (a zero stamp means "now")
            lag = max(0.0, self.t - stamp)
            self.lag["count"] += 1
            self.lag["sum_s"] += lag
            self.lag["max_s"] = max(self.lag["max_s"], lag)
            self.lag["over_100ms"] += lag > 0.1
        self.last_command_wall = time.monotonic()
        # Capped at the simulation time: a command still in flight from before a reset
        # (stamped ahead of the restarted clock) must not make every later one look old.
        self.last_command_stamp = max(self.last_command_stamp, min(stamp, self.t))
        if self.watchdog_tripped:
            self.get_logger().info(f"commands resumed, from {self._commanders(sub)}")
            self.watchdog_tripped = False
        if self.accepted == 1:
            self.get_logger().info(f"first command, from {self._commanders(sub)} on "
                                   f"{sub.topic_name}: flying")

    def _command_topics(self):
        """Where commands are taken in this mode (position: commands or trajectories)."""
        return self._command_sub.topic_name + (
            f" or {self._trajectory_sub.topic_name}"
            if self.cfg["command_mode"] == "position" else "")

    def _commanders(self, sub):
        """The nodes publishing on ``sub``'s topic, by name (who commands the joints)."""
        infos = self.get_publishers_info_by_topic(sub.topic_name)
        names = sorted({"/".join(filter(None, (i.node_namespace.strip("/"), i.node_name)))
                        for i in infos})
        return ", ".join("/" + n for n in names) or "(a publisher that is gone)"

    def _console(self):
        """Every console_period_s of wall time: what the simulator is doing, in one line (a
        by-hand run shows it is waiting, flying or stopped, and how fast)."""
        now = time.monotonic()
        last = self._console_last
        self._console_last = (now, self.t, self.published)
        if last is None or self.published == 0:
            return
        # (a reset in between: the sim time since it)
        wall, t, published = now - last[0], self.t - (last[1] if self.t >= last[1] else 0.0), \
            self.published - last[2]
        if self.status != ChainState.STATUS_RUNNING or self.paused:
            doing = self._status_word()
        elif self._waiting():
            doing = (f"waiting for a controller: no command yet on {self._command_topics()} "
                     f"({self.cfg['command_mode']} mode)"
                     if self.last_command_wall is None else "waiting for the command of this "
                     "state (lockstep)")
        else:
            doing = "flying"
        self.get_logger().info(
            f"t = {self.t:.2f} s, {published / wall:.0f} states/s, "
            f"{t / wall:.2f}x real time, {doing}")

    def _status_word(self):
        if self.status == ChainState.STATUS_DIVERGED:
            return "toppled (frozen until a reset)"
        if self.status == ChainState.STATUS_FAILED:
            return "failed (frozen until a reset)"
        return "paused"

    def _publish_diagnostics(self):
        if self.refused["oversized"] != self._oversized_trimmed:
            self._oversized_trimmed = self.refused["oversized"]
            common.release_free_memory()  # (after a flood of big commands only: ~ms)
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        st = DiagnosticStatus()
        # Fully qualified name (namespace included): two robots' statuses stay apart on the
        # shared /diagnostics.
        st.name = f"{self.get_fully_qualified_name()}: commands"
        st.hardware_id = "snake_glider_sim"
        bad = sum(self.refused.values())
        # The worst first: a toppled or failed chain is an error whatever the commands did.
        if self.status == ChainState.STATUS_DIVERGED:
            st.level = DiagnosticStatus.ERROR
            st.message = (f"diverged: |phi| or |psi| reached {self.cfg['divergence_deg']:g} deg;"
                          " state frozen until a reset")
        elif self.status == ChainState.STATUS_FAILED:
            st.level = DiagnosticStatus.ERROR
            st.message = "failed: non-finite state; last finite state frozen until a reset"
        elif self.watchdog_tripped:
            st.level = DiagnosticStatus.WARN
            st.message = "watchdog: no commands, joints in the safe state"
        elif bad:
            st.level = DiagnosticStatus.WARN
            st.message = f"{bad} commands refused or clamped"
        else:
            st.level = DiagnosticStatus.OK
            st.message = "paused" if self.paused else "ok"
        values = {"accepted": self.accepted, **self.refused,
                  "watchdog_trips": self.watchdog_trips,
                  "status": {0: "running", 1: "diverged", 2: "paused", 3: "failed"}[self.status],
                  "sim_time_s": f"{self.t:.3f}", "published_states": self.published,
                  "wind_m_s": " ".join(f"{v:.3f}" for v in self.model.wind.velocity(self.t)),
                  "gusts": len(self.model.wind.gusts),
                  "callback_errors": self.callback_errors,
                  "command_lag_max_s": f"{self.lag['max_s']:.3f}"}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = common.time_to_msg(self.t)
        arr.status = [st]
        self.diag_pub.publish(arr)

    def _watchdog(self):
        if self.last_command_wall is None:
            return
        if self.paused or self.status != ChainState.STATUS_RUNNING or self.cfg["lockstep"]:
            # Nothing moves: no command is missing (resume restarts the watchdog's clock). In
            # lockstep no step is taken without the command of the current state, so a late
            # one (a loaded machine) costs nothing, and a safe state would only change the
            # repeats of the state it waits on: the same command, the same bag.
            self.last_command_wall = time.monotonic()
            return
        if self.trajectory is not None and self.t < self.trajectory.end_s:
            return  # following a trajectory that still has points ahead: not left alone
        if time.monotonic() - self.last_command_wall > self.cfg["command_timeout_s"]:
            if not self.watchdog_tripped:
                self.watchdog_trips += 1
                self.get_logger().warning(
                    f"no command for {self.cfg['command_timeout_s']:g} s: "
                    + ("joint torques set to zero (limp joints)"
                       if self.cfg["command_mode"] == "effort"
                       else "holding the last shape"))
                self.watchdog_tripped = True
            self._apply_safe_state()

    def _apply_safe_state(self):
        self.trajectory = None
        self.effort = np.zeros(self.model.n_joints)
        th, _, _ = self.shape_cmd
        zeros = np.zeros(self.model.n_joints)
        self.shape_cmd = (th, zeros, zeros)

    # ------------------------------------------------------------------ stepping
    def _on_timer(self):
        if not self._subscribers_ready():
            return  # nobody (or not everybody) listening yet: nothing would be recorded
        end = self.cfg["end_time_s"]
        if end > 0 and self.t >= end - 1e-9:
            if not self.finished:
                self.finished = True
                self.get_logger().info(f"run complete at t = {self.t:.3f} s: published "
                                       f"{self.published} state messages")
            return
        self._watchdog()
        if self.paused or self.status != ChainState.STATUS_RUNNING:
            if self.status != ChainState.STATUS_RUNNING:
                self.core.tick_frozen(1.0 / self.cfg["rate_hz"])  # clock on, state frozen
            self.publish()
            return
        if self._waiting():
            # A glider left alone topples: hold the state until a controller answers, and
            # repeat it (at most every REPEAT_WAITING_S) so that a newly started controller
            # sees it; soon after a refused command (REREQUEST_S), whose arrival may have
            # pushed the controller's answer out of the history.
            repeat = REREQUEST_S if self._refused_while_waiting else REPEAT_WAITING_S
            if time.monotonic() - self._last_publish_wall > repeat:
                self.publish()
            return
        # Lockstep as fast as possible: the step normally follows the command at once
        # (_on_raw_command). A command for this state can also be here already with no step
        # taken, e.g. when real_time_factor just changed to 0 after the controller answered:
        # then the timer takes the step (nothing else would ask again).
        self.step_and_publish()

    def _waiting(self):
        """No step yet: no first command (wait_for_command) or, in lockstep, none for the
        current state."""
        return (self.cfg["wait_for_command"] and self.last_command_wall is None) or \
            (self.cfg["lockstep"] and self.last_command_stamp < self.t - 1e-9)

    def _subscribers_ready(self):
        """min_subscribers matched, and every node of wait_for_nodes seen subscribing to the
        state topic (checked until it first holds: the run has then started)."""
        if self.state_pub.get_subscription_count() < self.cfg["min_subscribers"]:
            return False
        if self._named_ready:
            return True
        names = [n.strip() for n in self.cfg["wait_for_nodes"].split(",") if n.strip()]
        if names:
            ns = self.get_namespace().rstrip("/")
            want = {n if n.startswith("/") else f"{ns}/{n}" for n in names}
            have = {f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in
                    self.get_subscriptions_info_by_topic(self.state_pub.topic_name)}
            if not want <= have:
                return False
        self._named_ready = True
        return True

    def _may_step(self):
        """A command just arrived in lockstep: may the chain advance now? (What the timer
        checks before a step, with the watchdog and frozen states left to the timer.)"""
        if not self._subscribers_ready():
            return False
        end = self.cfg["end_time_s"]
        if end > 0 and self.t >= end - 1e-9:
            return False
        return not (self.paused or self.status != ChainState.STATUS_RUNNING or self._waiting())

    def step_and_publish(self):
        """One publish period and its state; the wall period between two of them is counted
        in the timing (common.PeriodTiming)."""
        t0 = time.perf_counter()
        self.advance(1)
        self.timing.add("integrate", time.perf_counter() - t0)
        self.publish()
        if self.cfg["real_time_factor"] == 0 and not self.cfg["lockstep"] and \
                self.published % self._ack_every == 0:
            from rclpy.duration import Duration

            self.state_pub.wait_for_all_acked(Duration(nanoseconds=int(ACK_WAIT_S * 1e9)))
        self.timing.period(time.perf_counter())

    def advance(self, periods):
        """Integrate ``periods`` publish periods; True if it stopped early (toppled, reset by
        on_divergence, or failed)."""
        cfg = self.cfg
        s = self.model.slices
        for _ in range(periods):
            if cfg["command_mode"] == "effort":
                outcome = self.core.advance(1.0 / cfg["rate_hz"], cfg["step_dt"],
                                            cfg["divergence_deg"], tau=self.effort)
            else:
                if self.trajectory is not None:
                    self._follow_trajectory()
                outcome = self.core.advance(1.0 / cfg["rate_hz"], cfg["step_dt"],
                                            cfg["divergence_deg"], shape=self.shape_cmd)
                if outcome != "failed":
                    x = self.x
                    self.shape_cmd = (x[s["theta"]].copy(), x[s["theta_dot"]].copy(),
                                      self.shape_cmd[2])
            if outcome == "failed":
                self.get_logger().error(f"integration failed at t = {self.t:.3f} s "
                                        "(non-finite state); state frozen")
                self._failure_logged = True
                return True
            if outcome == "diverged":
                self.get_logger().warning(
                    f"chain toppled at t = {self.t:.3f} s (|phi| or |psi| >= "
                    f"{cfg['divergence_deg']:g} deg): "
                    + ("reset to the initial condition (on_divergence reset)"
                       if cfg["on_divergence"] == "reset" else
                       "state frozen until a reset (on_divergence freeze)"))
                if cfg["on_divergence"] == "reset":
                    self.reset_simulation(self.model.n, cfg["initial_condition"])
                return True
        return False

    def _outputs(self, x):
        """The numbers of the state message for ``x`` (the core's outputs, one compiled
        call), or None if any of them would be non-finite."""
        try:
            effort = self.effort if self.cfg["command_mode"] == "effort" else \
                self.core.prescribed_torque(x, self.shape_cmd[2])
            ok = self.core.outputs(x, effort, self._out)
        except (ValueError, FloatingPointError, ZeroDivisionError, np.linalg.LinAlgError):
            return None
        return self._out if ok else None

    def _state_message(self, x):
        """The ChainState for state ``x`` at the current time (a message object, for callers
        that want one: the published bytes are built by publish()), or None if any number in
        it would be non-finite."""
        from rclpy.serialization import deserialize_message

        values = self._outputs(x)
        if values is None:
            return None
        state, _, _ = self.encoder.encode(self.t, self._status_now(), self.steps, values)
        return deserialize_message(state, ChainState)

    def _status_now(self):
        return ChainState.STATUS_PAUSED if (self.paused and self.status ==
                                            ChainState.STATUS_RUNNING) else self.status

    def publish(self):
        t0 = time.perf_counter()
        values = self._outputs(self.x)
        status = self._status_now()
        if values is None:
            # docs/failure_behaviour.md promises that no non-finite number is ever published:
            # freeze at the last state that gave a finite message and report FAILED.
            self.status = ChainState.STATUS_FAILED
            if not self._failure_logged:
                self._failure_logged = True
                self.get_logger().error(f"state at t = {self.t:.3f} s has a non-finite value: "
                                        "status FAILED, last finite state frozen until reset")
            self.x = self._good_x
            values = self._outputs(self.x)
            if values is None:
                return  # (cannot happen for a checked initial state; never publish NaN)
            status = ChainState.STATUS_FAILED
        self._good_x = self.x
        state, joints, clock = self.encoder.encode(self.t, status, self.steps, values)
        t1 = time.perf_counter()
        # /clock first: a use_sim_time recorder then stamps this state with its own time.
        if self.clock_pub is not None:
            self.clock_pub.publish(clock)
        self.state_pub.publish(state)
        if self.robot_encoder is not None:
            tf, odom = self.robot_encoder.encode(self.t, values)
            self.tf_pub.publish(tf)
            self.odom_pub.publish(odom)
        if self._rerun is not None:
            from rclpy.serialization import deserialize_message

            from .replay import log_state

            log_state(self._rerun, deserialize_message(state, ChainState), self._rerun_trail)
        self.published += 1
        self._last_publish_wall = time.monotonic()
        self._refused_while_waiting = False  # (refusals since this state count)
        self.joint_pub.publish(joints)
        if self.published == 1:
            # (wall-clock stamped by the logger: the benchmark's time to the first state)
            waiting = (f"; waiting for a controller on {self._command_topics()} "
                       f"({self.cfg['command_mode']} mode)" if self._waiting() else "")
            self.get_logger().info(f"first state published{waiting}")
        t2 = time.perf_counter()
        self.timing.add("build", t1 - t0)
        self.timing.add("publish", t2 - t1)
        if self.published == 1:
            self._first_state_acked()  # (start-up, not a period's cost: not in the timing)

    def _first_state_acked(self):
        """Wait (at most FIRST_ACK_WAIT_S) until every matched reader has taken the first
        state, clock and joint state. Discovery is asymmetric: this writer can count a reader
        (min_subscribers, wait_for_nodes) before that reader knows the writer, and the first
        periods' samples it discards are gone once the writer's history (10 deep when paced)
        has moved on: a bag then starts a few tenths of a second late (seen on a loaded
        machine: 16 of 51 states missing at the start)."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + FIRST_ACK_WAIT_S
        for pub in (self.state_pub, self.clock_pub, self.joint_pub, self.tf_pub,
                    self.odom_pub):
            left = deadline - time.monotonic()
            if pub is not None and left > 0:
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def close(self):
        """Called on shutdown: say how much was published (the recorder tests compare)."""
        print(f"sim: published {self.published} state messages, last t = {self.t:.3f} s",
              flush=True)
        print(f"sim: {self.timing.summary()}", flush=True)
        lag = self.lag
        if lag["count"]:
            print(f"sim: commands late by mean {1e3 * lag['sum_s'] / lag['count']:.1f} ms, max "
                  f"{1e3 * lag['max_s']:.1f} ms of sim time ({lag['over_100ms']} of "
                  f"{lag['count']} over 100 ms)", flush=True)
        if self._rerun is not None:
            self._rerun.flush()
            self._rerun.disconnect()

    # ------------------------------------------------------------------ services
    def _on_reset(self, request, response):
        try:
            # Same rules as the parameters of the same names (n_links 0: keep the current n).
            n = request.n_links and check_value("n_links", int(request.n_links), "reset:")
            n = n or self.model.n
            if request.to_fixed_point:
                self.reset_simulation(n, "fixed_point")
            else:
                args = [check_value(name, getattr(request, name), "reset:")
                        for name in ("phi_i_deg", "psi_i_deg", "velocity_deviation")]
                self.reset_simulation(n, "perturbed", *args)
        except ModelInputError as exc:
            response.success, response.message = False, f"reset refused: {exc}"
            return response
        response.success = True
        response.message = f"reset: n_links={self.model.n}"
        how = "to the fixed point" if request.to_fixed_point else (
            f"to phi_i {request.phi_i_deg:g} deg, psi_i {request.psi_i_deg:g} deg, velocity "
            f"deviation {request.velocity_deviation:g}")
        self.get_logger().info(f"reset (service) {how}, n_links {self.model.n}: t = 0")
        self.publish()
        return response

    #: Latest delay of a start_gust request, s.
    MAX_GUST_DELAY_S = 1.0e6

    def _on_start_gust(self, request, response):
        """Start a 1-cosine gust ``delay_s`` after the current sim time (model.wind.Gust checks
        the numbers; its message is the refusal's). Gusts that have ended are dropped."""
        response.success = False
        delay = float(request.delay_s)
        if not (math.isfinite(delay) and 0.0 <= delay <= self.MAX_GUST_DELAY_S):
            response.message = (f"start_gust refused: delay_s must be in 0..{self.MAX_GUST_DELAY_S:g} s, "
                                f"got {delay!r}")
            return response
        speed = float(request.encounter_speed_m_s)
        extra = {} if speed == 0.0 else {"encounter_speed_m_s": speed}
        try:
            gust = Gust(self.t + delay, float(request.peak_m_s), float(request.length_m),
                        tuple(float(v) for v in request.direction), **extra)
        except ModelInputError as exc:
            response.message = f"start_gust refused: {exc}"
            return response
        self._started = [g for g in self._started if g.end_s > self.t] + [gust]
        if len(self._scheduled) + len(self._started) > common.MAX_GUSTS:
            self._started.pop()
            response.message = (f"start_gust refused: at most {common.MAX_GUSTS} gusts at a "
                                "time (the gusts parameter's and this service's together)")
            return response
        self._apply_wind()
        response.success = True
        response.start_time_s, response.end_time_s = gust.start_s, gust.end_s
        response.message = (f"gust of {gust.peak_m_s:g} m/s over {gust.length_m:g} m "
                            f"({gust.duration_s:.3g} s) from t = {gust.start_s:.3f} s, direction "
                            f"({', '.join(f'{v:.3f}' for v in gust.direction)})")
        self.get_logger().info(response.message)
        return response

    def _on_pause(self, request, response):
        self.paused = True
        response.success, response.message = True, f"paused at t = {self.t:.3f} s"
        return response

    def _on_resume(self, request, response):
        self.paused = False
        response.success, response.message = True, f"resumed at t = {self.t:.3f} s"
        return response

    def _on_step(self, request, response):
        n = request.steps
        response.success = False
        if not self.paused:
            response.message = "step needs a paused simulator"
        elif n > MAX_STEP_PERIODS:
            # One call blocks every other callback: bounded, call again for more.
            response.message = (f"step: steps must be at most {MAX_STEP_PERIODS} per call, "
                                f"got {n}; call again for more")
        elif self.status != ChainState.STATUS_RUNNING:
            response.message = "the chain has diverged (or failed): reset first"
        else:
            done = 0
            next_at = time.perf_counter()
            while done < n:
                # Spaced by STEP_SPACING_S of wall time: a burst of up to MAX_STEP_PERIODS
                # states would otherwise outrun a subscriber that takes each in Python.
                pause = next_at - time.perf_counter()
                if pause > 0:
                    time.sleep(pause)
                next_at = time.perf_counter() + STEP_SPACING_S
                stopped = self.advance(1)
                done += 1
                self.publish()
                if stopped or self.status != ChainState.STATUS_RUNNING:
                    break
            if done < n or self.status != ChainState.STATUS_RUNNING:
                what = {ChainState.STATUS_FAILED: "failed"}.get(self.status, "diverged")
                response.message = (f"stopped: the chain {what} after {done} of {n} steps, "
                                    f"t = {self.t:.3f} s; reset first")
            else:
                response.success, response.message = True, f"t = {self.t:.3f} s"
        response.step = self.steps
        return response


def main(argv=None):
    return common.run_node(SimNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
