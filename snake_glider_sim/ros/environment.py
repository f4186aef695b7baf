"""The process environment a node needs before rcl reads it: DDS on localhost, the
localhost-only Fast DDS profile, the venv's ament index; and the checks of what the user set.

Nothing happens at import: :func:`apply_defaults` is called by :func:`runtime.run_node` and the
launchers before ``rclpy.init``.
"""
from __future__ import annotations

import os
import sys


# Fast DDS transports on the loopback interface (and shared memory) only.
FASTDDS_PROFILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                               "data", "fastdds_localhost.xml")


def apply_defaults(environ=None):
    """Set what the nodes need in the environment, where the user has not set it: the wheels'
    ament index in the venv prefix (ament_index_python raises without it), DDS discovery on
    localhost only, and Fast DDS transports on the loopback interface (and shared memory)
    only (FASTDDS_PROFILE). Called before ``rclpy.init``, which reads them."""
    env = os.environ if environ is None else environ
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", FASTDDS_PROFILE)


def params_file_error(argv):
    """A one-line reason if a ``--params-file`` argument names a missing or malformed YAML
    file (rcl's own error names neither the problem's line nor the file clearly), else None."""
    import yaml

    args = list(argv or [])
    for i, arg in enumerate(args):
        if arg != "--params-file" or i + 1 >= len(args):
            continue
        path = args[i + 1]
        if not os.path.isfile(path):
            return f"--params-file {path}: file not found (or not a regular file)"
        try:
            with open(path, encoding="utf-8") as fh:
                data = yaml.safe_load(fh)
        except (OSError, UnicodeDecodeError) as exc:
            return f"--params-file {path}: cannot be read ({type(exc).__name__})"
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            return f"--params-file {path}: not valid YAML{where}"
        if not isinstance(data, dict) or not all(
                isinstance(v, dict) and isinstance(v.get("ros__parameters", {}), dict)
                for v in data.values()):
            return (f"--params-file {path}: must map node names to "
                    "{ros__parameters: {name: value}}")
    return None


#: Largest ROS_DOMAIN_ID Fast DDS can map to ports with the default port base.
MAX_DOMAIN_ID = 232


def environment_error(env=None):
    """The problem with the environment variables a node reads before rcl does, or None:
    ROS_DOMAIN_ID outside 0..232 (Fast DDS prints multi-line errors and the node exits 1),
    FASTDDS_DEFAULT_PROFILES_FILE naming no readable file (Fast DDS would go on without the
    localhost-only profile, listening on every interface)."""
    env = os.environ if env is None else env
    domain = env.get("ROS_DOMAIN_ID", "").strip()
    if domain:
        try:
            ok = 0 <= int(domain) <= MAX_DOMAIN_ID
        except ValueError:
            ok = False
        if not ok:
            return (f"ROS_DOMAIN_ID must be an integer 0..{MAX_DOMAIN_ID}, got "
                    f"{_show_text(domain)}")
    profile = env.get("FASTDDS_DEFAULT_PROFILES_FILE", "")
    if profile and not (os.path.isfile(profile) and os.access(profile, os.R_OK)):
        return (f"FASTDDS_DEFAULT_PROFILES_FILE={_show_text(profile)} is not a readable file "
                f"(unset it to use snake_glider's localhost-only profile)")
    return None


def _show_text(value, limit=100):
    """``value`` quoted for an error line, cut to ``limit`` characters."""
    text = str(value)
    return repr(text if len(text) <= limit else text[:limit] + "...") + (
        f" ({len(text)} characters)" if len(text) > limit else "")
