"""The wind field the glider flies in: a steady wind plus 1-cosine discrete gusts.

Pure NumPy, no ROS. Frame: the inertial frame of :mod:`snake_glider_sim.model.chain` (Z up);
every velocity here is inertial, m/s. The field is uniform in space (the whole chain is in the
same air motion) and varies only in time, so the plant becomes time-dependent only through
the wind: the aerodynamics of every strip use the strip velocity relative to the air,
``U - C w(t)`` (body components, ``C`` the direction-cosine matrix of link 1).

A wind is given to :class:`~snake_glider_sim.model.chain.ChainModel` (``wind=``) or per
trajectory to :func:`~snake_glider_sim.model.batch.simulate_batch` (``winds=``); the
compiled kernels take the flat encoding :meth:`Wind.to_array`.

Not here (yet): continuous (Dryden-type) turbulence.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import ModelInputError

#: Largest wind or gust speed accepted, m/s (anything above is a unit mistake, not weather:
#: the strongest measured gusts are about 110 m/s, far outside what a gliding snake meets).
MAX_SPEED_M_S = 100.0
#: Longest gust accepted, m.
MAX_GUST_LENGTH_M = 1.0e4
#: Shortest gust duration accepted, s (an adaptive integrator would step over a shorter one).
MIN_GUST_DURATION_S = 1.0e-3
#: Latest gust start accepted (magnitude), s.
MAX_START_S = 1.0e7
#: Default encounter speed of a gust, m/s: about the glide speed of the fixed points
#: (8 to 10 m/s for the paper's chains), which turns the gust length into its duration.
DEFAULT_ENCOUNTER_SPEED_M_S = 9.0
#: Floats per gust in :meth:`Wind.to_array`: start_s, duration_s, peak_m_s, direction (3),
#: length_m, encounter_speed_m_s.
GUST_FIELDS = 8


def _finite_number(value, name):
    if isinstance(value, bool):
        raise ModelInputError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelInputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ModelInputError(f"{name} must be finite, got {v}")
    return v


def _vector3(value, name):
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelInputError(f"{name} must be a numeric 3-vector, got {value!r}") from None
    if arr.shape != (3,):
        raise ModelInputError(f"{name} must have 3 components (x, y, z), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelInputError(f"{name} contains NaN or infinite values: {arr}")
    return arr


class Gust:
    """A 1-cosine discrete gust (the discrete gust of aircraft practice, e.g. CS-25.341):

        w(t) = d * peak/2 * (1 - cos(2 pi (t - start) / T)),   start <= t <= start + T,

    and zero outside, with ``T = length_m / encounter_speed_m_s``. The gust is uniform in
    space (the chain is small against any gust length of interest) and meets the glider in
    time: the spatial profile is turned into a time profile at the encounter speed.

    Parameters
    ----------
    start_s : float
        Time the gust begins, s (the integrator's time: simulate starts at 0).
    peak_m_s : float
        Peak gust speed, m/s, 0 to :data:`MAX_SPEED_M_S` (the direction gives the sense).
    length_m : float
        The **full** gust length, m: the distance over which the speed rises from zero to the
        peak and back (``2 H`` in the CS-25 notation, H the gust gradient distance).
    direction : 3-vector, inertial
        Direction of the gust velocity (inertial frame, Z up); normalised here. Default
        (0, 1, 0): lateral, along +Y. A vertical up-gust is (0, 0, 1).
    encounter_speed_m_s : float
        Speed at which the glider flies through the gust, m/s (default
        :data:`DEFAULT_ENCOUNTER_SPEED_M_S`, about the glide speed).

    Attributes
    ----------
    start_s, peak_m_s, length_m, encounter_speed_m_s : float
        The arguments, checked (s, m/s, m, m/s).
    direction : (3,) ndarray
        Unit vector (read-only), inertial.
    duration_s : float
        T, s.

    Raises
    ------
    ModelInputError
        An argument is not a finite number, out of its range, a zero direction, or a gust
        shorter than :data:`MIN_GUST_DURATION_S`.
    """

    def __init__(self, start_s, peak_m_s, length_m, direction=(0.0, 1.0, 0.0),
                 encounter_speed_m_s=DEFAULT_ENCOUNTER_SPEED_M_S):
        start = _finite_number(start_s, "gust start_s")
        if abs(start) > MAX_START_S:
            raise ModelInputError(f"gust start_s must be within +-{MAX_START_S:g} s, "
                                  f"got {start}")
        peak = _finite_number(peak_m_s, "gust peak_m_s")
        if not 0.0 <= peak <= MAX_SPEED_M_S:
            raise ModelInputError(f"gust peak_m_s must be between 0 and {MAX_SPEED_M_S:g} m/s "
                                  f"(the direction gives the sense), got {peak}")
        length = _finite_number(length_m, "gust length_m")
        if not 0.0 < length <= MAX_GUST_LENGTH_M:
            raise ModelInputError(f"gust length_m must be > 0 and <= {MAX_GUST_LENGTH_M:g} m, "
                                  f"got {length}")
        speed = _finite_number(encounter_speed_m_s, "gust encounter_speed_m_s")
        if not 0.0 < speed <= MAX_SPEED_M_S:
            raise ModelInputError(f"gust encounter_speed_m_s must be > 0 and <= "
                                  f"{MAX_SPEED_M_S:g} m/s, got {speed}")
        d = _vector3(direction, "gust direction")
        big = np.max(np.abs(d))
        if big == 0.0:
            raise ModelInputError("gust direction must be a non-zero vector, got (0, 0, 0)")
        d = d / big               # (scaled first: no overflow or underflow in the norm)
        d = d / np.linalg.norm(d)
        duration = length / speed
        if duration < MIN_GUST_DURATION_S:
            raise ModelInputError(f"gust duration length_m / encounter_speed_m_s = "
                                  f"{duration:.3g} s is shorter than {MIN_GUST_DURATION_S:g} s "
                                  "(the integrators would step over it)")
        self.start_s = start
        self.peak_m_s = peak
        self.length_m = length
        self.encounter_speed_m_s = speed
        self.direction = d
        self.direction.setflags(write=False)
        self.duration_s = duration

    @property
    def end_s(self):
        """Time the gust ends, s."""
        return self.start_s + self.duration_s

    def speed(self, t):
        """Gust speed along ``direction``.

        Parameters
        ----------
        t : float or array_like
            Time(s), s.

        Returns
        -------
        ndarray
            Speed, m/s, the shape of ``t`` (zero outside the gust).
        """
        t = np.asarray(t, dtype=float)
        s = (t - self.start_s) / self.duration_s
        inside = (s >= 0.0) & (s <= 1.0)
        w = 0.5 * self.peak_m_s * (1.0 - np.cos(2.0 * np.pi * s))
        return np.where(inside, w, 0.0)

    def velocity(self, t):
        """Gust velocity, inertial frame.

        Parameters
        ----------
        t : float or array_like
            Time(s), s.

        Returns
        -------
        ndarray
            m/s: (3,) for a scalar ``t``, (k, 3) for k times.
        """
        return np.multiply.outer(self.speed(t), self.direction)

    def _row(self):
        return np.array([self.start_s, self.duration_s, self.peak_m_s, *self.direction,
                         self.length_m, self.encounter_speed_m_s])

    def __repr__(self):
        d = ", ".join(f"{v:.6g}" for v in self.direction)
        return (f"Gust(start_s={self.start_s:g}, peak_m_s={self.peak_m_s:g}, "
                f"length_m={self.length_m:g}, direction=({d}), "
                f"encounter_speed_m_s={self.encounter_speed_m_s:g})")


class Wind:
    """Wind in the inertial frame: a steady part plus any number of 1-cosine gusts.

    Parameters
    ----------
    steady_m_s : 3-vector, inertial, m/s
        The steady wind (velocity of the air mass), default still air. Its magnitude must not
        exceed :data:`MAX_SPEED_M_S`.
    gusts : sequence of :class:`Gust`
        Added to the steady wind (they may overlap).

    A Wind is immutable; :meth:`with_gust` returns a new one with a gust added (what a
    simulator does to start a gust during a run). ``None`` wherever a wind is accepted means
    :meth:`still`.

    Raises
    ------
    ModelInputError
        ``steady_m_s`` is not a finite 3-vector within :data:`MAX_SPEED_M_S`, or ``gusts``
        not a sequence of Gust.
    """

    def __init__(self, steady_m_s=(0.0, 0.0, 0.0), gusts=()):
        steady = _vector3(steady_m_s, "wind steady_m_s")
        if np.abs(steady).max() > MAX_SPEED_M_S or np.linalg.norm(steady) > MAX_SPEED_M_S:
            raise ModelInputError(f"wind steady_m_s must not exceed {MAX_SPEED_M_S:g} m/s in "
                                  f"magnitude, got {steady}")
        if isinstance(gusts, Gust):
            gusts = (gusts,)
        try:
            gusts = tuple(gusts)
        except TypeError:
            raise ModelInputError(f"wind gusts must be a sequence of Gust, got "
                                  f"{type(gusts).__name__}") from None
        for k, g in enumerate(gusts):
            if not isinstance(g, Gust):
                raise ModelInputError(f"wind gusts[{k}] must be a Gust, got {type(g).__name__}")
        self.steady_m_s = steady + 0.0  # (-0.0 -> 0.0)
        self.steady_m_s.setflags(write=False)
        self.gusts = gusts
        rows = [self.steady_m_s] + [g._row() for g in gusts]
        self._array = np.ascontiguousarray(np.concatenate(rows), dtype=np.float64)
        # (computed once: the right-hand side asks on every call)
        self._is_steady = all(g.peak_m_s == 0.0 for g in gusts)
        self._is_still = self._is_steady and not np.any(self.steady_m_s)

    @classmethod
    def still(cls):
        """Still air.

        Returns
        -------
        Wind
            Zero steady wind, no gust.
        """
        return cls()

    @staticmethod
    def coerce(wind, name="wind"):
        """A wind argument as a Wind.

        Parameters
        ----------
        wind : Wind or None
            None means still air.
        name : str
            The argument's name in the error message.

        Returns
        -------
        Wind

        Raises
        ------
        ModelInputError
            ``wind`` is neither a Wind nor None.
        """
        if wind is None:
            return Wind.still()
        if not isinstance(wind, Wind):
            raise ModelInputError(f"{name} must be a Wind or None, got {type(wind).__name__}")
        return wind

    @property
    def is_still(self):
        """True when no air moves at any time (zero steady wind, no gust of non-zero peak)."""
        return self._is_still

    @property
    def is_steady(self):
        """True when the wind does not change in time (no gust of non-zero peak)."""
        return self._is_steady

    def velocity(self, t):
        """Wind velocity, inertial frame: the steady wind plus the gusts.

        Parameters
        ----------
        t : float or array_like
            Time(s), s.

        Returns
        -------
        ndarray
            m/s: (3,) for a scalar ``t``, (k, 3) for an array of k times.
        """
        t = np.asarray(t, dtype=float)
        w = np.broadcast_to(self.steady_m_s, t.shape + (3,)).copy()
        for g in self.gusts:
            w += g.velocity(t)
        return w

    def with_gust(self, gust):
        """A new Wind with a gust added.

        Parameters
        ----------
        gust : Gust
            The gust to add.

        Returns
        -------
        Wind

        Raises
        ------
        ModelInputError
            ``gust`` is not a Gust.
        """
        if not isinstance(gust, Gust):
            raise ModelInputError(f"gust must be a Gust, got {type(gust).__name__}")
        return Wind(self.steady_m_s, self.gusts + (gust,))

    def to_array(self):
        """The flat float64 encoding the compiled kernels take: the steady wind (3 floats)
        then :data:`GUST_FIELDS` = 8 floats per gust (start_s, duration_s, peak_m_s,
        direction x, y, z, length_m, encounter_speed_m_s). Rows of zeros appended after the
        last gust are inert (zero peak): that is how a batch pads winds to one length.

        Returns
        -------
        ndarray
            A copy of the encoding (m/s, s, m as listed).
        """
        return self._array.copy()

    def __eq__(self, other):
        return isinstance(other, Wind) and np.array_equal(self._array, other._array)

    def __hash__(self):
        return hash(self._array.tobytes())

    def __repr__(self):
        s = ", ".join(f"{v:g}" for v in self.steady_m_s)
        if not self.gusts:
            return f"Wind(steady_m_s=({s}))"
        return f"Wind(steady_m_s=({s}), gusts={list(self.gusts)!r})"


def stack_arrays(winds, batch_size):
    """(batch_size, L) float64 array of the winds' encodings, zero-padded to one length L
    (``winds``: a sequence of Wind/None, one per trajectory)."""
    if isinstance(winds, Wind):
        raise ModelInputError("winds must be a sequence with one Wind per trajectory "
                              "(a single wind for all: give it to the model)")
    try:
        winds = list(winds)
    except TypeError:
        raise ModelInputError("winds must be a sequence with one Wind (or None) per "
                              "trajectory") from None
    if len(winds) != batch_size:
        raise ModelInputError(f"winds must have one entry per initial state ({batch_size}), "
                              f"got {len(winds)}")
    arrays = [Wind.coerce(w, f"winds[{k}]")._array for k, w in enumerate(winds)]
    width = max(a.size for a in arrays)
    out = np.zeros((batch_size, width))
    for k, a in enumerate(arrays):
        out[k, :a.size] = a
    return out
