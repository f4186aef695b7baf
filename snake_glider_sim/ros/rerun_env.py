"""The environment for every ``rerun`` command-line process we start: usage analytics off.

The rerun CLI sends usage analytics unless its config file says otherwise, and it keeps that
file under ``$XDG_CONFIG_HOME/rerun`` (data under ``$XDG_DATA_HOME/rerun``). Rather than
change the user's own config, the processes we spawn get XDG dirs of their own
(``$SNAKE_GLIDER_RERUN_HOME``, default ``~/.cache/snake_glider/rerun``) in which
``rerun analytics disable`` has been run once.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys

#: Where every rerun server we start listens: loopback only.
BIND = "127.0.0.1"


def rerun_executable():
    """The venv's ``rerun`` command (next to this interpreter), else the one on PATH."""
    here = os.path.join(os.path.dirname(sys.executable), "rerun")
    return here if os.access(here, os.X_OK) else "rerun"


def rerun_binary():
    """The viewer binary itself: the venv's ``rerun`` script is a Python wrapper that runs it
    as a child, so a signal to the wrapper alone would leave the server behind."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    exe = os.path.join(os.path.dirname(spec.origin), "rerun") if spec else ""
    return exe if os.access(exe, os.X_OK) else rerun_executable()


def check_ports(ports, error):
    """``ports`` ({option: port}) are 1..65535 and distinct; else raise ``error(message)``."""
    for opt, port in ports.items():
        if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
            raise error(f"{opt} {port}: a port is 1..65535")
    if len(set(ports.values())) < len(ports):
        raise error(f"{' and '.join(ports)} are both {next(iter(ports.values()))}")


def check_free(opt, port, error):
    """Raise ``error(message)`` unless ``port`` can be bound on BIND (as the server binds)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((BIND, port))
        except OSError as exc:
            raise error(f"{BIND}:{port} ({opt}) is not free ({exc.strerror}); pick "
                        f"another with {opt}") from None


def analytics_off_env(base=None):
    """``base`` (default os.environ) with XDG dirs where rerun's analytics are disabled."""
    env = dict(os.environ if base is None else base)
    home = env.get("SNAKE_GLIDER_RERUN_HOME") or os.path.join(
        os.path.expanduser("~"), ".cache", "snake_glider", "rerun")
    env["XDG_CONFIG_HOME"] = os.path.join(home, "config")
    env["XDG_DATA_HOME"] = os.path.join(home, "data")
    config = os.path.join(env["XDG_CONFIG_HOME"], "rerun", "analytics.json")
    if not os.path.isfile(config):
        os.makedirs(os.path.dirname(config), exist_ok=True)
        subprocess.run([rerun_executable(), "analytics", "disable"], env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60,
                       check=False)
    return env
