"""The cases of the gust study (:mod:`.gust`): each controller's model, law and start, the
wind of one cell, and the evaluation of a chunk of cells (what the runner's workers call).

A cell is (gust direction, full 1-cosine length, m, peak speed, m/s) of one controller; its
outcome is (diverged, divergence time s, peak |phi| deg, peak |psi| deg) over the horizon.
The n = 3 torque laws and the kinematic gait fly in the compiled batch
(:func:`~snake_glider_sim.model.batch.simulate_batch`, one wind per trajectory), the heading
controllers at the control rate (:func:`zoh_run`).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..model import (ChainModel, ModelInputError, TravellingWaveGait, initial_state,
                     lqr_controller, torque_undulation_controller)
from ..model.batch import simulate_batch
from ..model.heading import com_velocity, heading
from ..model.heading_controller import HeadingController
from ..model.limits import DIVERGENCE_ANGLE_DEG
from ..model.lqr import default_weights
from ..model.simulate import passive_initial_state, rk4_period
from ..model.wind import Gust, Wind

#: Controllers of the study: name -> (link number, how it is flown).
CONTROLLERS = {"lqr": 3, "torque_undulation": 3, "heading_hold": 3, "heading_hold_yaw": 3,
               "kinematic": 20}
#: Heading law of each heading controller.
HEADING_LAWS = {"heading_hold": "undulation", "heading_hold_yaw": "yaw_feedback"}
#: Gust directions.
DIRECTIONS = ("lateral_left", "lateral_right", "up", "down")
#: Control rate of the heading controllers, s, and RK4 steps per control period.
CONTROL_DT_S, N_SUB = 0.01, 10


@lru_cache(maxsize=16)
def setup(controller, amplitude=0.5, frequency_hz=1.4, gait_frequency_hz=1.6,
          velocity_deviation=0.02, max_effort=0.0005, lqr_max_torque=0.0005):
    """(model, law, x0, directions) of one controller: ``law`` the LQRController,
    TravellingWaveGait or HeadingController; ``directions`` a dict name -> unit 3-vector
    (inertial) from the initial horizontal CoM velocity."""
    if controller not in CONTROLLERS:
        raise ModelInputError(f"unknown controller {controller!r}; known: {tuple(CONTROLLERS)}")
    model = ChainModel(CONTROLLERS[controller])
    if controller == "kinematic":
        law = TravellingWaveGait(model.n, gait_frequency_hz)
        x0 = passive_initial_state(model, law)
    else:
        Q, R = default_weights(model, max_torque=lqr_max_torque)
        if controller == "lqr":
            law = lqr_controller(model, Q=Q, R=R)
        elif controller == "torque_undulation":
            law = torque_undulation_controller(model, amplitude=amplitude,
                                               frequency_hz=frequency_hz, Q=Q, R=R,
                                               max_effort=max_effort)
        else:
            law = HeadingController(model, law=HEADING_LAWS[controller],
                                    lqr_max_torque=lqr_max_torque, max_effort=max_effort)
        x0 = initial_state(model, law.fixed_point, 0.0, 0.0, velocity_deviation)
        if controller in HEADING_LAWS:
            law.set_goal(float(heading(model, x0)))     # heading hold: the initial heading
    v = com_velocity(model, x0)
    horizontal = np.array([v[0], v[1], 0.0]) / math.hypot(v[0], v[1])
    left = np.cross([0.0, 0.0, 1.0], horizontal)
    dirs = {"lateral_left": left, "lateral_right": -left, "up": np.array([0.0, 0.0, 1.0]),
            "down": np.array([0.0, 0.0, -1.0])}
    return model, law, x0, dirs


def _setup_of(task):
    return setup(task["controller"], float(task["amplitude"]), float(task["frequency_hz"]),
                 float(task["gait_frequency_hz"]), float(task["velocity_deviation"]),
                 float(task["max_effort"]), float(task["lqr_max_torque"]))


def gust_wind(task, direction_vector, length_m, peak_m_s):
    """The Wind of one cell: a single 1-cosine gust (still air for a zero peak)."""
    if peak_m_s == 0.0:
        return Wind.still()
    return Wind(gusts=[Gust(float(task["gust_start_s"]), float(peak_m_s), float(length_m),
                            direction_vector, float(task["encounter_speed_m_s"]))])


def zoh_run(plant, controller, x0, t_final, feedback="air", control_dt=CONTROL_DT_S,
            n_sub=N_SUB, divergence_deg=DIVERGENCE_ANGLE_DEG):
    """Fly a stateful ``controller(t, x) -> tau`` at the control rate in ``plant.wind``:
    torque held over each period of ``control_dt`` s, ``n_sub`` RK4 steps per period
    (``rk4_period`` from the period's start time, so the wind is the wind of that time).
    The controller sees the air-relative state (``feedback="air"``) or the inertial one.
    Returns (diverged, divergence_time_s or NaN, peak |phi| deg, peak |psi| deg), |phi|, |psi|
    checked at the control rate. (Written when the library's loop of this kind, now
    :func:`~snake_glider_sim.model.zoh.simulate_zoh`, still integrated every period as if it
    began at t = 0, so that a gust starting later was never felt.)"""
    if hasattr(controller, "reset"):
        controller.reset()
    x = np.array(x0, dtype=float)
    limit = math.radians(divergence_deg)
    peak = np.abs(x[3:5]).copy()
    dt = control_dt / n_sub
    steps = int(round(t_final / control_dt))
    windy = not plant.wind.is_still and feedback == "air"
    for k in range(steps):
        t = k * control_dt
        seen = plant.air_relative_state(t, x) if windy else x
        tau = np.asarray(controller(t, seen), dtype=float)
        x, done = rk4_period(plant, x, dt, n_sub, tau=tau, t0=t)
        peak = np.maximum(peak, np.abs(x[3:5]))
        if done < n_sub or max(abs(x[3]), abs(x[4])) >= limit:
            return True, (k + 1) * control_dt, *np.degrees(np.minimum(peak, limit))
    return False, float("nan"), *np.degrees(peak)


def evaluate_gust(task):
    """Outcomes (k, 4: diverged, divergence_time_s, peak_phi_deg, peak_psi_deg) of a chunk
    of cells ``[direction index, length_m, peak_m_s]`` of one controller."""
    model, law, x0, dirs = _setup_of(task)
    cells = [(DIRECTIONS[int(c[0])], float(c[1]), float(c[2])) for c in task["cells"]]
    winds = [gust_wind(task, dirs[d], L, p) for d, L, p in cells]
    t_final = float(task["t_final"])
    if task["controller"] in HEADING_LAWS:
        plant = ChainModel(model.n)       # the controller's own model stays in still air
        out = []
        for w in winds:
            plant.wind = w
            out.append(zoh_run(plant, law, x0, t_final, task["feedback"]))
        return np.array(out, dtype=float)
    X0 = np.repeat(x0[None, :], len(cells), axis=0)
    if task["controller"] == "kinematic":
        r = simulate_batch(model, X0, t_final, gait=law, winds=winds)
    else:
        r = simulate_batch(model, X0, t_final, law, winds=winds, feedback=task["feedback"])
    return np.column_stack([r.diverged.astype(float), r.divergence_time,
                            np.degrees(r.peak_phi), np.degrees(r.peak_psi)])
