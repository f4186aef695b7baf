"""The recorder node: ``ros2 run snake_glider_sim record``.

Writes a rosbag2 bag as ``ros2 bag record -s mcap`` does: a folder ``OUTPUT/`` holding
``OUTPUT_0.mcap`` and ``metadata.yaml`` (version 9: topics with types, the publishers'
offered QoS, serialization format, counts, start and duration, compression none). In the
MCAP: profile ``ros2``, message encoding ``cdr``, schema encoding ``ros2msg`` with the .msg
text and its dependencies spelled as rosbag2 spells them (``MSG: std_msgs/Header``), channel
metadata ``offered_qos_profiles`` and ``topic_type_hash``, and the metadata records
``rosbag2`` (the metadata.yaml text) and ``snake_glider_run`` (the run's parameters, message
counts, dropped states and the events below). The bag is finished on SIGINT or SIGTERM;
messages are written in chunks of ``chunk_size`` bytes (McapFile), so a SIGKILL loses at most
the unfinished chunk and the metadata.yaml, leaving whole chunks only (replay reads such a
folder front to back; the space reserve, below, stays behind).

Time: like ``ros2 bag record --use-sim-time``, with ``-p use_sim_time:=true`` the log time of
each message is the simulation time at its reception (the newest ``/clock`` accepted before
it, see below), so a run faster than real time is stored (and plays) on the simulation
timeline; without, the wall time of its reception. The publish time is the sender's timestamp.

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

Faults of the file system: the MCAP file only ever grows by whole units (header; one chunk
with its message indexes; metadata, summary and footer), each written at the end of the last
complete one; a failed write (ENOSPC, EIO, ...) is rolled back (the file truncated to that
end), the recording stops, and the bag is finished at once (the node then exits): summary and
footer describing the complete chunks, metadata records with ``lost_messages`` (those of the
unfinished chunk and every message taken after) and ``write_error``, then metadata.yaml; one
error line, exit 1. The room for that is kept from the start: a preallocated file
``.record_reserve`` in the bag folder (RESERVE_MIN_BYTES, grown with the summary to twice what
finishing needs), deleted when the bag is finished, so a disk filled by anyone leaves space
for the summary and metadata.yaml.
"""
from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import json
import os
import re
import shutil
import struct
import sys
import zlib

from . import common

from rclpy.callback_groups import CallbackGroup  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,  # noqa: E402
                       ReliabilityPolicy)

#: topic -> ROS type recorded by default.
DEFAULT_TOPICS = {
    common.STATE_TOPIC: "snake_glider_msgs/msg/ChainState",
    common.COMMAND_TOPIC: "snake_glider_msgs/msg/JointCommand",
    common.TRAJECTORY_TOPIC: "trajectory_msgs/msg/JointTrajectory",  # position mode, timed
    common.JOINT_STATES_TOPIC: "sensor_msgs/msg/JointState",
    common.CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
    common.DIAGNOSTICS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
    "markers": "visualization_msgs/msg/MarkerArray",  # the markers node (3D for RViz, Foxglove)
    "heading_status": "snake_glider_msgs/msg/HeadingStatus",  # the heading controller
    "heading_goal": "std_msgs/msg/Float64",  # its goal, rad (when someone publishes one)
    # the robot of ROS's conventions (sim parameter publish_tf; model.robot_description)
    common.TF_TOPIC: "tf2_msgs/msg/TFMessage",
    common.TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage",
    common.ROBOT_DESCRIPTION_TOPIC: "std_msgs/msg/String",
    common.ODOM_TOPIC: "nav_msgs/msg/Odometry",
}
#: Topics whose publishers latch (transient local): subscribed alike, so that what was
#: published before the recorder started is in the bag (rosbag2 adapts its QoS the same way).
LATCHED_TOPICS = (common.TF_STATIC_TOPIC, common.ROBOT_DESCRIPTION_TOPIC)
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
               "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"}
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
#: Batches of queued messages taken per wall second (see the module docstring).
POLL_HZ = 50.0
#: rosbag2's metadata format written here (Jazzy and Kilted write 9).
BAG_VERSION = 9
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: Set when writing failed; main() then exits non-zero (the bag is incomplete).
_WRITE_FAILED = []
#: A forward step of /clock beyond this much sim time past the newest accepted /clock is
#: refused (the simulator's longest step is 1 / rate_hz = 10 s; a pause keeps its clock going
#: in periods; a reset or restart goes back, which is accepted), s: the rule every node's
#: time source follows (common.ClockGuard).
MAX_CLOCK_JUMP_S = common.MAX_CLOCK_JUMP_S
#: No publisher sends states faster than this (the simulator's shortest wall period is 1 us,
#: sim.WALL_PERIOD_RANGE_S; it reaches a few kHz): a step gap of more states than fit in the
#: wall time between two receptions (plus the slack below, for delivery latency) is a jump.
MAX_STATE_RATE_HZ = 1.0e6
STATE_LATENCY_SLACK_S = 0.1
#: The free space kept for finishing the bag on a full disk (summary, metadata records,
#: metadata.yaml and its temporary copy): a preallocated file in the bag folder, at least this
#: large, and at least RESERVE_MIN_BYTES + 2 x the summary written so far (it grows with it).
RESERVE_MIN_BYTES = 256 * 1024
RESERVE_NAME = ".record_reserve"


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
    """Whether ``path`` holds only what ``record`` writes there: metadata.yaml, its space
    reserve and ``<name>_<k>.mcap`` regular files (MCAP magic or empty), at least one of
    them."""
    name = os.path.basename(os.path.normpath(path))
    entries = os.listdir(path)
    if not entries:
        return False
    for entry in entries:
        full = os.path.join(path, entry)
        if os.path.islink(full) or not os.path.isfile(full):
            return False
        if entry in ("metadata.yaml", RESERVE_NAME):  # (the reserve: left by a SIGKILL)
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


# ----------------------------------------------------------------------------- MCAP file
class McapFile:
    """The MCAP writer of ``record``, on a file descriptor.

    The layout of mcap's ``Writer`` as ``record`` uses it (chunked, no compression, every
    index, schemas and channels in the first chunk and repeated in the summary, statistics,
    summary offsets, chunk and summary CRCs), but the file only ever grows by whole units:
    the header; one chunk with its message indexes; the metadata records with the summary and
    footer. Each unit is written (pwrite) at ``end``, the end of the last complete one, and
    ``end`` moves only when all of it is written. When a write fails (ENOSPC, EIO, ...) the
    file is truncated back to ``end``, the messages of the unit are counted in ``discarded``
    and the OSError is raised; the summary (finish) describes only complete units, so a file
    finished after a failure holds every message up to the last complete chunk.
    """

    def __init__(self, fd, chunk_size, profile="", library=""):
        from mcap.data_stream import RecordBuilder
        from mcap.records import Header

        self.fd, self.chunk_size = fd, chunk_size
        self.end = 0
        self.schemas, self.channels = {}, {}
        self.chunk_indexes = []
        #: Messages in complete chunks: count, per channel id, first and last log time.
        self.message_count, self.channel_counts = 0, {}
        self.start_time = self.end_time = 0
        self.discarded = 0  # messages of units whose write failed
        self.summary_bytes = 4096  # what the summary will take (records added as they come)
        self._new_chunk()
        header = RecordBuilder()
        Header(profile=profile, library=library).write(header)
        self._append(MCAP_MAGIC + header.end())

    # ---------------------------------------------------------------- units
    def _append(self, data):
        """Write ``data`` at ``end``, all or nothing (the file truncated back on a failure)."""
        view = memoryview(data)
        done = 0
        try:
            while done < len(view):
                n = os.pwrite(self.fd, view[done:], self.end + done)
                if n <= 0:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                done += n
        except OSError:
            self.truncate()
            raise
        self.end += len(view)

    def truncate(self):
        """Cut the file back to the end of its last complete unit (True if that worked)."""
        try:
            os.ftruncate(self.fd, self.end)
            return True
        except OSError:
            return False

    def _new_chunk(self):
        from mcap.data_stream import RecordBuilder

        self._records = RecordBuilder()
        self._indexes = {}  # channel id -> MessageIndex (insertion order: mcap's)
        self._counts = {}
        self._messages = 0
        self._t0 = self._t1 = 0

    @staticmethod
    def _size(record):
        from mcap.data_stream import RecordBuilder

        b = RecordBuilder()
        record.write(b)
        return b.count

    # ---------------------------------------------------------------- records
    def register_schema(self, name, encoding, data):
        from mcap.records import Schema

        schema = Schema(id=len(self.schemas) + 1, data=data, encoding=encoding, name=name)
        self.schemas[schema.id] = schema
        schema.write(self._records)
        self.summary_bytes += self._size(schema)
        return schema.id

    def register_channel(self, topic, message_encoding, schema_id, metadata=None):
        from mcap.records import Channel

        channel = Channel(id=len(self.channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata or {}))
        self.channels[channel.id] = channel
        channel.write(self._records)
        self.summary_bytes += self._size(channel)
        return channel.id

    def add_message(self, channel_id, log_time, data, publish_time, sequence=0):
        """Add a message to the chunk; a full chunk is written (OSError: see the class)."""
        from mcap.records import Message, MessageIndex

        # (checked before anything is added: a bad number must not leave half a record)
        if channel_id not in self.channels:
            raise ValueError(f"unknown channel {channel_id}")
        for name, t in (("log_time", log_time), ("publish_time", publish_time)):
            if not isinstance(t, int) or not 0 <= t < 1 << 64:
                raise ValueError(f"{name} {t!r} is not a uint64 of nanoseconds")
        offset = self._records.count
        Message(channel_id=channel_id, log_time=log_time, data=bytes(data),
                publish_time=publish_time, sequence=sequence & 0xFFFFFFFF).write(self._records)
        index = self._indexes.get(channel_id)
        if index is None:
            index = self._indexes[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, offset))
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        self._t0 = log_time if self._messages == 0 else min(self._t0, log_time)
        self._t1 = max(self._t1, log_time)
        self._messages += 1
        if self._records.count > self.chunk_size:
            self.flush_chunk()

    def flush_chunk(self):
        """Write the chunk in progress (if it has messages) with its message indexes."""
        from mcap.data_stream import RecordBuilder
        from mcap.records import Chunk, ChunkIndex

        if self._messages == 0:
            return
        data = self._records.end()
        unit = RecordBuilder()
        Chunk(compression="", data=data, message_start_time=self._t0,
              message_end_time=self._t1, uncompressed_crc=zlib.crc32(data),
              uncompressed_size=len(data)).write(unit)
        chunk_length = unit.count
        offsets = {}
        for cid, index in self._indexes.items():
            offsets[cid] = self.end + unit.count
            index.write(unit)
        chunk_index = ChunkIndex(
            message_start_time=self._t0, message_end_time=self._t1,
            chunk_start_offset=self.end, chunk_length=chunk_length,
            message_index_offsets=offsets, message_index_length=unit.count - chunk_length,
            compression="", compressed_size=len(data), uncompressed_size=len(data))
        n, counts, t0, t1 = self._messages, self._counts, self._t0, self._t1
        self._new_chunk()  # (its messages are written now, or discarded)
        try:
            self._append(unit.end())
        except OSError:
            self.discarded += n
            raise
        self.chunk_indexes.append(chunk_index)
        self.summary_bytes += self._size(chunk_index)
        self.start_time = t0 if self.message_count == 0 else min(self.start_time, t0)
        self.end_time = max(self.end_time, t1)
        self.message_count += n
        for cid, k in counts.items():
            self.channel_counts[cid] = self.channel_counts.get(cid, 0) + k

    @property
    def pending(self):
        """Messages added but not yet in a complete chunk."""
        return self._messages

    def discard_chunk(self):
        """Drop the chunk in progress (its messages counted in ``discarded``)."""
        self.discarded += self._messages
        self._new_chunk()

    def finish(self, metadata=()):
        """Metadata records, data end, summary, footer and magic, as one unit after the last
        complete chunk (call flush_chunk first: a chunk in progress is not written)."""
        from mcap.data_stream import RecordBuilder
        from mcap.opcode import Opcode
        from mcap.records import (DataEnd, Footer, Metadata, MetadataIndex, Statistics,
                                  SummaryOffset)

        unit = RecordBuilder()
        metadata_indexes = []
        for name, data in metadata:
            offset = self.end + unit.count
            Metadata(name=name, metadata=dict(data)).write(unit)
            metadata_indexes.append(MetadataIndex(offset=offset,
                                                  length=self.end + unit.count - offset,
                                                  name=name))
        DataEnd(data_section_crc=0).write(unit)
        summary_start = self.end + unit.count
        summary = RecordBuilder()
        groups = []

        def group(opcode, records):
            start = summary.count
            for record in records:
                record.write(summary)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                        group_length=summary.count - start))

        group(Opcode.SCHEMA, self.schemas.values())
        group(Opcode.CHANNEL, self.channels.values())
        group(Opcode.STATISTICS, [Statistics(
            message_count=self.message_count, schema_count=len(self.schemas),
            channel_count=len(self.channels), attachment_count=0,
            metadata_count=len(metadata_indexes), chunk_count=len(self.chunk_indexes),
            message_start_time=self.start_time, message_end_time=self.end_time,
            channel_message_counts=dict(self.channel_counts))])
        group(Opcode.CHUNK_INDEX, self.chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, metadata_indexes)
        summary_offset_start = summary_start + summary.count
        for offset in groups:
            offset.write(summary)
        summary_data = summary.end()
        crc = zlib.crc32(summary_data)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     summary_offset_start), crc)
        footer = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
               summary_crc=crc).write(footer)
        self._append(unit.end() + summary_data + footer.end() + MCAP_MAGIC)
        if not self.truncate():  # (bytes left beyond by a failed roll-back: the footer last)
            raise OSError(errno.EIO, f"cannot truncate the file to its footer at {self.end}")


class _Reserve:
    """Free space kept for finishing the bag: a preallocated file (RESERVE_NAME) in the bag
    folder, grown on demand, deleted when the bag is finished."""

    def __init__(self, folder):
        self.path = os.path.join(folder, RESERVE_NAME)
        self.size = 0
        self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)

    def ensure(self, summary_bytes):
        """Room for finishing a bag whose summary takes ``summary_bytes``: RESERVE_MIN_BYTES +
        2 x that (grown to RESERVE_MIN_BYTES + 4 x that: few growths); OSError when the file
        system has no room for it."""
        need = RESERVE_MIN_BYTES + 2 * summary_bytes
        if self.fd is None or need <= self.size:
            return
        target = RESERVE_MIN_BYTES + 4 * summary_bytes
        try:
            os.posix_fallocate(self.fd, self.size, target - self.size)
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                raise
            zeros = bytes(65536)  # no fallocate here: blocks of zeros take the room too
            os.lseek(self.fd, self.size, os.SEEK_SET)
            for at in range(self.size, target, len(zeros)):
                os.write(self.fd, zeros[:target - at])
        self.size = target

    def release(self):
        """Give the room back (deleting the file)."""
        if self.fd is None:
            return
        with contextlib.suppress(OSError):
            os.close(self.fd)
        self.fd = None
        with contextlib.suppress(OSError):
            os.unlink(self.path)


class _Channel:
    """One recorded topic: its MCAP channel (registered at its first message, when the
    publishers' offered QoS can be read), counts and time span."""

    def __init__(self, topic, ros_type, schema_id):
        self.topic, self.ros_type, self.schema_id = topic, ros_type, schema_id
        self.id = None
        self.qos = []
        self.added = 0  # messages given to the writer (their MCAP sequence numbers)


class RecordNode(Node):
    def __init__(self):
        super().__init__("record")
        for name, (default, _, _, _) in PARAMETER_DESCRIPTIONS.items():
            self.declare_parameter(name, default)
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
        common.describe_parameters(self, {name: common.parameter_descriptor(
            default, text, lo, hi, read_only=True)
            for name, (default, lo, hi, text) in PARAMETER_DESCRIPTIONS.items()})
        folder = prepare_output(output, overwrite) if output else default_output()
        self.folder = folder
        name = os.path.basename(os.path.normpath(folder))
        self.mcap_name = f"{name}_0.mcap"
        self.path = os.path.join(folder, self.mcap_name)
        self._fh = self.reserve = None
        try:
            self._fh = open(self.path, "xb", buffering=0)
            # Held while recording: overwrite:=true of another recorder checks it.
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            self.reserve = _Reserve(folder)
            self.writer = McapFile(self._fh.fileno(), chunk, profile="ros2",
                                   library="snake_glider record")
        except OSError as exc:
            # nothing of ours left behind to block the next try
            if self.reserve is not None:
                self.reserve.release()
            if self._fh is not None:
                self._fh.close()
                with contextlib.suppress(OSError):
                    os.unlink(self.path)
            with contextlib.suppress(OSError):
                os.rmdir(folder)
            raise RecordError(f"parameter output: cannot write {self.path!r} "
                              f"({exc.strerror or type(exc).__name__})") from None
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
        # rclpy's own /clock subscription (use_sim_time) would wake this process per clock
        # message: drained by the poll too, which sets the node's clock from the /clock
        # values it accepted (see the module docstring).
        self._time_source_subs = [sub for sub in self.subscriptions
                                  if sub.topic_name == common.CLOCK_TOPIC]
        # (its callback as rclpy made it, kept now: the values given to it have passed this
        # recorder's rules already; a wrapper put on it later would judge and log them again)
        self._time_source_callbacks = [sub.callback for sub in self._time_source_subs]
        for sub in self._time_source_subs:
            # (its QoS event handlers too: attached to the same reader, a wait set holding
            # them wakes on every /clock message and finds nothing to do, ~4000 times a
            # second in a lockstep run)
            for entity in [sub, *getattr(sub, "event_handlers", ())]:
                polled.add_entity(entity)
                entity.callback_group = polled
        self._subs = []  # (channel or None: a clock read only for the time, subscription)
        self._last_received = {}  # channel -> reception time of its last message taken, ns
        for topic in topics:
            ros_type = DEFAULT_TOPICS[topic]
            schema_id = self.writer.register_schema(
                name=ros_type, encoding="ros2msg", data=schema_text(ros_type).encode())
            ch = _Channel(self.resolve_topic_name(topic), ros_type, schema_id)
            ch.is_state = ros_type.endswith("/ChainState")
            ch.is_clock = topic == common.CLOCK_TOPIC
            self.channels[topic] = ch
            self._subs.append((ch, self.create_subscription(
                _import_type(ros_type), topic, lambda m: None,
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
            # (drained unread: the node's clock is set below from the /clock values this
            # recorder accepted, never from a raw one, which may be negative or absurd)
            while True:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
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
        for sub, callback in zip(self._time_source_subs, self._time_source_callbacks):
            msg = sub.msg_type()
            msg.clock.sec, msg.clock.nanosec = divmod(self._sim_now_ns, 1_000_000_000)
            callback(msg)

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
        header = common.state_header(data)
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
        w = self.writer
        total = w.message_count
        start = w.start_time if total else 0
        duration = (w.end_time - start) if total else 0
        topics = [{"topic_metadata": {
            "name": ch.topic, "type": ch.ros_type, "serialization_format": "cdr",
            "offered_qos_profiles": ch.qos, "type_description_hash": type_hash(ch.ros_type)},
            "message_count": self._count(ch)} for ch in self.channels.values()
            if ch.id is not None]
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
    code = common.run_node(RecordNode, argv)
    return code or (1 if _WRITE_FAILED else 0)


if __name__ == "__main__":
    raise SystemExit(main())
