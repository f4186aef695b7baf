"""Reading recordings back: a rosbag2 bag folder (``metadata.yaml`` + ``*.mcap``) or one
``.mcap`` file, front to back, with every check a hostile or damaged file needs.

Used by ``replay`` and the tests. No rclpy: messages decode from the file's own embedded
schemas (mcap_ros2), so a recording is read the way an independent tool reads it.
"""
from __future__ import annotations

import glob
import os
from struct import error as struct_error

MCAP_MAGIC = b"\x89MCAP0\r\n"
CHAIN_STATE = "snake_glider_msgs/msg/ChainState"
#: Largest n_links a replayed state may claim (the simulator's own bound is lower).
MAX_LINKS = 1000


class ReplayError(Exception):
    """The recording cannot be replayed; the message says why."""


def bag_files(path):
    """The MCAP files of a bag folder (in metadata.yaml's order) or ``[path]`` for a file."""
    if os.path.isdir(path):
        meta = os.path.join(path, "metadata.yaml")
        names = None
        if os.path.isfile(meta):
            import yaml

            try:
                with open(meta) as fh:
                    info = yaml.safe_load(fh)["rosbag2_bagfile_information"]
                names = [os.path.basename(str(p)) for p in info["relative_file_paths"]]
            except (OSError, yaml.YAMLError, KeyError, TypeError):
                names = None  # a damaged metadata.yaml: fall back to the folder's files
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
        return (len(msg.link_points) == n + 1 and len(msg.angle_of_attack) == n
                and len(msg.joint_names) == n - 1 and len(msg.joint_position) == n - 1
                and len(msg.joint_effort) == n - 1 and len(msg.roll_pitch_yaw) == 3
                and len(msg.euler) == 3)
    except (AttributeError, TypeError, ValueError):
        return False


def read_states(path, topic=None):
    """Decode the ChainState messages of a bag folder or an MCAP file.

    Parameters
    ----------
    path : str
        Bag folder or ``.mcap`` file.
    topic : str, optional
        The state topic (e.g. ``/robot1/state``); by default the one topic named ``state``
        (in any namespace) with type ChainState.

    Returns
    -------
    (states, topic, warnings) : list of decoded messages, the topic read, list of str
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory

    files = bag_files(path)
    warnings = []
    raw = {}          # topic -> list of (schema, data)
    refused = {}      # topic -> why its messages cannot be decoded
    for file in files:
        _check_magic(file)
        schemas, channels = {}, {}
        read_here = 0
        try:
            with open(file, "rb") as fh:
                # Front to back (not through the summary at the end), so that a file cut
                # short, e.g. by a killed recorder, still gives every message before the cut.
                for record in StreamReader(fh).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        schema = schemas.get(record.schema_id)
                        if not _is_state_topic(record.topic) or \
                                (topic is not None and record.topic != topic):
                            continue
                        if schema is None or schema.name != CHAIN_STATE:
                            refused.setdefault(record.topic, "its type is "
                                               f"{schema.name if schema else 'unknown'}, "
                                               f"not {CHAIN_STATE}")
                        elif record.message_encoding != "cdr" or schema.encoding != "ros2msg":
                            refused[record.topic] = (
                                f"message encoding {record.message_encoding!r} / schema "
                                f"encoding {schema.encoding!r} (only cdr / ros2msg are read)")
                        else:
                            channels[record.id] = (record.topic, schema)
                    elif isinstance(record, Message) and record.channel_id in channels:
                        t, schema = channels[record.channel_id]
                        raw.setdefault(t, []).append((schema, record.data))
                        read_here += 1
        except (McapError, EOFError, ValueError, KeyError, IndexError, struct_error,
                UnicodeDecodeError) as exc:
            if not read_here:
                raise ReplayError(f"{file}: cannot be read ({type(exc).__name__}: "
                                  f"{' '.join(str(exc).split())[:200]})") from None
            warnings.append(f"{file}: file is damaged after {read_here} state messages "
                            f"({type(exc).__name__}); replaying what was readable")
    if not raw:
        if refused:
            t, why = next(iter(refused.items()))
            raise ReplayError(f"{path}: topic {t} cannot be replayed: {why}")
        what = f"topic {topic}" if topic else "a topic named 'state' (in any namespace)"
        raise ReplayError(f"{path}: no {CHAIN_STATE} messages on {what}")
    if len(raw) > 1:
        raise ReplayError(f"{path}: several state topics ({', '.join(sorted(raw))}); "
                          "choose one with --topic")
    (chosen, items), = raw.items()
    factory = DecoderFactory()
    decoders = {}
    states, bad = [], 0
    for schema, data in items:
        try:
            dec = decoders.get(schema.id)
            if dec is None:
                dec = decoders[schema.id] = factory.decoder_for("cdr", schema)
            msg = dec(data)
        except Exception:  # noqa: BLE001  (any decoder failure is the file's fault)
            bad += 1
            continue
        if valid_chain_state(msg):
            states.append(msg)
        else:
            bad += 1
    if bad:
        warnings.append(f"{bad} of {len(items)} messages on {chosen} do not decode as a "
                        f"consistent {CHAIN_STATE} (arrays vs n_links); skipped")
    if not states:
        raise ReplayError(f"{path}: none of the {len(items)} messages on {chosen} is a "
                          f"readable {CHAIN_STATE}")
    return states, chosen, warnings
