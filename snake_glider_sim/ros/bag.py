"""Reading recordings back: a rosbag2 bag folder (``metadata.yaml`` + ``*.mcap``) or one
``.mcap`` file, front to back, with every check a hostile or damaged file needs.

Used by ``replay`` and the tests. No rclpy: messages decode from the file's own embedded
schemas (mcap_ros2), so a recording is read the way an independent tool reads it.
"""
from __future__ import annotations

import glob
import math
import os
from struct import error as struct_error

MCAP_MAGIC = b"\x89MCAP0\r\n"
CHAIN_STATE = "snake_glider_msgs/msg/ChainState"
#: Largest n_links a replayed state may claim (the simulator's own bound is lower).
MAX_LINKS = 1000
#: Largest |coordinate| of a drawn point, m: 1e5 km, far beyond any glide (the simulator has
#: no ground: 1e5 s of falling at ~10 m/s is 1e3 km). A state further out is not drawn.
MAX_POSITION_M = 1e8
#: Longest joint name drawn (an entity path of the plots), characters.
MAX_NAME_CHARS = 64
#: Characters of a name (topic, type, encoding) quoted in an error or a warning.
QUOTE_CHARS = 100


def quote(text, limit=QUOTE_CHARS):
    """``text`` for a one-line message: control characters escaped, at most ``limit``
    characters of it, the rest counted (a 5 MB topic name is not printed whole)."""
    text = str(text)
    cut = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[:limit])
    return cut if len(text) <= limit else f"{cut}... ({len(text)} characters)"


def quote_list(names, limit=3):
    """At most ``limit`` quoted names, joined, and how many more there are."""
    names = list(names)
    text = ", ".join(quote(n) for n in names[:limit])
    return text if len(names) <= limit else f"{text} and {len(names) - limit} more"


class ReplayError(Exception):
    """The recording cannot be replayed; the message says why."""


#: Largest metadata.yaml read (a real one is a few kB; an alias bomb is refused unread).
MAX_METADATA_BYTES = 1 << 20
#: Largest MCAP chunk (uncompressed) or record accepted: the recorder writes 64 KiB chunks;
#: a 20 kB file that claims gigabytes (a compression bomb) is refused, not inflated.
MAX_CHUNK_BYTES = 256 << 20


def bag_files(path, warnings=None):
    """The MCAP files of a bag folder (in metadata.yaml's order) or ``[path]`` for a file.

    metadata.yaml is trusted only as far as it names files of the folder itself (basenames,
    each once); when it is damaged or names files that are not there, the folder's own
    ``*.mcap`` files are read instead, with a warning appended to ``warnings``."""
    warnings = [] if warnings is None else warnings
    if os.path.isdir(path):
        meta = os.path.join(path, "metadata.yaml")
        names = None
        if os.path.isfile(meta):
            names = _metadata_files(meta)
            if names is None:
                warnings.append(f"{meta}: damaged or not rosbag2 metadata; reading the "
                                "folder's .mcap files")
            elif not all(os.path.isfile(os.path.join(path, n)) for n in names):
                warnings.append(f"{meta}: names files that are not in the folder; reading "
                                "the folder's .mcap files")
                names = None
        files = [os.path.join(path, n) for n in names] if names else \
            sorted(glob.glob(os.path.join(path, "*.mcap")))
        files = [f for f in files if os.path.isfile(f)]
        if not files:
            raise ReplayError(f"{path}: a folder without .mcap files (not a bag)")
        return files
    if not os.path.exists(path):
        raise ReplayError(f"{path}: no such file or bag folder")
    if not os.path.isfile(path):
        raise ReplayError(f"{path}: not a regular file or a bag folder")
    return [path]


def _metadata_files(meta):
    """metadata.yaml's relative_file_paths as basenames, each once; None if unusable."""
    import yaml

    try:
        if os.path.getsize(meta) > MAX_METADATA_BYTES:
            return None
        with open(meta) as fh:
            info = yaml.safe_load(fh)["rosbag2_bagfile_information"]
        paths = info["relative_file_paths"]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        return None
    if not isinstance(paths, list) or not paths or \
            not all(isinstance(p, str) and p for p in paths):
        return None
    return list(dict.fromkeys(os.path.basename(p) for p in paths))


def _check_magic(path):
    if os.path.getsize(path) == 0:
        raise ReplayError(f"{path}: file is empty")
    with open(path, "rb") as fh:
        magic = fh.read(8)
    if magic != MCAP_MAGIC:
        raise ReplayError(f"{path}: not an MCAP file (bad magic bytes)")


def _is_state_topic(name):
    return name == "state" or name.endswith("/state")


def valid_chain_state(msg):
    """Whether a decoded ChainState's arrays agree with its n_links (what the replay
    indexes); a hostile or damaged recording must not crash the logger."""
    try:
        n = int(msg.n_links)
        if not 2 <= n <= MAX_LINKS:
            return False
        if not (len(msg.link_points) == n + 1 and len(msg.angle_of_attack) == n
                and len(msg.joint_names) == n - 1 and len(msg.joint_position) == n - 1
                and len(msg.joint_effort) == n - 1 and len(msg.roll_pitch_yaw) == 3
                and len(msg.euler) == 3 and len(msg.aero_force) in (0, n)):
            return False
        # The joint names become entity paths (plots/joints/NAME/...): short plain names
        # only (the simulator's are joint_1 ... joint_{n-1}).
        if not all(isinstance(j, str) and 0 < len(j) <= MAX_NAME_CHARS and
                   j.replace("_", "").isascii() and j.replace("_", "").isalnum()
                   for j in msg.joint_names):
            return False
        # A point far out would make the drawing (the ground under the trajectory) huge.
        if not all(abs(c) <= MAX_POSITION_M for p in msg.link_points
                   for c in (p.x, p.y, p.z)):
            return False
        # What is drawn and plotted must be finite (the simulator never publishes NaN; a
        # crafted file may).
        numbers = [c for p in msg.link_points for c in (p.x, p.y, p.z)]
        numbers += [c for f in msg.aero_force for c in (f.x, f.y, f.z)]
        numbers += list(msg.roll_pitch_yaw) + list(msg.euler) + list(msg.angle_of_attack)
        numbers += list(msg.joint_position) + list(msg.joint_effort)
        v, q = msg.com_velocity, msg.orientation
        numbers += [v.x, v.y, v.z, q.x, q.y, q.z, q.w]
        stamp = msg.header.stamp
        return all(math.isfinite(x) for x in numbers) and stamp.sec >= 0
    except (AttributeError, TypeError, ValueError):
        return False


def _chunk_records(chunk, damaged):
    """The records of one chunk, its CRC checked (when the writer stored one, as rosbag2 and
    our recorder do); a chunk that fails the check or does not decompress or parse is counted
    in ``damaged`` and gives nothing: the chunk framing around it is intact, so the file goes
    on after it."""
    from mcap.stream_reader import breakup_chunk

    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise ValueError(f"a chunk claims {chunk.uncompressed_size} bytes "
                         f"(limit {MAX_CHUNK_BYTES})")
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except Exception:  # noqa: BLE001  (CRC mismatch, bad compression, bad records inside)
        damaged[0] += 1
        return []


class StateStream:
    """The ChainState messages of one state topic of a recording, decoded one at a time.

    Made by ``open_states``. Iterating yields the consistent messages in file order;
    ``topic`` is the topic read, ``warnings`` (a list of str) grows with damage found and
    messages skipped, ``count`` and ``skipped`` count what was yielded and left out. Memory
    stays that of one chunk, however long the recording.
    """

    def __init__(self, files, topic, channel_ids, warnings):
        self.files, self.topic, self._ids = files, topic, channel_ids
        self.warnings = warnings
        self.count = self.skipped = 0
        self._first = None

    def _decoded(self):
        from mcap_ros2.decoder import DecoderFactory

        factory, decoders = DecoderFactory(), {}
        for file, ids, schemas in self._ids:
            for channel_id, data in _messages(file, ids, self.warnings):
                schema = schemas[channel_id]
                try:
                    dec = decoders.get((file, schema.id))
                    if dec is None:
                        dec = decoders[(file, schema.id)] = factory.decoder_for("cdr", schema)
                    msg = dec(data)
                except Exception:  # noqa: BLE001  (any decoder failure is the file's fault)
                    msg = None
                if msg is not None and valid_chain_state(msg):
                    yield msg
                else:
                    self.skipped += 1

    def __iter__(self):
        if self._first is not None:
            first, self._first = self._first, None
            self.count += 1
            yield first
            rest = self._rest
        else:
            rest = self._decoded()
        for msg in rest:
            self.count += 1
            yield msg
        if self.skipped:
            self.warnings.append(f"{self.skipped} messages on {quote(self.topic)} do not "
                                 f"decode as a consistent, finite {CHAIN_STATE} (within "
                                 f"{MAX_POSITION_M:g} m, plain joint names); skipped")

    def _peek(self):
        """Decode up to the first good message, so that a file with none fails before
        anything is written."""
        self._rest = self._decoded()
        self._first = next(self._rest, None)
        return self._first is not None


def _records(file, warnings, read_so_far):
    """The records of one MCAP file front to back, chunks opened here (size-checked);
    damage after the first readable messages becomes a warning, before them an error."""
    from mcap.exceptions import McapError
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    damaged = [0]
    try:
        with open(file, "rb") as fh:
            # Front to back (not through the summary at the end), so that a file cut short,
            # e.g. by a killed recorder, still gives every message before the cut.
            for record in StreamReader(fh, emit_chunks=True,
                                       record_size_limit=MAX_CHUNK_BYTES).records:
                if isinstance(record, Chunk):
                    yield from _chunk_records(record, damaged)
                else:
                    yield record
    except (McapError, EOFError, ValueError, KeyError, IndexError, struct_error,
            UnicodeDecodeError, MemoryError) as exc:
        why = f"{type(exc).__name__}: {quote(' '.join(str(exc).split()), 200)}"
        if not read_so_far():
            raise ReplayError(f"{file}: cannot be read ({why})") from None
        warnings.append(f"{file}: file is damaged after {read_so_far()} state messages "
                        f"({why}); replaying what was readable")
    finally:
        # (a file whose every chunk is damaged has no state topic: open_states says so)
        if damaged[0]:
            warnings.append(f"{file}: {damaged[0]} damaged chunk(s) (CRC mismatch or "
                            f"unreadable data) skipped; their messages are left out")


def _messages(file, channel_ids, warnings):
    """(channel id, data) of the messages on ``channel_ids`` in one file."""
    from mcap.records import Message

    seen = [0]
    for record in _records(file, warnings, lambda: seen[0]):
        if isinstance(record, Message) and record.channel_id in channel_ids:
            seen[0] += 1
            yield record.channel_id, record.data


def open_states(path, topic=None):
    """The ChainState messages of a bag folder or an MCAP file, as a ``StateStream``.

    Parameters
    ----------
    path : str
        Bag folder or ``.mcap`` file.
    topic : str, optional
        The state topic (e.g. ``/robot1/state``); by default the one topic named ``state``
        (in any namespace) with type ChainState.

    Raises ReplayError (one line) when the recording has no usable state topic, several and
    no ``topic``, or no consistent message on it.
    """
    from mcap.records import Channel, Message, Schema

    warnings = []
    files = bag_files(path, warnings)
    refused, found = {}, {}   # topic -> why not; topic -> [(file, {channel id: schema})]
    for file in files:
        _check_magic(file)
        schemas, ids = {}, {}
        n_msgs = [0]
        # (damage is reported once, by the decoding pass; here it only ends the scan)
        for record in _records(file, [], lambda: n_msgs[0] or int(bool(ids))):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                schema = schemas.get(record.schema_id)
                if not _is_state_topic(record.topic) or \
                        (topic is not None and record.topic != topic):
                    continue
                if schema is None or schema.name != CHAIN_STATE:
                    refused.setdefault(record.topic, "its type is "
                                       f"{quote(schema.name) if schema else 'unknown'}, "
                                       f"not {CHAIN_STATE}")
                elif record.message_encoding != "cdr" or schema.encoding != "ros2msg":
                    refused[record.topic] = (
                        f"message encoding {quote(repr(record.message_encoding))} / schema "
                        f"encoding {quote(repr(schema.encoding))} (only cdr / ros2msg are "
                        f"read)")
                else:
                    ids.setdefault(record.topic, {})[record.id] = schema
            elif isinstance(record, Message):
                if any(record.channel_id in c for c in ids.values()):
                    n_msgs[0] += 1
        for t, channels in ids.items():
            found.setdefault(t, []).append((file, channels))
    if not found:
        if refused:
            t, why = next(iter(refused.items()))
            more = f" (and {len(refused) - 1} other state topics)" if len(refused) > 1 else ""
            raise ReplayError(f"{path}: topic {quote(t)} cannot be replayed: {why}{more}")
        what = f"topic {quote(topic)}" if topic else "a topic named 'state' (in any namespace)"
        raise ReplayError(f"{path}: no {CHAIN_STATE} messages on {what}")
    if len(found) > 1:
        raise ReplayError(f"{path}: several state topics ({quote_list(sorted(found))}); "
                          "choose one with --topic")
    (chosen, per_file), = found.items()
    stream = StateStream(files, chosen,
                         [(f, set(ch), dict(ch)) for f, ch in per_file], warnings)
    if not stream._peek():
        raise ReplayError(f"{path}: no message on {quote(chosen)} is a readable, consistent "
                          f"{CHAIN_STATE}")
    return stream


def read_states(path, topic=None):
    """All of ``open_states(path, topic)`` in a list: (states, topic, warnings).

    For short recordings and tests; ``open_states`` streams a long one."""
    stream = open_states(path, topic)
    states = list(stream)
    return states, stream.topic, stream.warnings
