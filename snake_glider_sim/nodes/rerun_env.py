"""The environment for every ``rerun`` command-line process we start: usage analytics off.

The rerun CLI sends usage analytics unless its config file says otherwise, and it keeps that
file under ``$XDG_CONFIG_HOME/rerun`` (data under ``$XDG_DATA_HOME/rerun``). Rather than
change the user's own config, the processes we spawn get XDG dirs of their own
(``$SNAKE_GLIDER_RERUN_HOME``, default ``~/.cache/snake_glider/rerun``) in which
``rerun analytics disable`` has been run once.
"""
from __future__ import annotations

import os
import subprocess
import sys


def rerun_executable():
    """The venv's ``rerun`` command (next to this interpreter), else the one on PATH."""
    here = os.path.join(os.path.dirname(sys.executable), "rerun")
    return here if os.access(here, os.X_OK) else "rerun"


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
