"""The state vector of the n-chain (section 2.2): its layout, named parts and checks.

``x = (r, (phi, psi, chi), v, omega, theta_2..theta_n, dtheta_2/dt..dtheta_n/dt)``, length
``12 + 2 (n - 1)``: head position (inertial, m), 3-2-1 Euler angles of link 1 (rad), head
velocity and angular velocity of link 1 (body frame, m/s and rad/s), the shape angles (rad)
and their rates (rad/s); frames and signs in :mod:`.chain`. :class:`StateLayout` is the base
of :class:`~.chain.ChainModel`: what depends on the number of links only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ModelInputError
from .plant import joint_matrix, reduced_indices


@dataclass(frozen=True)
class StateFields:
    """The named parts of a state vector (views, not copies).

    Attributes
    ----------
    position : (3,) head position r, inertial frame, m.
    euler : (3,) (phi, psi, chi) of link 1, rad.
    velocity : (3,) head velocity v, body frame, m/s.
    omega : (3,) angular velocity of link 1, body frame, rad/s.
    theta, theta_dot : (n-1,) shape angles theta_2..theta_n (rad) and their rates (rad/s).
    """

    position: np.ndarray
    euler: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray


class StateLayout:
    """Layout of the state of an n-link chain: sizes, slices, joint names and checks.

    Parameters
    ----------
    n : int
        Number of links (already checked by the caller, :class:`~.chain.ChainModel`).
    """

    def __init__(self, n):
        self.n = n
        self.n_joints = n - 1
        self.state_size = 12 + 2 * (n - 1)
        self.joint_names = tuple(f"joint_{k}" for k in range(1, n))
        nj = n - 1
        self.slices = {
            "position": slice(0, 3), "euler": slice(3, 6), "velocity": slice(6, 9),
            "omega": slice(9, 12), "theta": slice(12, 12 + nj),
            "theta_dot": slice(12 + nj, 12 + 2 * nj),
        }
        # Joint angles q = L theta (theta_1 = 0): q_1 = theta_2, q_k = theta_{k+1} - theta_k.
        self.joint_matrix = joint_matrix(n)
        # Reduced state of the linearisation (eq. 5): position and chi dropped.
        self.reduced_indices = reduced_indices(n)

    @staticmethod
    def _check_time(t):
        try:
            value = float(t) if isinstance(t, (float, int)) or np.ndim(t) == 0 else math.nan
        except (TypeError, ValueError):
            value = math.nan
        if not math.isfinite(value):
            raise ModelInputError(f"time t must be a finite number (s), got {t!r}")
        return value

    def make_state(self, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                   velocity=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), theta=None,
                   theta_dot=None):
        """Assemble a state vector from its named parts.

        Parameters
        ----------
        position : (3,) array_like
            Head position r, inertial frame, m.
        euler : (3,) array_like
            (phi, psi, chi) of link 1, rad.
        velocity : (3,) array_like
            Head velocity v, body frame, m/s.
        omega : (3,) array_like
            Angular velocity of link 1, body frame, rad/s.
        theta, theta_dot : (n-1,) array_like, optional
            Shape angles theta_2..theta_n (rad) and their rates (rad/s); default zero.

        Returns
        -------
        ndarray, (state_size,)
            The state vector.

        Raises
        ------
        ModelInputError
            A part has the wrong number of elements or is not finite.
        """
        nj = self.n_joints
        parts = {
            "position": (position, 3), "euler": (euler, 3), "velocity": (velocity, 3),
            "omega": (omega, 3),
            "theta": (np.zeros(nj) if theta is None else theta, nj),
            "theta_dot": (np.zeros(nj) if theta_dot is None else theta_dot, nj),
        }
        x = np.empty(self.state_size)
        for name, (value, size) in parts.items():
            arr = np.asarray(value, dtype=float).ravel()
            if arr.size != size:
                raise ModelInputError(f"make_state: {name} must have {size} elements for "
                                      f"n_links={self.n}, got {arr.size}")
            if not np.all(np.isfinite(arr)):
                raise ModelInputError(f"make_state: {name} contains NaN or infinite values")
            x[self.slices[name]] = arr
        return x

    def unpack(self, x):
        """Named views of a state vector.

        Parameters
        ----------
        x : (state_size,) array_like
            A state (units in :class:`StateFields`).

        Returns
        -------
        StateFields
            position, euler, velocity, omega, theta, theta_dot.

        Raises
        ------
        ModelInputError
            ``x`` is not a finite state of this chain.
        """
        x = self.check_state(x)
        return StateFields(**{name: x[s] for name, s in self.slices.items()})

    def check_state(self, x, what="state"):
        """Validate a state vector (shape and finiteness).

        Parameters
        ----------
        x : array_like
            The state to check.
        what : str
            Its name in the error message.

        Returns
        -------
        ndarray, (state_size,)
            ``x`` as a float array.

        Raises
        ------
        ModelInputError
            ``x`` is not numeric, has the wrong shape or is not finite.
        """
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise ModelInputError(f"{what} must be a numeric vector") from None
        if x.shape != (self.state_size,):
            raise ModelInputError(f"{what} must have {self.state_size} elements for "
                                  f"n_links={self.n} (12 + 2*(n-1)), got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            bad = [name for name, s in self.slices.items() if not np.all(np.isfinite(x[s]))]
            raise ModelInputError(f"{what} contains NaN or infinite values (in {', '.join(bad)})")
        return x

    def check_torque(self, tau):
        """Validate a joint-torque vector.

        Parameters
        ----------
        tau : (n-1,) array_like or None
            Joint torques, N m (None: zero).

        Returns
        -------
        ndarray, (n-1,)
            The torques as a float array, N m.

        Raises
        ------
        ModelInputError
            ``tau`` is not numeric, has the wrong length or is not finite.
        """
        if tau is None:
            return np.zeros(self.n_joints)
        try:
            tau = np.asarray(tau, dtype=float)
        except (TypeError, ValueError):
            raise ModelInputError("joint torque must be a numeric vector") from None
        if tau.ndim == 0 or tau.shape != (self.n_joints,):
            raise ModelInputError(f"joint torque must have n_links-1 = {self.n_joints} "
                                  f"elements, got shape {tau.shape}")
        if not np.all(np.isfinite(tau)):
            raise ModelInputError("joint torque contains NaN or infinite values")
        return tau

    def _check_shape_vector(self, value, name):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ModelInputError(f"{name} must be a numeric vector") from None
        if arr.shape != (self.n_joints,):
            raise ModelInputError(f"{name} must have n_links-1 = {self.n_joints} elements, "
                                  f"got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ModelInputError(f"{name} contains NaN or infinite values")
        return arr

    def joint_positions(self, theta):
        """Joint angles q_k = theta_{k+1} - theta_k from shape angles.

        Parameters
        ----------
        theta : (n-1,) array_like
            Shape angles theta_2..theta_n, rad.

        Returns
        -------
        ndarray, (n-1,)
            Joint angles q_1..q_{n-1}, rad.
        """
        return self.joint_matrix @ np.asarray(theta, dtype=float)

    def shape_from_joint_positions(self, q):
        """Shape angles from joint angles (the inverse of :meth:`joint_positions`).

        Parameters
        ----------
        q : (n-1,) array_like
            Joint angles, rad.

        Returns
        -------
        ndarray, (n-1,)
            Shape angles theta_2..theta_n, rad.
        """
        return np.cumsum(np.asarray(q, dtype=float))


def output_layout(n_links):
    """Slices of the vector the compiled telemetry (kernels.telemetry.outputs) fills, in the
    order of the ChainState fields (here, without Numba: the message codecs read it too)."""
    n, nj = n_links, n_links - 1
    sizes = (("head_position", 3), ("orientation", 4), ("euler", 3), ("roll_pitch_yaw", 3),
             ("head_velocity", 3), ("angular_velocity", 3), ("com_velocity", 3),
             ("shape_angle", nj), ("shape_rate", nj), ("joint_position", nj),
             ("joint_velocity", nj), ("joint_effort", nj), ("link_points", 3 * (n + 1)),
             ("angle_of_attack", n), ("sweep", n), ("aero_force", 3 * n))
    out, at = {}, 0
    for name, size in sizes:
        out[name] = slice(at, at + size)
        at += size
    return out
