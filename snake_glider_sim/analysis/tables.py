"""What every study shares: grids, chunks of cells, and its data files (CSV).

The studies (``studies``, ``steering``, ``gust``) and the runner import from here and from
nothing of each other's but what they run, so that the package has no import circle.
"""
from __future__ import annotations

import csv

import numpy as np

from ..model.limits import DIVERGENCE_ANGLE_DEG


def frange(spec):
    """(start, stop, step) inclusive of stop, rounded so that the grid is exact in decimal."""
    start, stop, step = spec
    if step <= 0 or stop < start:
        raise ValueError(f"range {start} {stop} {step}: need step > 0 and stop >= start")
    return np.round(np.arange(start, stop + step / 2, step), 10)


def chunked(rows, size):
    """Split a list of rows into chunks of at most ``size``."""
    return [rows[i:i + size] for i in range(0, len(rows), size)]


def write_rows(path, columns, rows):
    """CSV with a header; floats written with repr (round-trip exact, deterministic)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([_fmt(v) for v in r])


def _fmt(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if v.is_integer() and abs(v) < 1e15:
            return int(v)
        return "nan" if np.isnan(v) else repr(v)
    return v


def read_rows(path):
    """The CSV back as a dict of float arrays (the tests and replotting use it)."""
    with open(path) as fh:
        reader = csv.reader(fh)
        header = next(reader)
        data = [row for row in reader]
    out = {}
    for k, name in enumerate(header):
        col = [row[k] for row in data]
        try:
            out[name] = np.array(col, dtype=float)
        except ValueError:
            out[name] = np.array(col)
    return out


def percent(mask):
    """Per cent of True in ``mask``."""
    return 100.0 * float(np.mean(mask))


def below_limit(phi, psi):
    """(len(phi), len(psi)) mask of the starts with |phi_i|, |psi_i| below the 80 deg limit
    (the others have reached it at t = 0)."""
    return (np.abs(phi) < DIVERGENCE_ANGLE_DEG)[:, None] & \
        (np.abs(psi) < DIVERGENCE_ANGLE_DEG)[None, :]
