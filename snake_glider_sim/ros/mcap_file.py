"""The MCAP file of a rosbag2 bag as ``record`` writes it (``McapFile``), and its bag folder.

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
import json
import errno
import fcntl
import os
import re
import shutil
import struct
import zlib

from .bag_schema import to_yaml, type_hash

#: rosbag2's metadata format written here (Jazzy and Kilted write 9).
BAG_VERSION = 9
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: The free space kept for finishing the bag on a full disk (summary, metadata records,
#: metadata.yaml and its temporary copy): a preallocated file in the bag folder, at least this
#: large, and at least RESERVE_MIN_BYTES + 2 x the summary written so far (it grows with it).
RESERVE_MIN_BYTES = 256 * 1024
RESERVE_NAME = ".record_reserve"


class RecordError(ValueError):
    """A bad parameter or an output that cannot be written; the message says which."""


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


class Reserve:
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


class Channel:
    """One recorded topic: its MCAP channel (registered at its first message, when the
    publishers' offered QoS can be read), counts and time span."""

    def __init__(self, topic, ros_type, schema_id):
        self.topic, self.ros_type, self.schema_id = topic, ros_type, schema_id
        self.id = None
        self.qos = []
        self.added = 0  # messages given to the writer (their MCAP sequence numbers)


def check_options(output, overwrite, chunk, metadata_json, topics, known_topics):
    """The recorder's options checked: ``(output, overwrite, chunk_size, run_meta, topics)``
    (``run_meta`` the dict of ``metadata_json``, ``topics`` without repeats), or RecordError
    naming the parameter. ``known_topics``: topic -> ROS type of the topics that may be
    recorded."""
    if not isinstance(output, str):
        raise RecordError("parameter output must be a string (a bag folder)")
    if not isinstance(overwrite, bool):
        raise RecordError("parameter overwrite must be true or false")
    if not isinstance(chunk, int) or isinstance(chunk, bool) or \
            not 1024 <= chunk <= 1 << 30:
        raise RecordError(f"parameter chunk_size must be an integer from 1024 to 2^30 "
                          f"bytes, got {chunk!r}")
    try:
        run_meta = json.loads(metadata_json)
        if not isinstance(run_meta, dict):
            raise ValueError
    except (ValueError, TypeError):
        raise RecordError("parameter metadata_json must be a JSON object") from None
    if not isinstance(topics, (list, tuple)) or not all(isinstance(t, str) for t in topics):
        raise RecordError("parameter topics must be a list of topic names")
    topics = list(dict.fromkeys(topics))
    unknown = [t for t in topics if t not in known_topics]
    if unknown:
        raise RecordError(f"parameter topics: no known type for {unknown}; "
                          f"known: {sorted(known_topics)}")
    return output, overwrite, chunk, run_meta, topics


def open_bag(folder, chunk_size):
    """Create the MCAP file of a bag in ``folder`` (made by prepare_output or
    default_output): ``(file, path, reserve, writer)``, the file locked while recording
    (overwrite:=true of another recorder checks it), the space reserve taken, the McapFile
    writing chunks of ``chunk_size`` bytes. RecordError if any of it fails, with nothing
    of ours left behind to block the next try."""
    name = os.path.basename(os.path.normpath(folder))
    mcap_name = f"{name}_0.mcap"
    path = os.path.join(folder, mcap_name)
    fh = reserve = None
    try:
        fh = open(path, "xb", buffering=0)
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        reserve = Reserve(folder)
        writer = McapFile(fh.fileno(), chunk_size, profile="ros2", library="snake_glider record")
    except OSError as exc:
        # nothing of ours left behind to block the next try
        if reserve is not None:
            reserve.release()
        if fh is not None:
            fh.close()
            with contextlib.suppress(OSError):
                os.unlink(path)
        with contextlib.suppress(OSError):
            os.rmdir(folder)
        raise RecordError(f"parameter output: cannot write {path!r} "
                          f"({exc.strerror or type(exc).__name__})") from None
    return fh, path, reserve, writer


def bag_metadata(writer, channels, mcap_name):
    """The metadata.yaml content of a bag, as rosbag2 writes it (what the MCAP file of
    ``writer`` holds; ``channels`` the registered Channels, ``mcap_name`` the file's name in
    the bag folder)."""
    w = writer
    total = w.message_count
    start = w.start_time if total else 0
    duration = (w.end_time - start) if total else 0
    topics = [{"topic_metadata": {
        "name": ch.topic, "type": ch.ros_type, "serialization_format": "cdr",
        "offered_qos_profiles": ch.qos, "type_description_hash": type_hash(ch.ros_type)},
        "message_count": w.channel_counts.get(ch.id, 0)} for ch in channels]
    info = {
        "version": BAG_VERSION, "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total, "topics_with_message_count": topics,
        "compression_format": "", "compression_mode": "",
        "relative_file_paths": [mcap_name],
        "files": [{"path": mcap_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": total}],
        "custom_data": None, "ros_distro": os.environ.get("ROS_DISTRO", "kilted"),
    }
    return to_yaml({"rosbag2_bagfile_information": info})
