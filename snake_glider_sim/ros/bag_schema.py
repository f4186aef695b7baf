"""What a rosbag2 MCAP says about its topics, as rosbag2 writes it: the ``ros2msg`` schema text
of a message type with its dependencies (``MSG: std_msgs/Header``), the RIHS01 type hash, the
offered QoS profiles as YAML, message classes by their ROS type name."""
from __future__ import annotations

import json
import os
import re
import sys

_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
               "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"}


def _share(pkg):
    """The share folder of an interface package: by the ament index (AMENT_PREFIX_PATH), or,
    where that is unset, in this interpreter's prefix (the venv, where the wheels and the
    interface packages built here live: environment.apply_defaults' default)."""
    from ament_index_python.packages import get_package_share_directory

    if "AMENT_PREFIX_PATH" not in os.environ:
        path = os.path.join(sys.prefix, "share", pkg)
        if os.path.isfile(os.path.join(path, "package.xml")):
            return path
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


def to_yaml(obj):
    import yaml

    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False)


def import_type(ros_type):
    pkg, sub, name = ros_type.split("/")
    module = __import__(f"{pkg}.{sub}", fromlist=[name])
    return getattr(module, name)
