"""The recorder node: ``ros2 run snake_glider_sim record``.

Time: like ``ros2 bag record --use-sim-time``, with ``-p use_sim_time:=true`` the log time of
each message is the simulation time at its reception (the newest ``/clock`` accepted before
it, see below), so a run faster than real time is stored (and plays) on the simulation
timeline; without, the wall time of its reception. The publish time is the sender's timestamp.

Taking the messages: not one executor callback per message (each a wake-up of this process,
~0.35 ms of CPU next to a lockstep simulator on few cores: benchmarks/bench_stack.py) but in
batches, POLL_HZ times a wall second: the node's own loop (ros/hot_loop.py) takes every
queued message of every topic, orders them by their DDS reception time and writes them. The
log time does not depend on when the batch is taken: it is computed from the reception times
(the clock value in effect at each reception, as the node's clock would have read it in a
callback then). The readers' queues (QOS, 1000 deep) hold ~1 s of a 1 kHz stack between two
polls.

Outputs are never overwritten by accident: an existing ``output`` is refused unless
``overwrite:=true``; the default name ``bags/rosbag2_YYYY_MM_DD-HH_MM_SS`` is created
exclusively, with ``_2``, ``_3``, ... appended when two recorders start in the same second.

Dropped messages: the simulator numbers its states (``ChainState.step``); the recorder counts
gaps in that sequence per publisher (by publisher GID, so two simulators on one topic do not
look like gaps of each other) and reports them in the log and the metadata. A gap larger than
any publisher could have sent in the wall time between the two receptions (MAX_STATE_RATE_HZ
times that time plus STATE_LATENCY_SLACK_S: a forged state with a huge ``step``) is counted
as a sequence jump (``state_sequence_jumps``), not as dropped states; a step going back (a
reset) starts a new sequence.

Time sources are not trusted blindly (use_sim_time): a ``/clock`` going back is a reset of the
simulator (its clock restarts at 0 on the ``reset`` service) and is taken as the new time
(counted: ``clock_resets``); a negative ``/clock``, one that is not a Clock, or one more than
MAX_CLOCK_JUMP_S (1 h of sim time) ahead of the newest accepted ``/clock`` is refused: not
used as time, counted (``clock_refused``); the message itself is recorded, logged at the time
in effect. The first ``/clock`` is taken as it comes (a simulator may be far into its run, a
played bag on epoch time), so a forged one before the simulator's first sets the start of the
timeline; a stream of plausible forged values cannot be told from a clock. Each kind is logged
once; the counts are in the final line and the metadata record ``snake_glider_run``.

The bag's format and what a fault of the file system leaves: :mod:`.ros.mcap_file`.
"""
from __future__ import annotations

import contextlib
import errno
import os
import sys

from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from snake_glider_sim.ros import cdr, names, parameters, runtime
from snake_glider_sim.ros.bag_schema import import_type, qos_dict, schema_text, to_yaml, type_hash
from snake_glider_sim.ros.cdr import clock_ns
from snake_glider_sim.ros.hot_loop import HotLoop
from snake_glider_sim.ros.mcap_file import (RESERVE_MIN_BYTES, Channel, RecordError,
                                            bag_metadata, check_options, default_output,
                                            open_bag, prepare_output)

#: topic -> ROS type recorded by default.
DEFAULT_TOPICS = {
    names.STATE_TOPIC: "snake_glider_msgs/msg/ChainState",
    names.COMMAND_TOPIC: "snake_glider_msgs/msg/JointCommand",
    names.TRAJECTORY_TOPIC: "trajectory_msgs/msg/JointTrajectory",  # position mode, timed
    names.JOINT_STATES_TOPIC: "sensor_msgs/msg/JointState",
    names.CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
    names.DIAGNOSTICS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
    "markers": "visualization_msgs/msg/MarkerArray",  # the markers node (3D for RViz, Foxglove)
    "heading_status": "snake_glider_msgs/msg/HeadingStatus",  # the heading controller
    "heading_goal": "std_msgs/msg/Float64",  # its goal, rad (when someone publishes one)
    # the robot of ROS's conventions (sim parameter publish_tf; model.robot_description)
    names.TF_TOPIC: "tf2_msgs/msg/TFMessage",
    names.TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage",
    names.ROBOT_DESCRIPTION_TOPIC: "std_msgs/msg/String",
    names.ODOM_TOPIC: "nav_msgs/msg/Odometry",
}
#: Topics whose publishers latch (transient local): subscribed alike, so that what was
#: published before the recorder started is in the bag (rosbag2 adapts its QoS the same way).
LATCHED_TOPICS = (names.TF_STATIC_TOPIC, names.ROBOT_DESCRIPTION_TOPIC)
#: The recorder's parameters (all read at start-up, like rosbag2's): name -> (default, lo,
#: hi, description), for their descriptors.
PARAMETER_DESCRIPTIONS = {
    "output": ("", None, None, "bag folder to create (default bags/rosbag2_YYYY_MM_DD-HH_MM_SS"
                               "); relative to the current directory"),
    "overwrite": (False, None, None, "replace an existing bag folder (never a folder holding "
                                     "other files)"),
    "topics": (list(DEFAULT_TOPICS), None, None, "topics to record (each of a known type)"),
    "chunk_size": (65536, 1024, 1 << 30, "MCAP chunk size, bytes"),
    "metadata_json": ("{}", None, None, "the run's parameters, a JSON object stored as MCAP "
                                        "metadata snake_glider_run"),
}
#: The recorder's own subscription: reliable, deep enough for a burst of a lockstep run.
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS.depth,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Batches of queued messages taken per wall second (see the module docstring). At 50 the
#: batches of this node and the markers node held a core for a few ms each, and the lockstep
#: hand-offs that fell in them waited (p99 period at n = 20: 4.5-5.9 ms; at 100, 3.6-4.5 ms,
#: the CPU per period the same: benchmarks/bench_stack.py, docs/benchmarks.md).
POLL_HZ = 100.0

#: Set when writing failed; main() then exits non-zero (the bag is incomplete).
_WRITE_FAILED = []
#: A forward step of /clock beyond this much sim time past the newest accepted /clock is
#: refused (the simulator's longest step is 1 / rate_hz = 10 s; a pause keeps its clock going
#: in periods; a reset or restart goes back, which is accepted), s: the rule every node's
#: time source follows (runtime.ClockGuard).
MAX_CLOCK_JUMP_S = runtime.MAX_CLOCK_JUMP_S
#: No publisher sends states faster than this (the simulator's shortest wall period is 1 us,
#: sim.WALL_PERIOD_RANGE_S; it reaches a few kHz): a step gap of more states than fit in the
#: wall time between two receptions (plus the slack below, for delivery latency) is a jump.
MAX_STATE_RATE_HZ = 1.0e6
STATE_LATENCY_SLACK_S = 0.1


class _Polled(CallbackGroup):
    """Entities no executor waits on or runs: the recorder's poll takes their messages
    (in batches, see the module docstring)."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


class RecordNode(Node):
    def __init__(self):
        super().__init__("record")
        for name, (default, _, _, _) in PARAMETER_DESCRIPTIONS.items():
            self.declare_parameter(name, default)
        self.closed = True  # until the writer exists: close() has nothing to finish
        output, overwrite, chunk, run_meta, topics = check_options(
            *(self.get_parameter(name).value for name in
              ("output", "overwrite", "chunk_size", "metadata_json", "topics")), DEFAULT_TOPICS)
        parameters.describe_parameters(self, {name: parameters.parameter_descriptor(
            default, text, lo, hi, read_only=True)
            for name, (default, lo, hi, text) in PARAMETER_DESCRIPTIONS.items()})
        folder = prepare_output(output, overwrite) if output else default_output()
        self.folder = folder
        self._fh, self.path, self.reserve, self.writer = open_bag(folder, chunk)
        self.mcap_name = os.path.basename(self.path)
        self.closed = False
        self._closing = False
        self.write_error = None
        self.lost = 0
        self.dropped = 0
        self.sequence_jumps = 0
        self.clock_resets = 0
        self.clock_refused = 0
        self._said = set()  # kinds of event logged (each once)
        self._last_step = {}  # publisher GID -> (last ChainState.step, its reception time)
        self.run_meta = {str(k): str(v) for k, v in run_meta.items()}
        self.channels = {}
        self.sim_time = self.get_parameter("use_sim_time").value is True
        self._sim_now_ns = 0  # the newest /clock accepted (sim time before the first: 0)
        self._clock_seen = False  # whether one was accepted
        self._time_source_ns = None  # the time last given to the node's clock
        self._pending = []  # taken, received after the last cut: written by the next poll
        polled = _Polled()
        # rclpy's own /clock subscription (use_sim_time) is one more reader of every /clock,
        # which the simulator publishes in series with each state (a delivery per period on
        # the lockstep loop's path), and would wake this process per message: removed. The
        # node's clock is set by the poll from the /clock values it accepted (see the module
        # docstring), through the time source's own callback. (rclpy's TimeSource has no
        # public way to take its clock from elsewhere; it subscribes again only when
        # use_sim_time changes, which this node refuses.)
        source = self._time_source
        self._time_source_callback = source.clock_callback
        if source._clock_sub is not None:
            self.destroy_subscription(source._clock_sub)
            source._clock_sub = None
        self._subs = []  # (channel or None: a clock read only for the time, subscription)
        self._last_received = {}  # channel -> reception time of its last message taken, ns
        for topic in topics:
            ros_type = DEFAULT_TOPICS[topic]
            schema_id = self.writer.register_schema(
                name=ros_type, encoding="ros2msg", data=schema_text(ros_type).encode())
            ch = Channel(self.resolve_topic_name(topic), ros_type, schema_id)
            ch.is_state = ros_type.endswith("/ChainState")
            ch.is_clock = topic == names.CLOCK_TOPIC
            self.channels[topic] = ch
            self._subs.append((ch, self.create_subscription(
                import_type(ros_type), topic, lambda m: None,
                LATCHED_QOS if topic in LATCHED_TOPICS else QOS, raw=True,
                callback_group=polled)))
        self._reserved_for = None
        try:
            self._grow_reserve()
        except OSError as exc:
            self.closed = True
            self.reserve.release()
            self._fh.close()
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            with contextlib.suppress(OSError):
                os.rmdir(folder)
            raise RecordError(f"parameter output: no room in {folder!r} for the reserve of "
                              f"{RESERVE_MIN_BYTES} bytes kept for finishing the bag "
                              f"({exc.strerror or type(exc).__name__})") from None
        if self.sim_time and names.CLOCK_TOPIC not in topics:
            self._subs.append((None, self.create_subscription(
                import_type(DEFAULT_TOPICS[names.CLOCK_TOPIC]), names.CLOCK_TOPIC,
                lambda m: None, QOS, raw=True, callback_group=polled)))
        # Every parameter is read once, here (like rosbag2's recorder): a change at run time
        # would silently do nothing, or (use_sim_time) take the clock from under the poll.
        self.add_on_set_parameters_callback(self._refuse_parameter_changes)
        # On the wall clock (with use_sim_time the node's clock is set by the poll itself),
        # by the node's own loop rather than a timer of the executor: each visit of the
        # executor rebuilds its wait set over all the node's entities, which was a third of
        # this node's Python samples at 50 Hz (py-spy, a lockstep glide); services and
        # parameters are served every hot_loop.EXECUTOR_VISIT_S.
        self.hot_loop = HotLoop(self, runtime.guarded(self, self.poll),
                                housekeeping_s=1.0 / POLL_HZ)
        self.hot_loop.active = True
        clock = "sim time (/clock)" if self.sim_time else "wall"
        self.get_logger().info(f"recording {len(topics)} topics to {folder} "
                               f"(log time: {clock} clock)")

    # ------------------------------------------------------------------ writing
    def _register(self, ch):
        infos = self.get_publishers_info_by_topic(ch.topic)
        ch.qos = [qos_dict(i.qos_profile) for i in infos]
        ch.id = self.writer.register_channel(
            topic=ch.topic, message_encoding="cdr", schema_id=ch.schema_id,
            metadata={"offered_qos_profiles": to_yaml(ch.qos) if ch.qos else "",
                      "topic_type_hash": type_hash(ch.ros_type)})

    def _refuse_parameter_changes(self, params):
        from rcl_interfaces.msg import SetParametersResult

        names = ", ".join(p.name for p in params)
        return SetParametersResult(
            successful=False, reason=f"record reads its parameters at start-up only ({names}): "
                                     "restart it with the new values")

    def poll(self):
        """Take every queued message and write those received up to now, in reception order
        (the rest, received while the queues were being drained, go with the next poll)."""
        import time

        cut = time.time_ns()  # (rmw's reception times are of this clock)
        taken = self._pending
        for ch, sub in self._subs:
            for _ in range(QOS.depth):
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                data, info = got
                # (no reception time from the middleware: taken now, written now)
                received = info.get("received_timestamp")
                if not isinstance(received, int) or received <= 0:
                    received = cut
                # A topic's messages stay in the order the middleware gives them (the
                # publisher's): a sample repaired after a loss (reliable QoS, a loaded
                # machine) is received after the ones behind it, and sorting by reception
                # time alone would put it after them (a false gap in the states' steps).
                last = self._last_received.get(ch, 0)
                received = max(received, last)
                self._last_received[ch] = received
                taken.append((received, ch, data, info))
        taken.sort(key=lambda m: m[0])  # (stable: equal times keep the take order)
        k = 0
        while k < len(taken) and taken[k][0] <= cut:
            k += 1
        self._pending = taken[k:]
        for received, ch, data, info in taken[:k]:
            self._write(received, ch, data, info)
        self._set_node_clock()
        if self.write_error is not None and not self._closing:
            # The recording cannot go on: finish the bag now (up to its last complete
            # chunk) and exit (main: 1), rather than run on writing nothing.
            self.close()
            self.context.try_shutdown()

    def _set_node_clock(self):
        if not self._clock_seen or self._time_source_ns == self._sim_now_ns:
            return
        self._time_source_ns = self._sim_now_ns
        from rosgraph_msgs.msg import Clock

        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self._sim_now_ns, 1_000_000_000)
        self._time_source_callback(msg)

    def _once(self, kind, text):
        """Log ``text`` the first time an event of ``kind`` happens (later ones are counted:
        the final line and the metadata give the totals)."""
        if kind not in self._said:
            self._said.add(kind)
            self.get_logger().warning(text + " (logged once; further ones are counted in the "
                                             "bag's metadata)")

    def _take_clock(self, clock):
        """Apply the time-source rules (module docstring) to one /clock value (ns or None)."""
        max_jump = int(MAX_CLOCK_JUMP_S * 1e9)
        if clock is None or clock < 0:
            self.clock_refused += 1
            what = "not a rosgraph_msgs/Clock" if clock is None else f"negative ({clock} ns)"
            self._once("clock_negative", f"/clock refused: {what}; the log time stays at the "
                                         f"newest accepted /clock")
        elif self._clock_seen and clock > self._sim_now_ns + max_jump:
            self.clock_refused += 1
            self._once("clock_jump", f"/clock refused: {clock * 1e-9:.9g} s is more than "
                                     f"{MAX_CLOCK_JUMP_S:g} s ahead of the newest accepted "
                                     f"/clock ({self._sim_now_ns * 1e-9:.9g} s); the log time "
                                     f"stays at that")
        else:
            if self._clock_seen and clock < self._sim_now_ns:
                self.clock_resets += 1
                self._once("clock_reset", f"/clock went back from {self._sim_now_ns * 1e-9:.9g}"
                                          f" s to {clock * 1e-9:.9g} s (a reset or restart of "
                                          f"the simulator): taken as the new time")
            self._sim_now_ns, self._clock_seen = clock, True

    def _write(self, received_ns, ch, data, info):
        if ch is None or ch.is_clock:
            self._take_clock(clock_ns(data))
            if ch is None:
                return
        if self.write_error is not None:
            self.lost += 1
            return
        now = self._sim_now_ns if self.sim_time else received_ns
        publish = info.get("source_timestamp")
        if not isinstance(publish, int) or not 0 < publish < 1 << 63:
            publish = now
        try:
            if ch.id is None:
                self._register(ch)
            ch.added += 1
            self.writer.add_message(ch.id, log_time=now, data=data, publish_time=publish,
                                    sequence=ch.added)
            if self.writer.summary_bytes != self._reserved_for:  # (a chunk was written)
                self._grow_reserve()
        except OSError as exc:  # disk full, device gone: stop writing, keep the counts
            self._write_failed(exc)
            return
        if ch.is_state:
            self._check_sequence(data, info.get("publisher_gid"), received_ns)

    def _grow_reserve(self):
        self.reserve.ensure(self.writer.summary_bytes)
        self._reserved_for = self.writer.summary_bytes

    def _write_failed(self, exc):
        """A write failed (the writer has rolled the file back to its last complete unit):
        the messages of the unfinished chunk are lost; nothing more is written."""
        if self.write_error is None:
            self.write_error = exc
        self.writer.discard_chunk()
        self.lost += self.writer.discarded
        self.writer.discarded = 0

    def _check_sequence(self, data, gid, received_ns):
        key = bytes(gid.get("data", b"")) if isinstance(gid, dict) else repr(gid)
        header = cdr.state_header(data)
        if header is None:
            return  # not a well-formed ChainState: recorded as is, not counted
        step = header[3]
        last = self._last_step.get(key)
        if last is not None and step > last[0] + 1:
            gap = step - last[0] - 1
            elapsed_s = max(0, received_ns - last[1]) * 1e-9
            if gap <= MAX_STATE_RATE_HZ * (elapsed_s + STATE_LATENCY_SLACK_S):
                self.dropped += gap
                self.get_logger().warning(f"state sequence gap: step {last[0]} -> {step} "
                                          f"({self.dropped} dropped so far)",
                                          throttle_duration_sec=5.0)
            else:
                self.sequence_jumps += 1
                self._once("sequence_jump",
                           f"state sequence jump: step {last[0]} -> {step} in {elapsed_s:.3g} s"
                           f" of wall time, more than a publisher can send "
                           f"({MAX_STATE_RATE_HZ:g} states/s): not counted as dropped states, "
                           f"a new sequence")
        self._last_step[key] = (step, received_ns)  # a reset (step back to 0): a new sequence

    # ------------------------------------------------------------------ closing
    def bag_metadata(self):
        """The metadata.yaml content, as rosbag2 writes it (what the MCAP file holds)."""
        return bag_metadata(self.writer, [ch for ch in self.channels.values()
                                          if ch.id is not None], self.mcap_name)

    def _count(self, ch):
        """Messages of a topic in the file (complete chunks)."""
        return self.writer.channel_counts.get(ch.id, 0) if ch.id is not None else 0

    def _events(self):
        parts = [f"{self.dropped} state messages dropped"]
        if self.sequence_jumps:
            parts.append(f"{self.sequence_jumps} state sequence jumps")
        if self.clock_resets or self.clock_refused:
            parts.append(f"/clock: {self.clock_resets} resets, {self.clock_refused} refused")
        return "; ".join(parts)

    def close(self):
        if self.closed or self._closing:
            return
        self._closing = True
        # What is still queued or pending (the last ~1/POLL_HZ s): taken and written first.
        with contextlib.suppress(Exception):
            self.poll()
        for received, ch, data, info in self._pending:
            self._write(received, ch, data, info)
        self._pending = []
        if self.write_error is None:
            try:
                self.writer.flush_chunk()
            except OSError as exc:
                self._write_failed(exc)
        self.closed = True
        # (the room kept for this: given back now, for the summary and metadata.yaml)
        self.reserve.release()
        try:
            if os.fstat(self._fh.fileno()).st_ino != os.stat(self.path).st_ino:
                raise FileNotFoundError(f"{self.path} was removed or replaced while recording")
        except OSError as exc:
            self.write_error = self.write_error or exc
            with contextlib.suppress(OSError):
                self._fh.close()
            _WRITE_FAILED.append(exc)
            print(f"record: error: {self.folder}: the bag was removed or replaced while "
                  f"recording; the {self.writer.message_count} messages written are lost",
                  file=sys.stderr, flush=True)
            return
        meta = dict(self.run_meta)
        meta.update({f"count:{ch.topic}": str(self._count(ch))
                     for ch in self.channels.values()})
        meta["dropped_states"] = str(self.dropped)
        meta["lost_messages"] = str(self.lost)
        meta["state_sequence_jumps"] = str(self.sequence_jumps)
        meta["clock_resets"] = str(self.clock_resets)
        meta["clock_refused"] = str(self.clock_refused)
        meta["write_error"] = ("" if self.write_error is None else
                               f"{errno.errorcode.get(self.write_error.errno, 'error')}: "
                               f"{self.write_error.strerror or self.write_error}")
        text = self.bag_metadata()
        summary_ok = yaml_ok = False
        failure = None
        try:
            self.writer.finish([("snake_glider_run", meta),
                                ("rosbag2", {"serialized_metadata": text})])
            summary_ok = True
            tmp = os.path.join(self.folder, ".metadata.yaml.tmp")
            try:
                with open(tmp, "w") as fh:
                    fh.write(text)
                os.replace(tmp, os.path.join(self.folder, "metadata.yaml"))
            except OSError:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
                raise
            yaml_ok = True
        except OSError as exc:
            failure = exc
            self.write_error = self.write_error or exc
        with contextlib.suppress(OSError):
            self._fh.close()
        total = self.writer.message_count
        if self.write_error is None:
            print(f"record: wrote {total} messages to {self.folder} ({self._events()})",
                  file=sys.stderr, flush=True)
            return
        _WRITE_FAILED.append(self.write_error)
        why = self.write_error.strerror or self.write_error
        if yaml_ok:
            end = (f"the bag is finished with the {total} messages written before (up to the "
                   f"last complete chunk), {self.lost} lost (lost_messages in its metadata)")
        elif summary_ok:
            end = (f"the MCAP file is finished with the {total} messages written before, "
                   f"{self.lost} lost, but metadata.yaml could not be written "
                   f"({failure.strerror or failure})")
        else:
            end = (f"the bag could not be finished ({failure.strerror or failure}): its "
                   f"{total} messages in complete chunks are readable front to back (replay)")
        print(f"record: error: {self.folder}: writing failed ({why}); {end}",
              file=sys.stderr, flush=True)


def main(argv=None):
    code = runtime.run_node(RecordNode, argv)
    return code or (1 if _WRITE_FAILED else 0)


if __name__ == "__main__":
    raise SystemExit(main())
