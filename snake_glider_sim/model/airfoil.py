"""Steady lift and drag coefficients of the snake airfoil, with the extension to any angle.

The measured data (Holden et al. 2014, Re = 13000, angles -10..60 deg) are interpolated
linearly, as the paper's fixed point (alpha = 27.4 deg) requires (docs/MODEL_NOTES.md). A perturbed
body sees any angle, so the table is extended to the whole range -90..90 deg; flow arriving
from the other side of the chord is the mirror case and is folded into that range by the
blade-element code (see :mod:`snake_glider_sim.model.chain`), not here.

Extension (documented choice, after the Socha lab's tables):

* above the data (60..90 deg): drag rises as a parabola with its vertex at 90 deg,
  ``CD(90) = cd_at_90`` (2.1 by default); lift falls to ``CL(90) = 0`` along a cubic
  (smoothstep) that starts from the measured value at 60 deg with zero slope;
* below the data (-90..-10 deg, flow onto the dorsal side): a smooth ramp of the same shapes
  to ``CL(-90) = 0`` and ``CD(-90) = cd_at_minus_90`` (2.0 by default).

The extension is sampled every degree and joined to the data, so that evaluation is one
``numpy.interp`` over -90..90 deg. A table that already spans -90..90 deg is used as given.
"""
from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field

import numpy as np

from .errors import ModelInputError

_DATA_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
#: The default table: Holden et al. 2014, Re = 13000 column (docs/MODEL_NOTES.md).
DEFAULT_TABLE_PATH = os.path.join(_DATA_DIR, "holden2014_re13000.csv")


def _smoothstep(u):
    """3u^2 - 2u^3 on [0, 1]: 0 -> 0, 1 -> 1 with zero slope at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


@dataclass(frozen=True)
class CoefficientTable:
    """Lift and drag coefficients against angle of attack, linearly interpolated.

    Parameters
    ----------
    aoa_deg, cl, cd : array_like
        Measured angle of attack (deg, strictly increasing) and coefficients.
    cd_at_90, cd_at_minus_90 : float
        Drag coefficient of the extension at +90 and -90 deg (flat plate-like fall).
    source : str
        Where the numbers come from (shown in reports).

    Raises
    ------
    ModelInputError
        The columns differ in length or have fewer than 2 rows, a value is not finite, the
        angles are not strictly increasing within -90..90 deg, or a drag coefficient is < 0.
    """

    aoa_deg: np.ndarray
    cl: np.ndarray
    cd: np.ndarray
    cd_at_90: float = 2.1
    cd_at_minus_90: float = 2.0
    source: str = ""
    # Extended grids over -90..90 deg (radians), built in __post_init__.
    _grid_rad: np.ndarray = field(init=False, repr=False, compare=False)
    _cl_grid: np.ndarray = field(init=False, repr=False, compare=False)
    _cd_grid: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        a = np.asarray(self.aoa_deg, dtype=float)
        cl = np.asarray(self.cl, dtype=float)
        cd = np.asarray(self.cd, dtype=float)
        if a.ndim != 1 or a.size < 2 or cl.shape != a.shape or cd.shape != a.shape:
            raise ModelInputError(
                "coefficient table: aoa_deg, cl and cd must be 1-D columns of the same length "
                f"(at least 2 rows); got lengths {a.size}, {cl.size}, {cd.size}")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(cl)) and np.all(np.isfinite(cd))):
            raise ModelInputError("coefficient table: contains NaN or infinite values")
        steps = np.diff(a)
        if np.any(steps <= 0.0):
            bad = int(np.argmax(steps <= 0.0))
            raise ModelInputError(
                "coefficient table: angle of attack must be strictly increasing; "
                f"row {bad + 1} ({a[bad]:g} deg) is followed by {a[bad + 1]:g} deg")
        if a[0] < -90.0 or a[-1] > 90.0:
            raise ModelInputError(
                f"coefficient table: angles must lie in -90..90 deg, got {a[0]:g}..{a[-1]:g}")
        if np.any(cd < 0.0):
            raise ModelInputError("coefficient table: drag coefficients must be >= 0")
        object.__setattr__(self, "aoa_deg", a)
        object.__setattr__(self, "cl", cl)
        object.__setattr__(self, "cd", cd)
        grid, clg, cdg = self._extend(a, cl, cd)
        object.__setattr__(self, "_grid_rad", np.deg2rad(grid))
        object.__setattr__(self, "_cl_grid", clg)
        object.__setattr__(self, "_cd_grid", cdg)

    def _extend(self, a, cl, cd):
        parts_a, parts_cl, parts_cd = [], [], []
        if a[0] > -90.0:
            lo = np.arange(-90.0, a[0], 1.0)
            span = a[0] + 90.0
            u = (a[0] - lo) / span  # 0 at the data edge, 1 at -90 deg
            parts_a.append(lo)
            parts_cl.append(cl[0] * (1.0 - _smoothstep(u)))
            parts_cd.append(cd[0] + (self.cd_at_minus_90 - cd[0]) * (1.0 - (1.0 - u) ** 2))
        parts_a.append(a)
        parts_cl.append(cl)
        parts_cd.append(cd)
        if a[-1] < 90.0:
            hi = np.arange(np.floor(a[-1]) + 1.0, 90.0 + 0.5, 1.0)
            span = 90.0 - a[-1]
            u = (hi - a[-1]) / span  # 0 at the data edge, 1 at 90 deg
            parts_a.append(hi)
            parts_cl.append(cl[-1] * (1.0 - _smoothstep(u)))
            # Parabola with its vertex at 90 deg (docs/MODEL_NOTES.md: CD(90) = 2.1).
            parts_cd.append(self.cd_at_90 - (self.cd_at_90 - cd[-1]) * (1.0 - u) ** 2)
        return np.concatenate(parts_a), np.concatenate(parts_cl), np.concatenate(parts_cd)

    # ------------------------------------------------------------------ evaluation
    def coefficients_rad(self, alpha_rad):
        """Lift and drag coefficients at angles of attack in radians.

        Parameters
        ----------
        alpha_rad : float or array_like
            Angle(s) of attack, rad, -pi/2..pi/2 (clipped beyond).

        Returns
        -------
        cl, cd : float or ndarray
            Lift and drag coefficients (dimensionless), the shape of ``alpha_rad``.
        """
        return (np.interp(alpha_rad, self._grid_rad, self._cl_grid),
                np.interp(alpha_rad, self._grid_rad, self._cd_grid))

    def coefficients_deg(self, alpha_deg):
        """Lift and drag coefficients at angles of attack in degrees.

        Parameters
        ----------
        alpha_deg : float or array_like
            Angle(s) of attack, deg, -90..90 (clipped beyond).

        Returns
        -------
        cl, cd : float or ndarray
            Lift and drag coefficients (dimensionless), the shape of ``alpha_deg``.
        """
        return self.coefficients_rad(np.deg2rad(alpha_deg))

    @property
    def grid(self):
        """The extended table as (aoa_deg, cl, cd) arrays over -90..90 deg."""
        return np.rad2deg(self._grid_rad), self._cl_grid.copy(), self._cd_grid.copy()

    # ------------------------------------------------------------------ loading
    #: Largest coefficient file read, bytes (a table of a few hundred rows is ~10 kB).
    MAX_FILE_BYTES = 10_000_000

    @classmethod
    def from_csv(cls, path, **kwargs):
        """Read a CSV with columns ``aoa_deg, cl, cd`` (``#`` comment lines allowed).

        Errors name the file and the problem, never the file's content: the path may be
        anybody's file (a parameter set over the network), so its lines are not echoed.

        Parameters
        ----------
        path : str
            The CSV file (angle of attack in deg, dimensionless coefficients).
        **kwargs
            ``cd_at_90``, ``cd_at_minus_90``, ``source`` of the table (``source`` defaults
            to the file's name).

        Returns
        -------
        CoefficientTable

        Raises
        ------
        ModelInputError
            The file is missing, too large (> MAX_FILE_BYTES), not UTF-8 text, unreadable,
            has no header naming the columns or no data rows, a row is not three numbers, or
            the table fails the checks of the constructor.
        """
        if not os.path.isfile(path):
            raise ModelInputError(f"coefficient table: file not found (or not a regular "
                                  f"file): {path}")
        if os.path.getsize(path) > cls.MAX_FILE_BYTES:
            raise ModelInputError(f"coefficient table {path}: larger than "
                                  f"{cls.MAX_FILE_BYTES} bytes, not a coefficient table")
        rows = []
        try:
            with open(path, newline="", encoding="utf-8") as fh:
                reader = csv.reader(line for line in fh
                                    if line.strip() and not line.startswith("#"))
                header = next(reader, None)
                if header is None:
                    raise ModelInputError(f"coefficient table {path}: file is empty")
                names = [h.strip().lower() for h in header]
                try:
                    cols = [names.index("aoa_deg"), names.index("cl"), names.index("cd")]
                except ValueError:
                    raise ModelInputError(
                        f"coefficient table {path}: the first line is not a header naming the "
                        f"columns aoa_deg, cl, cd") from None
                for lineno, row in enumerate(reader, start=2):
                    try:
                        rows.append([float(row[c]) for c in cols])
                    except (ValueError, IndexError):
                        raise ModelInputError(
                            f"coefficient table {path}: row {lineno} is not three numbers "
                            f"(aoa_deg, cl, cd)") from None
        except UnicodeDecodeError:
            raise ModelInputError(f"coefficient table {path}: not a UTF-8 text file") from None
        except (OSError, csv.Error) as exc:
            reason = getattr(exc, "strerror", None) or type(exc).__name__
            raise ModelInputError(f"coefficient table {path}: cannot be read ({reason})") \
                from None
        if not rows:
            raise ModelInputError(f"coefficient table {path}: no data rows")
        data = np.array(rows)
        kwargs.setdefault("source", os.path.basename(path))
        return cls(data[:, 0], data[:, 1], data[:, 2], **kwargs)

    @classmethod
    def default(cls):
        """The table of Holden et al. 2014, Re = 13000, with the default extension.

        Returns
        -------
        CoefficientTable

        Raises
        ------
        ModelInputError
            The packaged data file is missing or damaged.
        """
        return cls.from_csv(DEFAULT_TABLE_PATH,
                            source="Holden et al. 2014 J Exp Biol 217:382, Re = 13000")
