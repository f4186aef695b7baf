"""The recorder node: ``ros2 run snake_glider_sim record``.

Writes a rosbag2 bag as ``ros2 bag record -s mcap`` does: a folder ``OUTPUT/`` holding
``OUTPUT_0.mcap`` and ``metadata.yaml`` (version 9: topics with types, the publishers'
offered QoS, serialization format, counts, start and duration, compression none). In the
MCAP: profile ``ros2``, message encoding ``cdr``, schema encoding ``ros2msg`` with the .msg
text and its dependencies spelled as rosbag2 spells them (``MSG: std_msgs/Header``), channel
metadata ``offered_qos_profiles`` and ``topic_type_hash``, and the metadata records
``rosbag2`` (the metadata.yaml text) and ``snake_glider_run`` (the run's parameters, message
counts, dropped states). The bag is finished on SIGINT or SIGTERM; messages are written in
chunks of ``chunk_size`` bytes, so a SIGKILL loses at most the unfinished chunk and the
metadata.yaml (replay reads such a folder front to back).

Time: like ``ros2 bag record --use-sim-time``, with ``-p use_sim_time:=true`` the log time of
each message is the simulation time at its reception (the newest ``/clock`` received before
it), so a run faster than real time is stored (and plays) on the simulation timeline;
without, the wall time of its reception. The publish time is the sender's timestamp.

Taking the messages: not one executor callback per message (each a wake-up of this process,
~0.35 ms of CPU next to a lockstep simulator on few cores: benchmarks/bench_stack.py) but in
batches, POLL_HZ times a wall second: a timer takes every queued message of every topic,
orders them by their DDS reception time and writes them. The log time does not depend on
when the batch is taken: it is computed from the reception times (the clock value in effect
at each reception, as the node's clock would have read it in a callback then). The readers'
queues (QOS, 1000 deep) hold ~1 s of a 1 kHz stack between two polls.

Outputs are never overwritten by accident: an existing ``output`` is refused unless
``overwrite:=true``; the default name ``bags/rosbag2_YYYY_MM_DD-HH_MM_SS`` is created
exclusively, with ``_2``, ``_3``, ... appended when two recorders start in the same second.

Dropped messages: the simulator numbers its states (``ChainState.step``); the recorder counts
gaps in that sequence per publisher (by publisher GID, so two simulators on one topic do not
look like gaps of each other) and reports them in the log and the metadata.
"""
from __future__ import annotations

import contextlib
import datetime
import fcntl
import json
import os
import re
import shutil
import struct
import sys

from . import common

from rclpy.callback_groups import CallbackGroup  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,  # noqa: E402
                       ReliabilityPolicy)

#: topic -> ROS type recorded by default.
DEFAULT_TOPICS = {
    common.STATE_TOPIC: "snake_glider_msgs/msg/ChainState",
    common.COMMAND_TOPIC: "snake_glider_msgs/msg/JointCommand",
    common.JOINT_STATES_TOPIC: "sensor_msgs/msg/JointState",
    common.CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
    common.DIAGNOSTICS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
    "markers": "visualization_msgs/msg/MarkerArray",  # the markers node (3D for RViz, Foxglove)
    "heading_status": "snake_glider_msgs/msg/HeadingStatus",  # the heading controller
    "heading_goal": "std_msgs/msg/Float64",  # its goal, rad (when someone publishes one)
}
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
               "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"}
#: The recorder's own subscription: reliable, deep enough for a burst of a lockstep run.
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: Batches of queued messages taken per wall second (see the module docstring).
POLL_HZ = 50.0
#: rosbag2's metadata format written here (Jazzy and Kilted write 9).
BAG_VERSION = 9
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: Set when writing failed; main() then exits non-zero (the bag is incomplete).
_WRITE_FAILED = []


class _Polled(CallbackGroup):
    """Entities no executor waits on or runs: the recorder's poll timer takes their messages
    (in batches, see the module docstring)."""

    def can_execute(self, entity):
        return False

    def beginning_execution(self, entity):
        return False

    def ending_execution(self, entity):
        pass


class RecordError(ValueError):
    """A bad parameter or an output that cannot be written; the message says which."""


# ----------------------------------------------------------------------------- schemas
def _share(pkg):
    from ament_index_python.packages import get_package_share_directory

    return get_package_share_directory(pkg)


def _msg_text(ros_type):
    pkg, _, name = ros_type.split("/")
    with open(os.path.join(_share(pkg), "msg", name + ".msg")) as fh:
        return fh.read()


def _dependencies(ros_type, text):
    """(canonical ``pkg/msg/Type``, name as rosbag2 writes it after ``MSG:``) per field type.

    rosbag2 (LocalMessageDefinitionSource) writes the dependency's name as the field type is
    spelled in the .msg text (``std_msgs/Header``), a same-package type without a slash with
    its package in front; Foxglove's and Rerun's parsers match that name literally."""
    pkg = ros_type.split("/")[0]
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        token = line.split()[0]
        base = re.sub(r"<=\d+$", "", re.sub(r"\[.*\]$", "", token))
        if base in _PRIMITIVES:
            continue
        if base == "Header":
            p, n = "std_msgs", "Header"
        elif "/" in base:
            p, n = base.split("/")[0], base.split("/")[-1]
        else:
            p, n = pkg, base
        deps.append((f"{p}/msg/{n}", f"{p}/{n}"))
    return deps


def schema_text(ros_type):
    """The .msg text of ``ros_type`` and its transitive dependencies, as rosbag2 writes it."""
    text = _msg_text(ros_type)
    seen, order = {ros_type}, []
    stack = list(reversed(_dependencies(ros_type, text)))
    while stack:
        dep, spelled = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dep_text = _msg_text(dep)
        order.append((spelled, dep_text))
        stack.extend(reversed(_dependencies(dep, dep_text)))
    parts = [text.rstrip("\n")]
    for spelled, dep_text in order:
        parts.append("=" * 80 + f"\nMSG: {spelled}\n" + dep_text.rstrip("\n"))
    return "\n".join(parts) + "\n"


def type_hash(ros_type):
    """The type's RIHS01 hash from its generated type description (empty if unknown)."""
    pkg, _, name = ros_type.split("/")
    try:
        with open(os.path.join(_share(pkg), "msg", name + ".json")) as fh:
            hashes = json.load(fh).get("type_hashes", [])
    except (OSError, ValueError):
        return ""
    return next((h["hash_string"] for h in hashes if h.get("type_name") == ros_type), "")


# ----------------------------------------------------------------------------- QoS
def _duration(d):
    ns = d.nanoseconds
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(qos):
    """A QoS profile in the form of rosbag2's metadata version 9."""
    def name(policy):
        return policy.name.lower()

    return {
        "history": name(qos.history), "depth": int(qos.depth),
        "reliability": name(qos.reliability), "durability": name(qos.durability),
        "deadline": _duration(qos.deadline), "lifespan": _duration(qos.lifespan),
        "liveliness": name(qos.liveliness),
        "liveliness_lease_duration": _duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def _yaml(obj):
    import yaml

    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False)


# ----------------------------------------------------------------------------- CDR
def clock_ns(cdr):
    """Nanoseconds of a serialised rosgraph_msgs/Clock (int32 sec, uint32 nanosec after the
    encapsulation header), or None when the bytes cannot be one."""
    if len(cdr) < 12 or cdr[0] != 0 or cdr[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack_from("<iI" if cdr[1] == 1 else ">iI", cdr, 4)
    return sec * 1_000_000_000 + nanosec


def _import_type(ros_type):
    pkg, sub, name = ros_type.split("/")
    module = __import__(f"{pkg}.{sub}", fromlist=[name])
    return getattr(module, name)


# ----------------------------------------------------------------------------- output
def default_output(directory="bags"):
    """``bags/rosbag2_YYYY_MM_DD-HH_MM_SS`` (rosbag2's default name), created exclusively."""
    stamp = datetime.datetime.now().strftime("%Y_%m_%d-%H_%M_%S")
    base = os.path.join(directory, f"rosbag2_{stamp}")
    os.makedirs(directory, exist_ok=True)
    for k in range(1, 10000):
        path = base if k == 1 else f"{base}_{k}"
        try:
            os.mkdir(path)  # atomic: two recorders never get the same folder
            return path
        except FileExistsError:
            continue
    raise RecordError(f"no free default output name under {directory}")


def _is_bag_folder(path):
    """Whether ``path`` holds only what ``record`` writes there: metadata.yaml and
    ``<name>_<k>.mcap`` regular files (MCAP magic or empty), at least one of them."""
    name = os.path.basename(os.path.normpath(path))
    entries = os.listdir(path)
    if not entries:
        return False
    for entry in entries:
        full = os.path.join(path, entry)
        if os.path.islink(full) or not os.path.isfile(full):
            return False
        if entry == "metadata.yaml":
            continue
        if not re.fullmatch(re.escape(name) + r"_\d+\.mcap", entry):
            return False
        with open(full, "rb") as fh:
            head = fh.read(8)
        if head and head != MCAP_MAGIC:
            return False
    return True


def _in_use(path):
    """Whether a running recorder holds one of the bag's MCAP files (its flock)."""
    for entry in os.listdir(path):
        if entry.endswith(".mcap"):
            with open(os.path.join(path, entry), "rb") as fh:
                try:
                    fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    return True
                fcntl.flock(fh, fcntl.LOCK_UN)
    return False


def prepare_output(output, overwrite):
    """Create the bag folder ``output`` (refusing an existing one unless ``overwrite``)."""
    if output.endswith(".mcap"):
        raise RecordError(f"parameter output: {output!r} ends in .mcap, but the recorder "
                          "writes a rosbag2 bag folder; give a folder name (the MCAP inside "
                          "is named <folder>_0.mcap)")
    if os.path.lexists(output):
        if not overwrite:
            raise RecordError(f"parameter output: {output!r} exists; choose another name or "
                              "set overwrite:=true")
        if not os.path.isdir(output) or os.path.islink(output) or not _is_bag_folder(output):
            raise RecordError(f"parameter output: {output!r} exists and is not a bag folder "
                              "written by record (only metadata.yaml and <name>_N.mcap "
                              "files); not overwriting it")
        if _in_use(output):
            raise RecordError(f"parameter output: {output!r} is being written by a running "
                              "recorder; not overwriting it")
        shutil.rmtree(output)
    parent = os.path.dirname(os.path.abspath(output))
    ancestor = parent
    while not os.path.exists(ancestor):
        ancestor = os.path.dirname(ancestor)
    if not os.path.isdir(ancestor):
        raise RecordError(f"parameter output: {ancestor!r} is a file, not a directory")
    try:
        os.makedirs(parent, exist_ok=True)
        os.mkdir(output)
    except OSError as exc:
        raise RecordError(f"parameter output: cannot create the bag folder {output!r} "
                          f"({exc.strerror or type(exc).__name__})") from None
    return output


class _Channel:
    """One recorded topic: its MCAP channel (registered at its first message, when the
    publishers' offered QoS can be read), counts and time span."""

    def __init__(self, topic, ros_type, schema_id):
        self.topic, self.ros_type, self.schema_id = topic, ros_type, schema_id
        self.id = None
        self.qos = []
        self.count = 0


class RecordNode(Node):
    def __init__(self):
        super().__init__("record")
        self.declare_parameter("output", "")
        self.declare_parameter("overwrite", False)
        self.declare_parameter("topics", list(DEFAULT_TOPICS))
        self.declare_parameter("chunk_size", 65536)
        self.declare_parameter("metadata_json", "{}")
        self.closed = True  # until the writer exists: close() has nothing to finish
        output = self.get_parameter("output").value
        overwrite = self.get_parameter("overwrite").value
        chunk = self.get_parameter("chunk_size").value
        if not isinstance(output, str):
            raise RecordError("parameter output must be a string (a bag folder)")
        if not isinstance(overwrite, bool):
            raise RecordError("parameter overwrite must be true or false")
        if not isinstance(chunk, int) or isinstance(chunk, bool) or \
                not 1024 <= chunk <= 1 << 30:
            raise RecordError(f"parameter chunk_size must be an integer from 1024 to 2^30 "
                              f"bytes, got {chunk!r}")
        try:
            run_meta = json.loads(self.get_parameter("metadata_json").value)
            if not isinstance(run_meta, dict):
                raise ValueError
        except (ValueError, TypeError):
            raise RecordError("parameter metadata_json must be a JSON object") from None
        topics = self.get_parameter("topics").value
        if not isinstance(topics, (list, tuple)) or not all(isinstance(t, str) for t in topics):
            raise RecordError("parameter topics must be a list of topic names")
        topics = list(dict.fromkeys(topics))
        unknown = [t for t in topics if t not in DEFAULT_TOPICS]
        if unknown:
            raise RecordError(f"parameter topics: no known type for {unknown}; "
                              f"known: {sorted(DEFAULT_TOPICS)}")
        from mcap.writer import CompressionType, Writer

        folder = prepare_output(output, overwrite) if output else default_output()
        self.folder = folder
        name = os.path.basename(os.path.normpath(folder))
        self.mcap_name = f"{name}_0.mcap"
        self.path = os.path.join(folder, self.mcap_name)
        try:
            self._fh = open(self.path, "xb")
            # Held while recording: overwrite:=true of another recorder checks it.
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.rmdir(folder)  # nothing of ours left behind to block the next try
            raise RecordError(f"parameter output: cannot write {self.path!r} "
                              f"({exc.strerror or type(exc).__name__})") from None
        self.writer = Writer(self._fh, chunk_size=chunk, compression=CompressionType.NONE)
        self.writer.start(profile="ros2", library="snake_glider record")
        self.closed = False
        self.write_error = None
        self.lost = 0
        self.dropped = 0
        self._last_step = {}  # publisher GID -> last ChainState.step
        self.start_ns = self.end_ns = None
        self.run_meta = {str(k): str(v) for k, v in run_meta.items()}
        self.channels = {}
        self.sim_time = self.get_parameter("use_sim_time").value is True
        self._sim_now_ns = 0  # the newest /clock taken (sim time before the first: 0)
        self._pending = []  # taken, received after the last cut: written by the next poll
        polled = _Polled()
        # rclpy's own /clock subscription (use_sim_time) would wake this process per clock
        # message: taken by the poll too, its newest message keeps the node's clock right.
        self._time_source_subs = [sub for sub in self.subscriptions
                                  if sub.topic_name == common.CLOCK_TOPIC]
        for sub in self._time_source_subs:
            # (its QoS event handlers too: attached to the same reader, a wait set holding
            # them wakes on every /clock message and finds nothing to do, ~4000 times a
            # second in a lockstep run)
            for entity in [sub, *getattr(sub, "event_handlers", ())]:
                polled.add_entity(entity)
                entity.callback_group = polled
        self._subs = []  # (channel or None: a clock read only for the time, subscription)
        for topic in topics:
            ros_type = DEFAULT_TOPICS[topic]
            schema_id = self.writer.register_schema(
                name=ros_type, encoding="ros2msg", data=schema_text(ros_type).encode())
            ch = _Channel(self.resolve_topic_name(topic), ros_type, schema_id)
            ch.is_state = ros_type.endswith("/ChainState")
            ch.is_clock = topic == common.CLOCK_TOPIC
            self.channels[topic] = ch
            self._subs.append((ch, self.create_subscription(
                _import_type(ros_type), topic, lambda m: None, QOS, raw=True,
                callback_group=polled)))
        if self.sim_time and common.CLOCK_TOPIC not in topics:
            self._subs.append((None, self.create_subscription(
                _import_type(DEFAULT_TOPICS[common.CLOCK_TOPIC]), common.CLOCK_TOPIC,
                lambda m: None, QOS, raw=True, callback_group=polled)))
        # Every parameter is read once, here (like rosbag2's recorder): a change at run time
        # would silently do nothing, or (use_sim_time) take the clock from under the poll.
        self.add_on_set_parameters_callback(self._refuse_parameter_changes)
        # (a wall-clock timer: with use_sim_time the node's clock is set by the poll itself)
        from rclpy.clock import Clock, ClockType

        self.create_timer(1.0 / POLL_HZ, common.guarded(self, self.poll),
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        clock = "sim time (/clock)" if self.sim_time else "wall"
        self.get_logger().info(f"recording {len(topics)} topics to {folder} "
                               f"(log time: {clock} clock)")

    # ------------------------------------------------------------------ writing
    def _register(self, ch):
        infos = self.get_publishers_info_by_topic(ch.topic)
        ch.qos = [qos_dict(i.qos_profile) for i in infos]
        ch.id = self.writer.register_channel(
            topic=ch.topic, message_encoding="cdr", schema_id=ch.schema_id,
            metadata={"offered_qos_profiles": _yaml(ch.qos) if ch.qos else "",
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
        for sub in self._time_source_subs:
            newest = None
            while True:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, False)
                if got is None:
                    break
                newest = got[0]
            if newest is not None:
                sub.callback(newest)
        taken = self._pending
        for ch, sub in self._subs:
            for _ in range(QOS.depth):
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                data, info = got
                # (no reception time from the middleware: taken now, written now)
                taken.append((info.get("received_timestamp") or cut, ch, data, info))
        taken.sort(key=lambda m: m[0])
        k = 0
        while k < len(taken) and taken[k][0] <= cut:
            k += 1
        self._pending = taken[k:]
        for received, ch, data, info in taken[:k]:
            self._write(received, ch, data, info)

    def _write(self, received_ns, ch, data, info):
        if ch is None or ch.is_clock:
            clock = clock_ns(data)
            if clock is not None:
                self._sim_now_ns = clock
            if ch is None:
                return
        if self.write_error is not None:
            self.lost += 1
            return
        now = self._sim_now_ns if self.sim_time else received_ns
        try:
            if ch.id is None:
                self._register(ch)
            ch.count += 1
            self.writer.add_message(ch.id, log_time=now, data=data,
                                    publish_time=info.get("source_timestamp") or now,
                                    sequence=ch.count)
        except OSError as exc:  # disk full, device gone: say so, keep the counts
            ch.count -= 1
            self.lost += 1
            self.write_error = exc
            self.get_logger().error(f"writing {self.path} failed ({exc.strerror or exc}); "
                                    "recording stopped, further messages are lost")
            return
        self.start_ns = now if self.start_ns is None else min(self.start_ns, now)
        self.end_ns = now if self.end_ns is None else max(self.end_ns, now)
        if ch.is_state:
            self._check_sequence(data, info.get("publisher_gid"))

    def _check_sequence(self, data, gid):
        key = bytes(gid.get("data", b"")) if isinstance(gid, dict) else repr(gid)
        header = common.state_header(data)
        if header is None:
            return  # not a well-formed ChainState: recorded as is, not counted
        step = header[3]
        last = self._last_step.get(key)
        if last is not None and step > last + 1:
            self.dropped += step - last - 1
            self.get_logger().warning(f"state sequence gap: step {last} -> {step} "
                                      f"({self.dropped} dropped so far)",
                                      throttle_duration_sec=5.0)
        self._last_step[key] = step  # a reset (step back to 0) starts a new sequence

    # ------------------------------------------------------------------ closing
    def bag_metadata(self):
        """The metadata.yaml content, as rosbag2 writes it."""
        start = self.start_ns or 0
        duration = (self.end_ns - start) if self.end_ns is not None else 0
        total = sum(ch.count for ch in self.channels.values())
        topics = [{"topic_metadata": {
            "name": ch.topic, "type": ch.ros_type, "serialization_format": "cdr",
            "offered_qos_profiles": ch.qos, "type_description_hash": type_hash(ch.ros_type)},
            "message_count": ch.count} for ch in self.channels.values() if ch.id is not None]
        info = {
            "version": BAG_VERSION, "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total, "topics_with_message_count": topics,
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.mcap_name],
            "files": [{"path": self.mcap_name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": None, "ros_distro": os.environ.get("ROS_DISTRO", "kilted"),
        }
        return _yaml({"rosbag2_bagfile_information": info})

    def close(self):
        if self.closed:
            return
        # What is still queued or pending (the last ~1/POLL_HZ s): taken and written first.
        with contextlib.suppress(Exception):
            self.poll()
        for received, ch, data, info in self._pending:
            self._write(received, ch, data, info)
        self._pending = []
        self.closed = True
        meta = dict(self.run_meta)
        meta.update({f"count:{ch.topic}": str(ch.count) for ch in self.channels.values()})
        meta["dropped_states"] = str(self.dropped)
        meta["lost_messages"] = str(self.lost)
        text = self.bag_metadata()
        try:
            if os.fstat(self._fh.fileno()).st_ino != os.stat(self.path).st_ino:
                raise FileNotFoundError(f"{self.path} was removed or replaced while recording")
        except OSError as exc:
            self.write_error = self.write_error or exc
            with contextlib.suppress(OSError):
                self._fh.close()
            _WRITE_FAILED.append(exc)
            print(f"record: error: {self.folder}: the bag was removed or replaced while "
                  f"recording; the {sum(ch.count for ch in self.channels.values())} messages "
                  f"written are lost", file=sys.stderr, flush=True)
            return
        try:
            self.writer.add_metadata("snake_glider_run", meta)
            self.writer.add_metadata("rosbag2", {"serialized_metadata": text})
            self.writer.finish()
            self._fh.close()
            tmp = os.path.join(self.folder, ".metadata.yaml.tmp")
            with open(tmp, "w") as fh:
                fh.write(text)
            os.replace(tmp, os.path.join(self.folder, "metadata.yaml"))
        except OSError as exc:
            self.write_error = self.write_error or exc
        total = sum(ch.count for ch in self.channels.values())
        if self.write_error is not None:
            _WRITE_FAILED.append(self.write_error)
            print(f"record: error: {self.folder}: writing failed "
                  f"({self.write_error.strerror or self.write_error}); {total} messages "
                  f"written, {self.lost} lost", file=sys.stderr, flush=True)
            return
        print(f"record: wrote {total} messages to {self.folder} "
              f"({self.dropped} state messages dropped)", file=sys.stderr, flush=True)


def main(argv=None):
    code = common.run_node(RecordNode, argv)
    return code or (1 if _WRITE_FAILED else 0)


if __name__ == "__main__":
    raise SystemExit(main())
