"""Cells of the paper's sweeps: one simulated initial condition and input each.

A torque-undulation cell is ``(phi_i_deg, psi_i_deg, amplitude, frequency_hz)``: the chain
starts at the fixed point with phi = phi_i, psi = psi_i and 2 % more velocity (figure 3's
initial condition) and is flown by LQR plus torque undulation of that normalised amplitude
and frequency (equations 5 and 6) for 15 s. A kinematic-undulation cell is a link number and
a gait frequency (figure 8A). The outcome follows the paper: diverged if |phi| or |psi|
reaches 80 deg within 15 s.

Cells are evaluated in batches with the compiled integrator
(:func:`snake_glider_sim.model.batch.simulate_batch`), which spreads a batch over the
local cores.
"""
from __future__ import annotations

import numpy as np

from ..model import ChainModel, ModelInputError, TravellingWaveGait, initial_state
from ..model.batch import simulate_batch
from ..model.limits import DEFAULT_HORIZON_S
from ..model.simulate import passive_initial_state

#: Columns of a torque-undulation cell.
TORQUE_CELL = ("phi_i_deg", "psi_i_deg", "amplitude", "frequency_hz")
#: Columns of an outcome (both kinds of cell).
OUTCOME = ("diverged", "divergence_time_s", "peak_phi_deg", "peak_psi_deg", "nfev")


def grid_cells(phi_i_deg, psi_i_deg, amplitudes, frequencies_hz):
    """All combinations, phi_i slowest, frequency fastest, as a (k, 4) array."""
    axes = [np.atleast_1d(np.asarray(a, dtype=float)) for a in
            (phi_i_deg, psi_i_deg, amplitudes, frequencies_hz)]
    for name, a in zip(TORQUE_CELL, axes):
        if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
            raise ModelInputError(f"{name}: need a non-empty list of finite numbers")
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def _outcome(r):
    return np.column_stack([r.diverged.astype(float), r.divergence_time,
                            np.degrees(r.peak_phi), np.degrees(r.peak_psi),
                            r.nfev.astype(float)])


def torque_undulation_outcomes(model, controller, cells, t_final=DEFAULT_HORIZON_S,
                               velocity_deviation=0.02):
    """Outcomes (k, 5: OUTCOME) of torque-undulation cells (k, 4: TORQUE_CELL).

    ``controller`` is the LQRController whose gain and fixed point all cells share; each
    cell sets its own amplitude and frequency.
    """
    cells = np.asarray(cells, dtype=float)
    if cells.ndim != 2 or cells.shape[1] != 4:
        raise ModelInputError(f"cells must have shape (k, 4) {TORQUE_CELL}, got {cells.shape}")
    fp = controller.fixed_point
    X0 = np.array([initial_state(model, fp, c[0], c[1], velocity_deviation) for c in cells])
    r = simulate_batch(model, X0, t_final, controller, amplitude=cells[:, 2],
                       frequency_hz=cells[:, 3])
    return _outcome(r)


def kinematic_undulation_outcomes(n_links, frequencies_hz, t_final=DEFAULT_HORIZON_S,
                                  forward_speed=8.0, sinking_speed=3.0,
                                  forward="principal_axis", link1_in_wave=False, params=None):
    """Outcomes (k, 5: OUTCOME) of kinematic undulation alone (equation 7, figure 8A) for one
    link number and each frequency, from figure 8D's upright start."""
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    model = ChainModel(int(n_links), params)
    gaits = [TravellingWaveGait(model.n, fi, link1_in_wave=link1_in_wave) for fi in f]
    X0 = np.array([passive_initial_state(model, g, forward_speed, sinking_speed, forward)
                   for g in gaits])
    # One gait for the wave's shape; each trajectory runs at its own frequency.
    r = simulate_batch(model, X0, t_final, gait=gaits[0], frequency_hz=f)
    return _outcome(r)
