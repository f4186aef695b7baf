"""The paper's rule for choosing the fixed point (section 2.5): among the equal-angle family
members whose LQR closed loop is asymptotically stable, the one whose dominant pole is
farthest from the origin."""
from __future__ import annotations

import numpy as np

from .blas import one_blas_thread
from .errors import ModelInputError
from .fixed_point import dominant_pole, family_member, non_folding_patterns
from .lqr import lqr_controller

#: A closed loop whose dominant pole has a real part above this (1/s) is not counted as
#: asymptotically stable (the family direction leaves a numerically zero pole when the LQR
#: cannot move it, e.g. for a straight chain).
NEUTRAL_POLE_TOL = 1e-3


#: Default selection grid: the half of the family whose velocity has a backward component
#: along link 1 (v_x < 0). On the other half (v_x > 0) the rule's pick for n = 3,
#: (45 deg, 'Ba'), has an LQR basin that misses the paper's figure-3 start (it settles at
#: phi = -27 deg); see docs/model.md, "Fixed point".
SELECTION_SWEEPS_DEG = np.arange(-85.0, -4.0, 5.0)


@one_blas_thread
def select_fixed_point(model, sweeps_deg=SELECTION_SWEEPS_DEG, patterns=None,
                       rule="closed_loop", Q=None, R=None):
    """Apply the paper's rule over a grid of equal-angle family members.

    Among the members whose LQR closed loop is asymptotically stable, pick the one whose
    dominant pole is farthest from the origin (section 2.5). ``rule='closed_loop'`` (default)
    uses the poles of A - B K, i.e. the member with the fastest slowest mode;
    ``rule='open_loop'`` uses the unstable pole of A (the most unstable member).

    Parameters
    ----------
    model : ChainModel
        n_links >= 3.
    sweeps_deg : array_like
        Sweeps of the members, deg (default :data:`SELECTION_SWEEPS_DEG`).
    patterns : list of str, optional
        Patterns tried (default: every non-folding one).
    rule : {"closed_loop", "open_loop"}
    Q, R : array_like, optional
        LQR weights (as :func:`lqr_controller`).

    Returns
    -------
    best : FixedPoint
        The chosen member, its poles filled in.
    table : list of tuple
        Rows ``(sweep_deg, pattern, open-loop dominant pole, closed-loop dominant pole)``,
        poles in 1/s.

    Raises
    ------
    ModelInputError
        A bad rule, pattern or weight, or no stabilisable member on the grid.
    """
    if rule not in ("closed_loop", "open_loop"):
        raise ModelInputError(f"rule must be 'closed_loop' or 'open_loop', got {rule!r}")
    patterns = non_folding_patterns(model.n) if patterns is None else patterns
    best, best_score, table = None, -np.inf, []
    for sweep in sweeps_deg:
        for pattern in patterns:
            fp = family_member(model, float(sweep), pattern)
            try:
                ctrl = lqr_controller(model, fp, Q=Q, R=R)
            except (np.linalg.LinAlgError, ValueError, ArithmeticError):
                continue  # not stabilisable (e.g. a straight chain)
            ol = np.linalg.eigvals(ctrl.A)
            cl = ctrl.closed_loop_poles
            d_ol, d_cl = dominant_pole(ol), dominant_pole(cl)
            table.append((float(sweep), pattern, d_ol, d_cl))
            if d_cl.real >= -NEUTRAL_POLE_TOL:
                continue  # LQR leaves a neutral mode
            score = abs(d_cl) if rule == "closed_loop" else abs(d_ol)
            if score > best_score:
                fp.open_loop_poles, fp.closed_loop_poles = ol, cl
                best, best_score = fp, score
    if best is None:
        raise ModelInputError("no family member on the grid has a stabilisable fixed point")
    return best, table
