"""The simulator node's command intake: ``joint_command`` (snake_glider_msgs/JointCommand) and,
in position mode, ``joint_trajectory`` (trajectory_msgs/JointTrajectory), taken raw: the size
checked before rclpy builds Python lists of a possibly enormous message, then deserialised,
then given to the held command (model.command_hold.CommandHold, which refuses what it cannot
take). Refusals are counted by kind and each kind logged once; how late commands come is
measured; the watchdog puts the joints in the safe state when commands stop.
"""
from __future__ import annotations

import time

from snake_glider_sim.model import joint_trajectory
from snake_glider_sim.model.command_hold import REFUSALS, CommandRefused

from . import cdr, names, runtime

#: History depth of the command subscriptions (messages): small, since the reader keeps the
#: memory of the largest sample in each slot (a flood of 8 MB commands: ~+7 MiB per slot).
#: A flood of invalid commands must not push the controller's command out of the reader's
#: history before it is taken (depth 1: a 720/s flood cut a lockstep glide to 5 % of its
#: rate and tripped the watchdog), while the history's memory stays bounded.
COMMAND_DEPTH = 2


class CommandIntake:
    """The command subscriptions of the simulator ``node`` (its ``sim``: model.simulator
    .Simulator, ``cfg``, ``timing``); ``after_take()`` is called after each message taken
    (the lockstep step it may allow)."""

    def __init__(self, node, after_take):
        from snake_glider_msgs.msg import JointCommand
        from trajectory_msgs.msg import JointTrajectory

        self.node, self._after_take = node, after_take
        self.refused = {kind: 0 for kind in REFUSALS}
        self.refused_since_state = False  # (a refusal since the last state published)
        self._warned = set()
        self.accepted = 0
        self.watchdog_trips = 0
        # How late commands come, in sim time: the sim's time when one is accepted minus its
        # stamp (the state it answers). 0 in lockstep; in real time, what a late controller
        # costs (count, sum, max, over 0.1 s).
        self.lag = {"count": 0, "sum_s": 0.0, "max_s": 0.0, "over_100ms": 0}
        self._JointCommand, self._JointTrajectory = JointCommand, JointTrajectory
        # (in the node's hot loop, ros/hot_loop.py, when it steps on commands)
        loop = node.hot_loop
        on_command = runtime.guarded(node, self._on_raw_commands)
        self.command_sub = node.create_subscription(
            JointCommand, names.COMMAND_TOPIC, on_command, COMMAND_DEPTH, raw=True,
            callback_group=loop.group)
        loop.add(self.command_sub, on_command)
        # Position mode's timed commands (ros2_control's convention): the shape ahead, which
        # the simulator samples at each period's start (CommandHold.advance).
        on_trajectory = runtime.guarded(node, self._on_raw_trajectory)
        self.trajectory_sub = node.create_subscription(
            JointTrajectory, names.TRAJECTORY_TOPIC, on_trajectory, COMMAND_DEPTH, raw=True,
            callback_group=loop.group)
        loop.add(self.trajectory_sub, on_trajectory)

    def reset(self, model):
        """A new chain: no command yet, the watchdog quiet, the largest valid messages."""
        self.last_command_wall = None
        self.watchdog_tripped = False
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
        # Commands laid out as the controllers write them (cdr.CommandEncoder: the model's
        # joint names in order, this mode) are read without a message object.
        self._mode = self.node.cfg["command_mode"]
        self._decoder = cdr.CommandEncoder(model.joint_names, self._mode == "position")
        # Trajectories: their point times are the controller's, so the fast layout is learnt
        # from the first one taken the general way (cdr.TrajectoryEncoder.decode).
        self._trajectory_decoder = None

    def topics(self):
        """Where commands are taken in this mode (position: commands or trajectories)."""
        return self.command_sub.topic_name + (
            f" or {self.trajectory_sub.topic_name}"
            if self.node.cfg["command_mode"] == "position" else "")

    def refuse(self, kind, detail):
        """Count a bad command; log each kind once (then only on the diagnostics topic)."""
        self.refused[kind] += 1
        self.refused_since_state = True
        if kind not in self._warned:
            self._warned.add(kind)
            verb = "clamped" if kind == "effort_clamped" else "refused"
            self.node.get_logger().warning(
                f"command {verb} ({kind}): {detail}; further ones are counted on "
                f"'{names.DIAGNOSTICS_TOPIC}', not logged")

    # ------------------------------------------------------------------ the callbacks
    def _on_raw_commands(self, raw):
        """The callback: this command, then whatever else is queued already."""
        for got in runtime.take_queued(self.command_sub, raw, COMMAND_DEPTH):
            fast = self._decoder.decode(got)
            if fast is None:
                self._take_raw(got, self._JointCommand, self.max_command_bytes,
                               self._on_command, "command",
                               f"for {self.node.sim.model.n_joints} joints")
                continue
            sec, nanosec, arrays = fast
            self._apply(time.perf_counter(), self._hold, self._decoder.joint_names,
                        self._mode, arrays, sec + nanosec * 1e-9, None)

    def _on_raw_trajectory(self, raw):
        fast = self._trajectory_decoder.decode(raw) if self._trajectory_decoder else None
        if fast is None:
            return self._take_raw(raw, self._JointTrajectory, self.max_trajectory_bytes,
                                  self._on_trajectory, "trajectory",
                                  f"({joint_trajectory.MAX_POINTS} points of "
                                  f"{self.node.sim.model.n_joints} joints)")
        sec, nanosec, values = fast
        self._apply(time.perf_counter(), self._follow_values, self._trajectory_decoder,
                    values, sec + nanosec * 1e-9)

    def _apply(self, t0, handle, *args):
        """``handle(*args)`` (a CommandRefused counted), its time since ``t0`` booked as the
        period's command time, then after_take: the end of every command taken."""
        try:
            handle(*args)
        except CommandRefused as exc:
            self.refuse(exc.kind, exc.detail)
        self.node.timing.add("command", time.perf_counter() - t0)
        self._after_take()

    def _take_raw(self, raw, msg_type, limit, handle, what, valid):
        """A serialised ``msg_type``: refused when over ``limit`` bytes (``valid`` says what
        the largest valid one is: a command with a million names would otherwise cost
        seconds of callback time and hundreds of MiB before it could be refused) or when it
        does not deserialise, else ``handle``d; then after_take."""
        if len(raw) > limit:
            return self.refuse("oversized", f"{what} of {len(raw)} bytes, more than any "
                               f"valid one {valid} ({limit} bytes): too many joint names "
                               "or values")
        from rclpy.serialization import deserialize_message

        t0 = time.perf_counter()
        try:
            msg = deserialize_message(raw, msg_type)
        except Exception as exc:  # (pybind11 raises plain RuntimeError / TypeError here)
            return self.refuse("malformed", f"{what} cannot be deserialised "
                               f"({type(exc).__name__})")
        self._apply(t0, handle, msg)

    def _on_command(self, msg):
        JointCommand = self._JointCommand
        mode = {JointCommand.MODE_EFFORT: "effort",
                JointCommand.MODE_POSITION: "position"}.get(msg.mode)
        arrays = (msg.effort,) if mode == "effort" else \
            (msg.position, msg.velocity, msg.acceleration)
        self._hold(msg.joint_names, mode, arrays, cdr.msg_to_time(msg.header.stamp), msg.mode)

    def _hold(self, joint_names, mode, arrays, stamp, mode_label):
        """Give a command to the held command (CommandRefused if it is not taken)."""
        clamped = self.node.sim.hold.take_command(joint_names, mode, arrays, stamp,
                                                  self.node.cfg["max_effort"],
                                                  mode_label=mode_label)
        if clamped:
            self.refuse("effort_clamped", clamped)
        self._accept(stamp, self.command_sub)

    def _on_trajectory(self, msg):
        """Follow ``msg`` from now on (position mode; CommandHold.take_trajectory): in
        lockstep, one stamped with the state's time is that state's command."""
        points = [(p.positions, p.velocities, p.accelerations,
                   p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec)
                  for p in msg.points]
        self._follow(msg.joint_names, points, cdr.msg_to_time(msg.header.stamp))
        # Taken: the next ones with these names and point times are read without a message
        # object (a layout other than TrajectoryEncoder's never matches: general path).
        model = self.node.sim.model
        times = tuple(p[3] for p in points)
        if tuple(msg.joint_names) == tuple(model.joint_names) and (
                self._trajectory_decoder is None
                or self._trajectory_decoder.times_from_start_s != times):
            self._trajectory_decoder = cdr.TrajectoryEncoder(model.joint_names, times)

    def _follow(self, joint_names, points, stamp):
        self.node.sim.hold.take_trajectory(joint_names, points, stamp, self.node.sim.t)
        # (booked at its stamp: a zero stamp starts now but is not, in lockstep, the command
        # of a state after time zero; e.g. a late answer to the first state, stamped 0)
        self._accept(stamp, self.trajectory_sub)

    def _follow_values(self, decoder, values, stamp):
        """_follow for a trajectory read by ``decoder`` (its names and point times)."""
        self.node.sim.hold.take_trajectory_values(decoder.joint_names,
                                                  decoder.times_from_start_s, values, stamp,
                                                  self.node.sim.t)
        self._accept(stamp, self.trajectory_sub)

    def _accept(self, stamp, sub):
        """Book an accepted command (or trajectory) of ``sub`` stamped ``stamp`` (s)."""
        sim, log = self.node.sim, self.node.get_logger()
        self.accepted += 1
        if stamp > 0.0:  # (a zero stamp means "now")
            lag = max(0.0, sim.t - stamp)
            self.lag["count"] += 1
            self.lag["sum_s"] += lag
            self.lag["max_s"] = max(self.lag["max_s"], lag)
            self.lag["over_100ms"] += lag > 0.1
        self.last_command_wall = time.monotonic()
        sim.hold.book(stamp, sim.t)
        if self.watchdog_tripped:
            log.info(f"commands resumed, from {runtime.publishers_of(self.node, sub)}")
            self.watchdog_tripped = False
        if self.accepted == 1:
            log.info(f"first command, from {runtime.publishers_of(self.node, sub)} on "
                     f"{sub.topic_name}: flying")

    # ------------------------------------------------------------------ the watchdog
    def watchdog(self):
        """At each timer tick: the safe state when no command came for command_timeout_s of
        wall time while the chain flies (not in lockstep: no step is taken without the
        current state's command, so a late one costs nothing, and a safe state would only
        change the repeats of the state it waits on: the same command, the same bag)."""
        if self.last_command_wall is None:
            return
        sim, cfg = self.node.sim, self.node.cfg
        if not sim.flying() or cfg["lockstep"]:
            self.last_command_wall = time.monotonic()  # (resume restarts the clock)
            return
        trajectory = sim.hold.trajectory
        if trajectory is not None and sim.t < trajectory.end_s:
            return  # following a trajectory that still has points ahead: not left alone
        if time.monotonic() - self.last_command_wall > cfg["command_timeout_s"]:
            if not self.watchdog_tripped:
                self.watchdog_trips += 1
                self.node.get_logger().warning(
                    f"no command for {cfg['command_timeout_s']:g} s: "
                    + ("joint torques set to zero (limp joints)"
                       if cfg["command_mode"] == "effort" else "holding the last shape"))
                self.watchdog_tripped = True
            sim.hold.safe_state()
