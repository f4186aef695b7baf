"""The recorder node: ``ros2 run snake_glider_sim record``.

Subscribes to the stack's topics as raw CDR and writes MCAP in rosbag2's layout: profile
``ros2``, message encoding ``cdr``, schema encoding ``ros2msg`` with the full .msg text and
its dependencies, the offered QoS in each channel's metadata, and the run's parameters as
MCAP metadata (``snake_glider_run``). The file is finished (summary, statistics) on SIGINT
or SIGTERM. Messages are written in chunks of ``chunk_size`` bytes, so a SIGKILL loses at most
the last unfinished chunk (plus the summary, which readers rebuild).

Dropped messages: the simulator numbers its states (``ChainState.step``); the recorder counts
gaps in that sequence and reports them in the log and the metadata (``dropped_states``).
"""
from __future__ import annotations

import datetime
import json
import os
import re
import struct
import sys

from . import common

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
}
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
               "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"}
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
QOS_YAML = ("- history: 1\n  depth: 1000\n  reliability: 1\n  durability: 2\n"
            "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n"
            "  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
            "  avoid_ros_namespace_conventions: false\n")


def _msg_text(ros_type):
    pkg, _, name = ros_type.split("/")
    from ament_index_python.packages import get_package_share_directory

    path = os.path.join(get_package_share_directory(pkg), "msg", name + ".msg")
    with open(path) as fh:
        return fh.read()


def _dependencies(ros_type, text):
    pkg = ros_type.split("/")[0]
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        token = line.split()[0]
        base = re.sub(r"\[.*\]$", "", token)
        base = re.sub(r"<=\d+$", "", base)
        if base in _PRIMITIVES:
            continue
        if base == "Header":
            deps.append("std_msgs/msg/Header")
        elif "/" in base:
            p, n = base.split("/")[0], base.split("/")[-1]
            deps.append(f"{p}/msg/{n}")
        else:
            deps.append(f"{pkg}/msg/{base}")
    return deps


def schema_text(ros_type):
    """The .msg text of ``ros_type`` followed by its transitive dependencies (rosbag2 style)."""
    text = _msg_text(ros_type)
    seen, order, stack = {ros_type}, [], list(reversed(_dependencies(ros_type, text)))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dep_text = _msg_text(dep)
        order.append((dep, dep_text))
        stack.extend(reversed(_dependencies(dep, dep_text)))
    parts = [text.rstrip("\n")]
    for dep, dep_text in order:
        parts.append("=" * 80 + f"\nMSG: {dep}\n" + dep_text.rstrip("\n"))
    return "\n".join(parts) + "\n"


def chain_state_step(cdr):
    """``ChainState.step`` read straight from the CDR bytes (no full deserialisation).

    Layout after the 4-byte encapsulation header: Header (stamp: int32 sec, uint32 nanosec;
    frame_id: uint32 length + bytes), uint8 status, then uint64 step aligned to 8 bytes
    (alignment counted from the end of the encapsulation header).
    """
    endian = "<" if cdr[1] == 1 else ">"
    (length,) = struct.unpack_from(endian + "I", cdr, 12)
    pos = 16 + length + 1 - 4
    pos = 4 + ((pos + 7) // 8) * 8
    return struct.unpack_from(endian + "Q", cdr, pos)[0]


def _import_type(ros_type):
    pkg, sub, name = ros_type.split("/")
    module = __import__(f"{pkg}.{sub}", fromlist=[name])
    return getattr(module, name)


class RecordNode(Node):
    def __init__(self):
        super().__init__("record")
        self.declare_parameter("output", "")
        self.declare_parameter("topics", list(DEFAULT_TOPICS))
        self.declare_parameter("chunk_size", 65536)
        self.declare_parameter("metadata_json", "{}")
        output = self.get_parameter("output").value
        if not output:
            stamp = datetime.datetime.now().strftime("%Y%m%d_%H%M%S")
            output = os.path.join("bags", f"glide_{stamp}.mcap")
        chunk = self.get_parameter("chunk_size").value
        if not isinstance(chunk, int) or chunk < 1024:
            raise ValueError(f"parameter chunk_size must be an integer >= 1024 bytes, got {chunk!r}")
        try:
            run_meta = json.loads(self.get_parameter("metadata_json").value)
            if not isinstance(run_meta, dict):
                raise ValueError
        except ValueError:
            raise ValueError("parameter metadata_json must be a JSON object") from None
        topics = list(self.get_parameter("topics").value)
        unknown = [t for t in topics if t not in DEFAULT_TOPICS]
        if unknown:
            raise ValueError(f"parameter topics: no known type for {unknown}; "
                             f"known: {sorted(DEFAULT_TOPICS)}")
        from mcap.writer import CompressionType, Writer

        os.makedirs(os.path.dirname(os.path.abspath(output)), exist_ok=True)
        self.path = output
        self._fh = open(output, "wb")
        self.writer = Writer(self._fh, chunk_size=chunk, compression=CompressionType.NONE)
        self.writer.start(profile="ros2", library="snake_glider record")
        self.counts, self.dropped, self._last_step = {}, 0, None
        self._seq = {}
        self.closed = False
        self.run_meta = {str(k): str(v) for k, v in run_meta.items()}
        for topic in topics:
            ros_type = DEFAULT_TOPICS[topic]
            schema_id = self.writer.register_schema(
                name=ros_type, encoding="ros2msg", data=schema_text(ros_type).encode())
            channel_id = self.writer.register_channel(
                topic=self.resolve_topic_name(topic), message_encoding="cdr",
                schema_id=schema_id, metadata={"offered_qos_profiles": QOS_YAML})
            self.counts[topic] = 0
            self._seq[topic] = 0
            self.create_subscription(_import_type(ros_type), topic,
                                     self._callback(topic, channel_id), QOS, raw=True)
        self.get_logger().info(f"recording {len(topics)} topics to {output}")

    def _callback(self, topic, channel_id):
        is_state = topic == common.STATE_TOPIC

        def cb(data):
            now = self.get_clock().now().nanoseconds
            self._seq[topic] += 1
            self.writer.add_message(channel_id, log_time=now, data=data, publish_time=now,
                                    sequence=self._seq[topic])
            self.counts[topic] += 1
            if is_state:
                self._check_sequence(data)
        return cb

    def _check_sequence(self, data):
        step = chain_state_step(data)
        last = self._last_step
        if last is not None and step > last + 1:
            self.dropped += step - last - 1
            self.get_logger().warning(f"state sequence gap: step {last} -> {step} "
                                      f"({self.dropped} dropped so far)",
                                      throttle_duration_sec=5.0)
        self._last_step = step

    def close(self):
        if self.closed:
            return
        self.closed = True
        meta = dict(self.run_meta)
        meta.update({f"count:{t}": str(c) for t, c in self.counts.items()})
        meta["dropped_states"] = str(self.dropped)
        self.writer.add_metadata("snake_glider_run", meta)
        self.writer.finish()
        self._fh.close()
        total = sum(self.counts.values())
        print(f"record: wrote {total} messages to {self.path} "
              f"({self.dropped} state messages dropped)", file=sys.stderr, flush=True)


def main(argv=None):
    return common.run_node(RecordNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
