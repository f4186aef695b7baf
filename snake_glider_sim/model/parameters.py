"""Physical and numerical parameters of the n-chain glider: the one place they are defined.

The paper (Jafari, Tahmasian, Ross and Socha 2017) does not print its parameter values; the
defaults below are the public values collected in ``docs/MODEL_NOTES.md``, each with its
source. Everything else in the project takes its numbers from a :class:`Parameters` object;
``Parameters.from_yaml`` reads overrides from a YAML file (keys are the field names,
``coefficient_table`` a CSV path).
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field

from .airfoil import CoefficientTable
from .errors import ModelInputError


@dataclass(frozen=True)
class Parameters:
    """Parameters of the chain; SI units throughout.

    Attributes
    ----------
    total_mass : float
        Mass of the whole snake, kg. 40.5 g: Socha et al. 2005 average *C. paradisi*
        (the Socha lab's ``nchain.py``, ``equal_snake``).
    total_length : float
        Length of the whole snake, m. 0.686 m: same source.
    chord : float
        Body width (airfoil chord), m. 0.022 m: Socha et al. 2005 morphometrics.
    depth : float
        Body depth (dorsoventral), m. ~1 cm cross-section depth (docs/MODEL_NOTES.md); used
        only for the link inertia. Each link is a uniform solid box ``length x chord x
        depth``, so the inertia about its own span axis is ``m (chord^2 + depth^2) / 12``
        (non-zero: the mass matrix of a straight chain is then regular).
    air_density : float
        kg/m^3. 1.165: air at 30 C, the Socha lab's simulation code.
    kinematic_viscosity : float
        m^2/s, 1.568e-5 (lab's aerodynamics code); only used to report Reynolds numbers.
    gravity : float
        m/s^2.
    n_strips : int
        Blade-element strips per link (midpoint rule). At the fixed point all strips of a link
        have the same velocity, so the fixed point does not depend on it.
    coefficient_table : CoefficientTable
        Lift/drag table (Holden et al. 2014, Re = 13000, linear interpolation, extended).

    Raises
    ------
    ModelInputError
        A physical parameter is not a positive finite number, ``n_strips`` not an integer
        >= 1, or ``coefficient_table`` not a CoefficientTable.
    """

    total_mass: float = 0.0405
    total_length: float = 0.686
    chord: float = 0.022
    depth: float = 0.010
    air_density: float = 1.165
    kinematic_viscosity: float = 1.568e-5
    gravity: float = 9.81
    n_strips: int = 8
    coefficient_table: CoefficientTable = field(default_factory=CoefficientTable.default)

    def __post_init__(self):
        for name in ("total_mass", "total_length", "chord", "depth", "air_density",
                     "kinematic_viscosity", "gravity"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ModelInputError(f"parameter {name} must be a positive finite number, "
                                      f"got {value!r}")
        if not isinstance(self.n_strips, int) or isinstance(self.n_strips, bool) \
                or self.n_strips < 1:
            raise ModelInputError(f"parameter n_strips must be an integer >= 1, "
                                  f"got {self.n_strips!r}")
        if not isinstance(self.coefficient_table, CoefficientTable):
            raise ModelInputError("parameter coefficient_table must be a CoefficientTable")

    def replace(self, **changes):
        """A copy with some fields changed.

        Parameters
        ----------
        **changes
            New values of fields (units as in the class docstring).

        Returns
        -------
        Parameters
            The copy, validated again.

        Raises
        ------
        ModelInputError
            A new value fails the checks of the constructor.
        TypeError
            A name is not a field.
        """
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, values):
        """Build from a mapping of field names to values.

        Parameters
        ----------
        values : dict
            Field name -> value (SI units); ``coefficient_table`` may be a CSV path
            (:meth:`CoefficientTable.from_csv`).

        Returns
        -------
        Parameters

        Raises
        ------
        ModelInputError
            ``values`` is not a mapping, names an unknown field, or a value fails the checks.
        """
        if not isinstance(values, dict):
            raise ModelInputError(f"parameters must be a mapping, got {type(values).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ModelInputError(f"unknown parameter(s) {unknown}; known: {sorted(known)}")
        values = dict(values)
        table = values.get("coefficient_table")
        if isinstance(table, str):
            values["coefficient_table"] = CoefficientTable.from_csv(table)
        return cls(**values)

    @classmethod
    def from_yaml(cls, path):
        """Read parameters from a YAML file.

        Parameters
        ----------
        path : str
            A YAML mapping of field names to values (SI units); a relative
            ``coefficient_table`` path is taken relative to the file.

        Returns
        -------
        Parameters

        Raises
        ------
        ModelInputError
            The file is missing, or its values fail :meth:`from_dict`'s checks.
        """
        import yaml

        if not os.path.isfile(path):
            raise ModelInputError(f"parameter file not found: {path}")
        with open(path) as fh:
            values = yaml.safe_load(fh) or {}
        table = values.get("coefficient_table")
        if isinstance(table, str) and not os.path.isabs(table):
            values["coefficient_table"] = os.path.join(os.path.dirname(path), table)
        return cls.from_dict(values)
