"""The n-chain glider model of Jafari, Tahmasian, Ross and Socha (2017), as a library.

Python, NumPy, SciPy and Numba (the compiled fast path, :mod:`.kernels`): no ROS import anywhere
in this package. Frames and sign conventions are documented once, in
:mod:`snake_glider_sim.model.chain`.

Main entry points
-----------------
ChainModel(n_links, params=None, aerodynamics=True, backend="fast", wind=None)
    The plant: ``make_state``, ``unpack``, ``derivatives(t, x, tau)``,
    ``derivatives_prescribed``, ``link_points``, ``telemetry``, ``fixed_point``.
Wind(steady_m_s=(0, 0, 0), gusts=()), Gust(start_s, peak_m_s, length_m, direction, ...)
    The air the chain flies in (inertial, m/s): steady wind plus 1-cosine gusts.
lqr_controller(model, fixed_point, Q=None, R=None), torque_undulation_controller(...)
    Equations (5) and (6).
TravellingWaveGait(n_links, frequency_hz, ...)
    Equation (7).
simulate(model, x0, t_final, controller=None, gait=None)
    Dormand-Prince with the paper's divergence event.
simulate_batch(model, X0, t_final, controller=None, gait=None, amplitude=..., frequency_hz=...,
               winds=...)
    Many trajectories at once, compiled, on all cores, each stopping at its own divergence
    (each in its own wind with ``winds``).
"""
from .airfoil import CoefficientTable
from .batch import BatchResult, simulate_batch
from .chain import ChainModel
from .errors import ModelInputError
from .fixed_point import (DEFAULT_FAMILY_MEMBER, FixedPoint, family_member, find_fixed_points,
                          glide_angle_of_attack)
from .frames import velocity_aligned_angles
from .gait import TravellingWaveGait
from .limits import DIVERGENCE_ANGLE_DEG
from .linearization import linearize, state_space
from .lqr import (LQRController, control_effort, default_weights, lqr_controller,
                  torque_undulation_controller, undulation_alpha)
from .parameters import Parameters
from .selection import select_fixed_point
from .simulate import Trajectory, initial_state, simulate
from .state import StateFields
from .telemetry import Telemetry
from .wind import Gust, Wind

__all__ = [
    "BatchResult", "ChainModel", "CoefficientTable", "DEFAULT_FAMILY_MEMBER",
    "DIVERGENCE_ANGLE_DEG", "FixedPoint", "Gust", "LQRController", "ModelInputError", "Parameters",
    "StateFields", "Telemetry", "Trajectory", "TravellingWaveGait", "control_effort",
    "default_weights", "family_member", "find_fixed_points", "glide_angle_of_attack",
    "initial_state", "linearize", "lqr_controller", "select_fixed_point", "simulate",
    "state_space",
    "simulate_batch", "torque_undulation_controller", "undulation_alpha",
    "velocity_aligned_angles", "Wind",
]
