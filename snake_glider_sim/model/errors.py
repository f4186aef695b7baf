"""Error types raised by the model library at its boundary, and the checks of number
arguments that raise them."""
import math

import numpy as np


class ModelInputError(ValueError):
    """A caller passed something the model cannot use (wrong shape, non-finite, out of range).

    The message names the argument and what was wrong with it; it is meant to be shown to a
    user as is (nodes and command-line tools print it without a traceback).
    """


def check_number(value, name, lo, hi, unit):
    """``value`` as a float if it is a real number within lo..hi, else ModelInputError naming
    ``name``, the range and the value (quoted at most ~60 characters)."""
    ok = not isinstance(value, (bool, np.bool_)) and (
        isinstance(value, (int, float, np.integer, np.floating)) or
        (isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"))
    if ok:
        try:
            v = float(value)
        except (OverflowError, ValueError):
            ok = False
        else:
            ok = np.isfinite(v) and lo <= v <= hi
    if not ok:
        shown = repr(value)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise ModelInputError(f"{name} must be a finite number in {lo:g}..{hi:g} {unit}, got "
                              f"{shown}")
    return v


def check_angle(value, name):
    """``value`` as a float if it is a finite number (an angle or a time), else
    ModelInputError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelInputError(f"{name} must be a number (rad), got {value!r}") from None
    if not math.isfinite(v):
        raise ModelInputError(f"{name} must be finite (rad), got {value!r}")
    return v


def check_positive(value, name, unit):
    """``value`` as a float if it is a finite number > 0, else ModelInputError naming
    ``name`` and its ``unit``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelInputError(f"{name} must be a number ({unit}), got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ModelInputError(f"{name} must be a positive number ({unit}), got {value!r}")
    return v
