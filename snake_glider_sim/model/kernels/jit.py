"""How the kernels are compiled: Numba's ``njit(cache=True)``, and :func:`leaf` for the
kernels of the right-hand side's inner loop."""
from __future__ import annotations

from numba import njit


def leaf(fn):
    """A kernel that allocates nothing and returns no array (it reads and fills arrays it is
    given, and calls only other leaves): compiled without Numba's reference counting (NRT).

    Why: the NRT's atomic increments and decrements around the arrays a function is handed,
    or that it reads from the plant tuple across a branch, are calls that Numba's own pruning
    leaves in; in the right-hand side they cost more than the arithmetic of a short chain
    (n = 3: a third of the simulator's RK4 period; n = 20: a tenth). The arithmetic is the
    same instruction for instruction, so the numbers are the same bits.

    Numba's ``_nrt`` option is not in its documented API; the version is pinned
    (requirements.txt); a Numba without it refuses the option at the first compile (``make
    setup`` compiles every kernel), not silently.
    """
    return njit(cache=True, _nrt=False)(fn)
