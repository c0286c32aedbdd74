"""Units at the edges: parsing user quantities with pint into SI.

Inside the toolkit every number is SI (Pa, m, m^3, m^3/s, kg, N/m, rad, Pa s).
User strings such as ``"0.8 mm"``, ``"1.5 L"``, ``"90 L/min"`` or ``"30 deg"`` are
converted here, and only here.  Strings are parsed by pint's unit grammar, never
evaluated as Python code.  pint is imported on first use (a string with a unit to parse
or a quantity to format in another unit), not with the toolkit: bare SI numbers and the
display conversions below never load it.
"""
from __future__ import annotations

import functools
import math
import re
from typing import TYPE_CHECKING

from .errors import UnitError, ParameterError

if TYPE_CHECKING:  # pragma: no cover
    import pint

__all__ = ["ureg", "to_si", "format_quantity", "to_lpm", "from_lpm", "to_mm", "from_mm", "to_mpa", "from_mpa",
           "to_ms", "to_display", "LPM_PER_M3S", "MM_PER_M", "MPA_PER_PA", "MS_PER_S"]

# -- display units ----------------------------------------------------------------------------
# The three display units of the toolkit's human-readable output (flows in L/min, lengths in mm,
# pressures in MPa) and their exact factors.  Every conversion between SI and these units goes
# through the six functions below, so the arithmetic is the same everywhere (a test checks the
# factors against pint).
LPM_PER_M3S = 60.0e3
"""L/min in one m^3/s (exact) [L/min / (m^3/s)]."""
MM_PER_M = 1.0e3
"""mm in one m (exact) [mm/m]."""
MPA_PER_PA = 1.0e-6
"""MPa in one Pa (exact) [MPa/Pa]."""
MS_PER_S = 1.0e3
"""ms in one s (exact) [ms/s]; times are shown in ms."""


def to_lpm(q):
    """Flow [m^3/s] -> [L/min]."""
    return q * LPM_PER_M3S


def from_lpm(q):
    """Flow [L/min] -> [m^3/s]."""
    return q / LPM_PER_M3S


def to_mm(x):
    """Length [m] -> [mm]."""
    return x * MM_PER_M


def from_mm(x):
    """Length [mm] -> [m]."""
    return x / MM_PER_M


def to_mpa(p):
    """Pressure [Pa] -> [MPa]."""
    return p / 1.0e6


def from_mpa(p):
    """Pressure [MPa] -> [Pa]."""
    return p * 1.0e6


def to_ms(t):
    """Time [s] -> [ms]."""
    return t * MS_PER_S


_EXACT = {("m", "mm"): to_mm, ("m**3/s", "L/min"): to_lpm, ("Pa", "MPa"): to_mpa, ("s", "ms"): to_ms,
          ("m**3", "mL"): lambda v: v * 1.0e6, ("m**2", "mm**2"): lambda v: v * 1.0e6,
          ("kg", "g"): lambda v: v * 1.0e3, ("N/m", "N/mm"): lambda v: v * 1.0e-3}
"""Exact conversions of the display units (the toolkit's four, and the volumes, areas, masses and
stiffnesses the plots show), which need no pint."""


def to_display(value, unit: str, display_unit: str | None):
    """SI value(s) in ``unit`` converted to ``display_unit`` for human-readable output.

    The toolkit's display units (mm, L/min, MPa, ms) go through the exact functions above
    (:func:`to_mm`, :func:`to_lpm`, :func:`to_mpa`, :func:`to_ms`), and mL, mm^2, g and N/mm
    (from m^3, m^2, kg and N/m) through their exact decimal factors; any other pair through
    pint, which is then imported.  ``display_unit`` None, empty or equal to ``unit`` returns the value unchanged.

    Parameters
    ----------
    value : float or ndarray
        Value(s) [unit].
    unit : str
        SI unit of ``value`` (pint syntax, e.g. ``"m**3"``, ``"N/m"``).
    display_unit : str or None
        Unit to show, e.g. ``"mL"``, ``"N/mm"``.

    Examples
    --------
    >>> to_display(0.8e-3, "m", "mm")
    0.8
    >>> round(to_display(1.5e-3, "m**3", "mL"), 9)
    1500.0
    """
    if not display_unit or display_unit == unit or unit in ("", "dimensionless", "1"):
        return value
    exact = _EXACT.get((unit, display_unit))
    if exact is not None:
        return exact(value)
    reg = ureg()
    return value * reg.Quantity(1.0, reg.parse_units(unit)).to(reg.parse_units(display_unit)).magnitude


@functools.lru_cache(maxsize=1)
def _registry() -> pint.UnitRegistry:
    import pint  # on first use only: pint takes longer to import than the rest of the toolkit
    return pint.UnitRegistry(autoconvert_offset_to_baseunit=True)


def ureg() -> pint.UnitRegistry:
    """The toolkit's shared pint registry."""
    return _registry()


# A number, optionally followed by a unit expression of names, '*', '/', '^', '**',
# digits, spaces, dots and parentheses.  Anything else is refused before pint sees it.
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_SAFE = re.compile(rf"^\s*(?P<num>{_NUMBER}|nan|NaN|inf|-inf|\+inf)\s*(?P<unit>[A-Za-z_µμΩ°%][A-Za-z0-9_µμΩ°%\s\*/\^\.\(\)-]*)?\s*$")


def to_si(name: str, value, unit: str) -> float:
    """Convert a user value for parameter ``name`` into the SI unit ``unit``.

    Parameters
    ----------
    name : str
        Parameter name, used in error messages.
    value : float, int or str
        A bare number (taken as SI) or a string ``"<number> [<unit>]"``.
    unit : str
        The SI unit the value must be convertible to (``"m"``, ``"m**3/s"``,
        ``"rad"``, ``"dimensionless"``...).

    Returns
    -------
    float
        The value in SI units.

    Raises
    ------
    UnitError
        Unknown unit or a unit of the wrong dimension.
    ParameterError
        The string is not a number with an optional unit.
    """
    if isinstance(value, bool):
        raise ParameterError(f"{name}: expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise ParameterError(f"{name}: expected a number or a string like '0.8 mm', got {value!r}")
    m = _SAFE.match(value)
    if not m:
        raise ParameterError(
            f"{name}: cannot read {value!r}; expected a number with an optional unit, e.g. '0.8 mm'")
    num = float(m.group("num"))
    unit_text = (m.group("unit") or "").strip()
    if not unit_text:
        return num
    reg = ureg()
    try:
        q_unit = reg.parse_units(unit_text.replace("^", "**"))
    except Exception:
        raise UnitError(f"{name}: unknown unit {unit_text!r} in {value!r}") from None
    target = reg.parse_units(unit)
    if q_unit.dimensionality != target.dimensionality:
        raise UnitError(
            f"{name}: unit {unit_text!r} in {value!r} has the wrong dimension; "
            f"expected a unit convertible to {unit}")
    if math.isnan(num) or math.isinf(num):
        return num
    if reg.Quantity(0.0, q_unit).to(target).magnitude != 0.0:     # an offset unit (degC): pint's conversion
        return float(reg.Quantity(num, q_unit).to(target).magnitude)
    return _scaled(m.group("num"), reg.Quantity(1.0, q_unit).to(target).magnitude)


def _scaled(num_text: str, factor: float) -> float:
    """``num_text`` (a decimal number) times the unit factor ``factor``, correctly rounded.

    pint's factors carry rounding (1 mL is 1.0000000000000002e-06 m^3, one litre being
    ``(0.1 m)**3``), so ``"1500 mL"`` times the factor would miss ``0.0015`` by one unit in the last
    place and a file spelling Table 3's values in its own units would not be Table 3.  A factor
    within two units in the last place of a short fraction (denominator up to 1e10: 1/1000000 for
    mL, 1/60000 for L/min) is taken as that fraction, and the product of the exact decimal and
    the factor is rounded once."""
    from fractions import Fraction
    exact = Fraction(factor).limit_denominator(10 ** 10)
    if abs(float(exact) - factor) > 2 * math.ulp(factor):        # no short fraction: the factor as it is
        exact = Fraction(factor)
    return float(Fraction(num_text) * exact)


def format_quantity(value: float, unit: str, display_unit: str | None = None, digits: int = 6) -> str:
    """Format an SI value, optionally converted to ``display_unit``, e.g. ``'0.8 mm'``; ``None``
    (a parameter that is not set, such as a stroke stop) reads ``'none'``."""
    if value is None:
        return "none"
    if display_unit is None or display_unit == unit:
        mag, u = value, unit
    else:
        reg = ureg()
        mag = reg.Quantity(value, reg.parse_units(unit)).to(display_unit).magnitude
        u = display_unit
    text = f"{mag:.{digits}g}"
    return text if u in ("", "dimensionless", "1") else f"{text} {u}"
