"""Prescribed shapes (kinematic undulation, section 2.4).

A gait is any callable ``gait(t) -> (theta, theta_dot, theta_ddot)`` giving the shape angles
theta_2..theta_n (relative to link 1, rad) and their first two time derivatives.
"""
from __future__ import annotations

import numpy as np

from .errors import ModelInputError, check_number
from .plant import MAX_LINKS

#: Largest undulation frequency of a gait, Hz (the paper's are 0..2.5 Hz; above this the
#: accelerations A (2 pi f)^2 and the step sizes they need are beyond any glide).
MAX_FREQUENCY_HZ = 100.0
#: Largest wave amplitude A, rad (the paper's pi/2; beyond pi the shape angles wrap around).
MAX_AMPLITUDE_RAD = float(np.pi)


class TravellingWaveGait:
    """The paper's travelling wave, equation (7), one wavelength over the body:

        theta_j(t) = A cos(2 pi j / n - Omega_u t),  j = 2..n,  A = pi/2,  Omega_u = 2 pi f.

    Equation (7) gives theta_j relative to link 1, so link 1 itself is the reference and does
    not take part in the wave (``link1_in_wave=False``, the literal reading). With
    ``link1_in_wave=True`` every link j = 1..n follows the wave ``w_j`` in a frame that is not
    fixed to link 1, and the shape angles are ``theta_j = w_j - w_1`` (link 1 undulates too).

    Parameters
    ----------
    n_links : int
        2..plant.MAX_LINKS (1000).
    frequency_hz : float
        Undulation frequency f (Omega_u = 2 pi f), Hz, 0..MAX_FREQUENCY_HZ (100).
    amplitude_rad : float
        A, rad (pi/2 in the paper), 0..MAX_AMPLITUDE_RAD (pi).
    link1_in_wave : bool
        Link 1 takes part in the wave (see above); default False, the literal reading.

    Raises
    ------
    ModelInputError
        ``n_links``, ``frequency_hz`` or ``amplitude_rad`` out of range, or
        ``link1_in_wave`` not a bool.
    """

    def __init__(self, n_links, frequency_hz=1.6, amplitude_rad=np.pi / 2,
                 link1_in_wave=False):
        if isinstance(n_links, bool) or not isinstance(n_links, (int, np.integer)) \
                or n_links < 2:
            raise ModelInputError(f"n_links must be an integer >= 2, got {n_links!r}"[:160])
        if n_links > MAX_LINKS:
            raise ModelInputError(f"n_links must be in 2..{MAX_LINKS}, got {n_links!r}"[:160])
        for name, value, hi, unit in (("frequency_hz", frequency_hz, MAX_FREQUENCY_HZ, "Hz"),
                                      ("amplitude_rad", amplitude_rad, MAX_AMPLITUDE_RAD,
                                       "rad")):
            check_number(value, name, 0.0, hi, unit)
        if not isinstance(link1_in_wave, (bool, np.bool_)):
            raise ModelInputError(f"link1_in_wave must be true or false, got "
                                  f"{type(link1_in_wave).__name__}")
        self.n_links = int(n_links)
        self.frequency_hz = float(frequency_hz)
        self.amplitude_rad = float(amplitude_rad)
        self.link1_in_wave = bool(link1_in_wave)
        self._phase = 2.0 * np.pi * np.arange(1, self.n_links + 1) / self.n_links

    def compiled_form(self, base, frequency_hz):
        """This gait inside the compiled integrator (the law's own compiled form).

        Parameters
        ----------
        base : kernels.Control
            The compiled integrator's law in mode 1 (prescribed shape), as
            :func:`~snake_glider_sim.model.batch.compiled_control` builds it.
        frequency_hz : (B,) ndarray
            Undulation frequency of each trajectory, Hz.

        Returns
        -------
        kernels.Control
            ``base`` with the wave of equation (7).
        """
        return base._replace(omega=2.0 * np.pi * frequency_hz, wave_A=float(self.amplitude_rad),
                             wave_phase=np.ascontiguousarray(self._phase, dtype=float),
                             wave_link1=bool(self.link1_in_wave))

    def __call__(self, t):
        """The prescribed shape at a time, equations (7) and (9).

        Parameters
        ----------
        t : float
            Time, s.

        Returns
        -------
        theta, theta_dot, theta_ddot : (n-1,) ndarray
            Shape angles theta_2..theta_n (rad) and their first two time derivatives
            (rad/s, rad/s^2).
        """
        return self._wave(self._phase - 2.0 * np.pi * self.frequency_hz * t)

    def at_times(self, times_s):
        """The prescribed shape at several times: :meth:`__call__` at each (the same numbers,
        element by element), one row per time.

        Parameters
        ----------
        times_s : (K,) array_like
            Times, s.

        Returns
        -------
        theta, theta_dot, theta_ddot : (K, n-1) ndarray
            Row k: the shape angles (rad) and their derivatives (rad/s, rad/s^2) at times_s[k].

        Raises
        ------
        ModelInputError
            ``times_s`` is not a one-dimensional sequence of numbers.
        """
        try:
            t = np.asarray(times_s, dtype=float)
        except (TypeError, ValueError):
            raise ModelInputError("times_s must be a sequence of numbers (s)") from None
        if t.ndim != 1:
            raise ModelInputError(f"times_s must be one-dimensional, got shape {t.shape}")
        return self._wave(self._phase - 2.0 * np.pi * self.frequency_hz * t[:, None])

    def _wave(self, arg):
        """Equation (7) at the phases ``arg`` = phase_j - Omega t (..., n) of the links."""
        A, w = self.amplitude_rad, 2.0 * np.pi * self.frequency_hz
        pos, vel, acc = A * np.cos(arg), A * w * np.sin(arg), -A * w * w * np.cos(arg)
        if self.link1_in_wave:
            return (pos[..., 1:] - pos[..., :1], vel[..., 1:] - vel[..., :1],
                    acc[..., 1:] - acc[..., :1])
        return pos[..., 1:], vel[..., 1:], acc[..., 1:]  # eq. (9): theta_ddot = -Omega_u^2 theta
