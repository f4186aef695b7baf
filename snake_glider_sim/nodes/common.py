"""Plumbing shared by the ROS 2 nodes: environment, clean spin/shutdown, message conversion.

This is the only place where the model's state vector meets ROS messages; the physics stays
in snake_glider_sim.model.
"""
from __future__ import annotations

import os
import sys

import numpy as np

# The wheels' ament index lives in the venv prefix; ament_index_python raises without it.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# Fast DDS transports on the loopback interface (and shared memory) only.
FASTDDS_PROFILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                               "data", "fastdds_localhost.xml")
os.environ.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", FASTDDS_PROFILE)

#: Topic and service names (relative, so a namespace or remapping moves them all), except
#: /clock and /diagnostics: absolute because use_sim_time nodes and ROS's
#: diagnostic_aggregator listen exactly there.
STATE_TOPIC = "state"
COMMAND_TOPIC = "joint_command"
JOINT_STATES_TOPIC = "joint_states"
DIAGNOSTICS_TOPIC = "/diagnostics"
CLOCK_TOPIC = "/clock"

#: Largest chain the nodes accept (simulator start-up, parameters, reset service, state
#: messages to controllers): bounds memory and the time of one step (~2 ms of RK4 at 100).
MAX_LINKS = 100


def time_to_msg(t_s):
    from builtin_interfaces.msg import Time

    sec = int(np.floor(t_s))
    nanosec = int(round((t_s - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=sec, nanosec=nanosec)


def msg_to_time(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def state_from_msg(model, msg):
    """The model's state vector from a snake_glider_msgs/ChainState (raises on mismatch)."""
    from snake_glider_sim.model import ModelInputError

    if msg.n_links != model.n:
        raise ModelInputError(f"state message has n_links={msg.n_links}, controller was "
                              f"built for {model.n}")
    return model.make_state(
        position=(msg.head_position.x, msg.head_position.y, msg.head_position.z),
        euler=msg.euler,
        velocity=(msg.head_velocity.x, msg.head_velocity.y, msg.head_velocity.z),
        omega=(msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z),
        theta=msg.shape_angle, theta_dot=msg.shape_rate)


def spin_until_shutdown(node):
    """Spin; on Ctrl-C or SIGTERM destroy the node and shut down cleanly (exit code 0)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation

    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except rclpy_implementation.RCLError:
        # A signal shuts the context down while a callback is running (a publish, a wait
        # set): that is the requested shutdown, not a failure. Anything else is re-raised.
        if node.context.ok():
            raise
    finally:
        closer = getattr(node, "close", None)
        if closer is not None:
            closer()
        node.destroy_node()
        rclpy.try_shutdown()


def guarded(node, callback, parameters=False):
    """``callback`` wrapped so that an unexpected exception is logged (throttled) and counted
    in ``node.callback_errors`` instead of ending the node: no message, service call or
    parameter change may kill it. A service answers success=False with the error; a
    parameter callback refuses the change. Errors during shutdown still propagate."""
    import functools

    @functools.wraps(callback)
    def wrapper(*args):
        try:
            return callback(*args)
        except Exception as exc:
            if not node.context.ok():
                raise  # the requested shutdown (spin_until_shutdown handles it)
            node.callback_errors = getattr(node, "callback_errors", 0) + 1
            text = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
            node.get_logger().error(f"{callback.__name__} failed ({text}); the node goes on",
                                    throttle_duration_sec=5.0)
            if parameters:
                from rcl_interfaces.msg import SetParametersResult

                return SetParametersResult(successful=False, reason=f"internal error: {text}")
            if len(args) == 2 and hasattr(args[1], "success"):  # a service's response
                args[1].success = False
                args[1].message = f"internal error: {text}"
                return args[1]
            return None

    return wrapper


_libc = []


def release_free_memory():
    """Give freed heap memory back to the OS (glibc malloc_trim). A flood of refused large
    messages leaves the heap grown by their buffers (glibc raises its mmap threshold after
    freeing big blocks, so later ones come from the heap); trimming returns it. No-op off
    glibc."""
    import ctypes

    if not _libc:
        try:
            _libc.append(ctypes.CDLL("libc.so.6").malloc_trim)
        except (OSError, AttributeError):
            _libc.append(None)
    if _libc[0] is not None:
        _libc[0](0)


def _params_file_error(argv):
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


def run_node(node_factory, argv=None):
    """Init rclpy, build the node (a one-line error and exit 2 on bad parameters), spin."""
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.impl.implementation_singleton import rclpy_implementation

    from snake_glider_sim.model import ModelInputError

    args = argv if argv is not None else sys.argv
    problem = _params_file_error(args)
    if problem is None:
        try:
            rclpy.init(args=args)
        except rclpy_implementation.RCLError as exc:
            # (e.g. a params file that is YAML but not rcl's layout); rcl's own text carries
            # source locations of the wheel's build, cut off at the first " at /".
            problem = " ".join(str(exc).split(", at /")[0].split())
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        node = node_factory()
    except (ModelInputError, ValueError, ParameterException, TypeError, OSError) as exc:
        # One line, no traceback: a bad parameter is the user's input, not our bug.
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    spin_until_shutdown(node)
    return 0
