"""The compiled kernels' on-disk cache is never stale (model/kernels/__init__.py).

Numba checks only the file of a cached function: a kernel of rk4.py that calls dynamics.py
and aero.py keeps its cached machine code when aero.py changes. The package empties every
kernel's cache when any kernel source (or plant.py) differs from the fingerprint the caches
were made with. Checked on a copy of the package: a cache hit when nothing changed, a fresh
compilation of the unchanged rk4.py's kernel after a change to aero.py; and
``kernels_cached`` (what makes the sim say that it compiles, at a fresh installation's first
start) false before the first compilation and after the change, true between.
"""
import json
import os
import shutil
import subprocess
import sys

from ros_helpers import REPO

PROBE = """
import json, numpy as np
from snake_glider_sim.model import kernels
cached = kernels.kernels_cached()
p = kernels.describe(3)
x = np.zeros(16); x[6] = 1.0
z = np.zeros(2)
kernels.rk4_period_torque(p, x, z, 1e-3, 1, 0.0, None)
kernels.rk4_period_prescribed(p, x, z, z.copy(), z.copy(), 1e-3, 1, 0.0, None)
kernels.outputs_wind(p, x, z, np.zeros(64), 0.0, np.zeros(3))
s = kernels.rk4_period_torque.stats
print(json.dumps({"cached_before": cached, "hits": sum(s.cache_hits.values()),
                  "misses": sum(s.cache_misses.values()), "file": kernels.rk4.__file__}))
"""


def _probe(root):
    env = dict(os.environ, PYTHONPATH=str(root), NUMBA_CACHE_DIR="")
    env.pop("NUMBA_CACHE_DIR")
    r = subprocess.run([sys.executable, "-c", PROBE], cwd=root, env=env, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_change_in_a_callees_file_recompiles_the_caller(tmp_path):
    shutil.copytree(os.path.join(REPO, "snake_glider_sim"), tmp_path / "snake_glider_sim",
                    ignore=shutil.ignore_patterns("__pycache__"))
    first = _probe(tmp_path)
    assert first["file"].startswith(str(tmp_path)) and first["misses"] >= 1, first
    assert first["cached_before"] is False, first
    again = _probe(tmp_path)
    assert again["hits"] >= 1 and again["misses"] == 0, again  # the cache works
    assert again["cached_before"] is True, again
    aero = tmp_path / "snake_glider_sim" / "model" / "kernels" / "aero.py"
    aero.write_text(aero.read_text() + "\n# a change in the callee's file\n")
    after = _probe(tmp_path)
    assert after["misses"] >= 1 and after["hits"] == 0, after  # rk4.py's kernel compiled anew
    assert after["cached_before"] is False, after
