"""Valve parameters: Table 3 of the paper, in SI units.

:class:`ValveParameters` is one frozen dataclass whose fields carry the paper's
symbols.  ``ValveParameters()`` is exactly Table 3.  Every field stores SI
(kg, N/m, m, rad, m^2, m^3, Pa, kg/m^3, Pa s); its metadata holds the unit, the
unit Table 3 prints it in, a description and a plausible range used to catch unit
mistakes (a bare ``d_r2=0.8`` means 0.8 m).

Poppet areas (not in Table 3)
-----------------------------
Table 3 gives no hydraulic areas ``A_1``, ``A_2`` of the poppets.  They are
inferred as the seat areas of the ports, ``A_1 = pi d_1^2 / 4`` and
``A_2 = pi d_2^2 / 4``: a poppet closing a port of diameter ``d`` is pushed by
the pressure on that port's area.  The inference is checked against Table 4 in
``tests/test_steady_state.py``: solving Eqs. (1)-(7) at 90 L/min with these areas
gives p_s, p_c, x, y within about 0.5 %, 1 %, 3 % and 3.5 % of Table 4.  Solving
Eqs. (2) and (5) for the areas at the printed Table 4 point gives d = 13.8 mm and
3.01 mm, i.e. the same areas within the rounding of Table 4.
"""
from __future__ import annotations

import contextvars
import dataclasses
import difflib
import math
import os
from dataclasses import dataclass, field, fields
from typing import Any, Iterable, Mapping

import numpy as np

from .errors import ParameterError, ParameterFileError
from .units import to_si, format_quantity

__all__ = ["ValveParameters", "ParameterBatch", "PARAMETER_NAMES", "parameter_info", "resolve_params", "read_toml",
           "load_parameter_file", "resolve_name", "parameter_table_markdown", "FLOW_ALIAS",
           "EXTENSION_SOURCE"]

_ALLOW_IMPLAUSIBLE = contextvars.ContextVar("allow_implausible", default=False)


def _p(value, unit, table_unit, table_value, description, lo, hi, kind="positive", source="Table 3"):
    return field(default=value, metadata=dict(unit=unit, table_unit=table_unit,
                                              table_value=table_value,
                                              description=description,
                                              plausible=(lo, hi), kind=kind, source=source))


EXTENSION_SOURCE = "not in the paper"
"""``source`` of the fields that extend the paper's model (stroke stops, restitution); their
defaults leave the model exactly the paper's."""


@dataclass(frozen=True)
class ValveParameters:
    """Parameters of the pilot-operated relief valve (Table 3), SI units.

    Parameters
    ----------
    m_1 : float
        Effective main poppet mass incl. 1/3 of the spring mass [kg]. Table 3: 30.0 g.
    m_2 : float
        Effective pilot poppet mass [kg]. Table 3: 3.5 g.
    k_1 : float
        Main spring stiffness [N/m]. Table 3: 20 N/mm.
    k_2 : float
        Pilot spring stiffness [N/m]. Table 3: 40 N/mm.
    x_0 : float
        Pilot spring pre-compression [m]. Table 3: 3.4 mm.
    y_0 : float
        Main spring pre-compression [m]. Table 3: 5.8 mm.
    d_1 : float
        Main exit port diameter [m]. Table 3: 14.0 mm.
    d_2 : float
        Pilot port diameter [m]. Table 3: 3.0 mm.
    alpha : float
        Half-angle of the main poppet [rad]. Table 3: 30 deg.
    beta : float
        Half-angle of the pilot poppet [rad]. Table 3: 15 deg.
    A_m : float
        Equivalent wetted area of the main poppet, Eq. (11) [m^2]. Table 3: 220 mm^2.
    A_p : float
        Equivalent wetted area of the pilot poppet, Eq. (17) [m^2]. Table 3: 94.2 mm^2.
    d_r1 : float
        Diameter of the sharp-edged orifice R1 [m]. Table 3: 1.0 mm.
    C_r1 : float
        Discharge coefficient of R1 [-]. Table 3: 0.61.
    delta_1 : float
        Radial clearance main poppet / body, Eq. (11) [m]. Table 3: 10.0 um.
    delta_2 : float
        Radial clearance pilot poppet / body, Eq. (17) [m]. Table 3: 20.0 um.
    V_A : float
        Volume of chamber A (pressure controlled) [m^3]. Table 3: 1500 mL.
    V_B : float
        Volume of chamber B (main spring chamber) [m^3]. Table 3: 1.905 mL.
    V_C : float
        Volume of chamber C (pilot chamber) [m^3]. Table 3: 0.388 mL.
    C_d1, C_d2 : float
        Discharge coefficients of main and pilot ports [-]. Table 3: 0.65.
    C_v1, C_v2 : float
        Velocity coefficients of main and pilot ports [-]. Table 3: 0.98.
    E : float
        Bulk modulus of the fluid [Pa]. Table 3: 800 MPa.
    rho : float
        Fluid density [kg/m^3]. Table 3: 833.
    mu : float
        Dynamic viscosity [Pa s]. Table 3: 1.96e-3.
    l_1 : float
        Damping length of the main poppet, Eq. (12) [m]. Table 3: 25.0 mm.
    l_2 : float
        Damping length of the pilot poppet, Eq. (18) [m]. Table 3: 10.0 mm.
    d_r2 : float
        Diameter of the dynamic pressure feedback orifice R2 [m]. Table 3: 0.8 mm.
    l_r2 : float
        Length of R2 [m]. Table 3: 10.0 mm.
    rated_flow : float
        Rated flow of the valve [m^3/s]; the paper's 90 L/min (Table 4).  Not a
        physical dimension: it is the default operating flow of every analysis
        (:func:`reliefvalve_lti.steady_state.resolve_flow`) and the centre of every
        default flow range (:func:`reliefvalve_lti.steady_state.default_flow_range`).
    y_max : float or None
        Stroke limit of the main poppet [m]: a stop at ``y = y_max``.  None (default): no
        stop, the paper's model.  Not in the paper.
    x_max : float or None
        Stroke limit of the pilot poppet [m]: a stop at ``x = x_max``.  None (default): no
        stop.  Not in the paper.
    restitution : float
        Coefficient of restitution ``e`` of every impact, at the seats and at the stops [-],
        in [0, 1): a poppet hitting with velocity ``v`` leaves with ``-e v``.  0 (default):
        perfectly inelastic, the paper's seat contact.  Not in the paper (see
        :mod:`reliefvalve_lti.simulation` for the impact law).

    Notes
    -----
    The poppet areas are derived, not stored: :attr:`A_1` ``= pi d_1^2/4`` and
    :attr:`A_2` ``= pi d_2^2/4`` (see the module docstring for the evidence).
    ``rated_flow`` is not in Table 3; its default is the flow of the paper's operating point
    (Table 4), so ``ValveParameters()`` is Table 3 rated at 90 L/min.  ``y_max``, ``x_max`` and
    ``restitution`` extend the paper's model (stroke stops and an impact law, used by the
    nonlinear simulation only); their defaults leave it unchanged.  A stop below the
    equilibrium opening is refused by :func:`reliefvalve_lti.steady_state.check_stops` (called
    by ``check_plausible``, hence by every subcommand, and by the simulation) unless
    ``allow_implausible``.

    Examples
    --------
    >>> p = ValveParameters()
    >>> round(p.d_r2 * 1e3, 3)
    0.8
    >>> q = p.replace(d_r2="1.2 mm")
    >>> round(q.d_r2 * 1e3, 3)
    1.2
    """

    m_1: float = _p(0.030, "kg", "g", 30.0, "effective main poppet mass (incl. 1/3 of the spring)", 1e-5, 10.0)
    m_2: float = _p(0.0035, "kg", "g", 3.5, "effective pilot poppet mass", 1e-6, 1.0)
    k_1: float = _p(20e3, "N/m", "N/mm", 20, "main spring stiffness", 10.0, 1e8)
    k_2: float = _p(40e3, "N/m", "N/mm", 40, "pilot spring stiffness", 10.0, 1e8)
    x_0: float = _p(3.4e-3, "m", "mm", 3.4, "pilot spring pre-compression", 1e-6, 0.1)
    y_0: float = _p(5.8e-3, "m", "mm", 5.8, "main spring pre-compression", 1e-6, 0.2)
    d_1: float = _p(14.0e-3, "m", "mm", 14.0, "main seat (exit port) diameter", 1e-4, 0.2)
    d_2: float = _p(3.0e-3, "m", "mm", 3.0, "pilot seat (port) diameter", 1e-5, 0.05)
    alpha: float = _p(math.radians(30.0), "rad", "deg", 30, "half-angle of the main poppet", 1e-3, math.pi / 2, "angle")
    beta: float = _p(math.radians(15.0), "rad", "deg", 15, "half-angle of the pilot poppet", 1e-3, math.pi / 2, "angle")
    A_m: float = _p(220e-6, "m**2", "mm**2", 220, "wetted area of the main poppet (viscous damping, Eq. 11)", 1e-9, 1e-2)
    A_p: float = _p(94.2e-6, "m**2", "mm**2", 94.2, "wetted area of the pilot poppet (viscous damping, Eq. 17)", 1e-10, 1e-2)
    d_r1: float = _p(1.0e-3, "m", "mm", 1.0, "diameter of the sharp-edged orifice R1 (chamber A to C)", 1e-5, 0.02)
    C_r1: float = _p(0.61, "dimensionless", "", 0.61, "discharge coefficient of R1", 0.0, 1.0, "coefficient")
    delta_1: float = _p(10.0e-6, "m", "um", 10.0, "radial clearance main poppet / body", 1e-8, 1e-3)
    delta_2: float = _p(20.0e-6, "m", "um", 20.0, "radial clearance pilot poppet / body", 1e-8, 1e-3)
    V_A: float = _p(1500e-6, "m**3", "mL", 1500, "volume of chamber A: valve inlet plus the line from the pump", 1e-9, 10.0)
    V_B: float = _p(1.905e-6, "m**3", "mL", 1.905, "volume of chamber B (main spring chamber)", 1e-11, 1e-2)
    V_C: float = _p(0.388e-6, "m**3", "mL", 0.388, "volume of chamber C (pilot chamber)", 1e-11, 1e-2)
    C_d1: float = _p(0.65, "dimensionless", "", 0.65, "discharge coefficient of the main port", 0.0, 1.0, "coefficient")
    C_d2: float = _p(0.65, "dimensionless", "", 0.65, "discharge coefficient of the pilot port", 0.0, 1.0, "coefficient")
    C_v1: float = _p(0.98, "dimensionless", "", 0.98, "velocity coefficient of the main port", 0.0, 1.0, "coefficient")
    C_v2: float = _p(0.98, "dimensionless", "", 0.98, "velocity coefficient of the pilot port", 0.0, 1.0, "coefficient")
    E: float = _p(800e6, "Pa", "MPa", 800, "bulk modulus of the fluid", 1e7, 1e11)
    rho: float = _p(833.0, "kg/m**3", "kg/m**3", 833, "fluid density", 100.0, 5000.0)
    mu: float = _p(1.96e-3, "Pa*s", "Pa*s", 1.96e-3, "dynamic viscosity", 1e-6, 10.0)
    l_1: float = _p(25.0e-3, "m", "mm", 25.0, "damping length of the main poppet (transient flow force, Eq. 12)", 1e-5, 0.5)
    l_2: float = _p(10.0e-3, "m", "mm", 10.0, "damping length of the pilot poppet (transient flow force, Eq. 18)", 1e-5, 0.5)
    d_r2: float = _p(0.8e-3, "m", "mm", 0.8, "diameter of the dynamic pressure feedback orifice R2 (B to C)", 1e-5, 0.02)
    l_r2: float = _p(10.0e-3, "m", "mm", 10.0, "length of orifice R2", 1e-5, 0.5)
    rated_flow: float = _p(1.5e-3, "m**3/s", "L/min", 90, "rated flow: the default flow of every analysis", 1e-6, 0.1,
                           source="Table 4")
    y_max: float | None = _p(None, "m", "mm", None, "stroke limit of the main poppet, a stop at y = y_max "
                             "(none: no stop)", 1e-6, 0.1, "stroke", EXTENSION_SOURCE)
    x_max: float | None = _p(None, "m", "mm", None, "stroke limit of the pilot poppet, a stop at x = x_max "
                             "(none: no stop)", 1e-7, 0.05, "stroke", EXTENSION_SOURCE)
    restitution: float = _p(0.0, "dimensionless", "", 0.0, "coefficient of restitution of the seat and stop "
                            "impacts (0: perfectly inelastic)", 0.0, 1.0, "restitution",
                            EXTENSION_SOURCE)

    def __post_init__(self):
        for f in fields(self):
            val = getattr(self, f.name)
            if f.metadata["kind"] == "stroke" and (val is None or (isinstance(val, str) and val.strip().lower() == "none")):
                object.__setattr__(self, f.name, None)
                continue
            try:
                val = float(val)
            except (TypeError, ValueError):
                raise ParameterError(f"{f.name}: expected a number, got {val!r}") from None
            if f.metadata["kind"] == "stroke" and val == math.inf:
                object.__setattr__(self, f.name, None)        # inf: no stop (how a ParameterBatch stores None)
                continue
            object.__setattr__(self, f.name, val)
            _check_value(f.name, val, f.metadata, plausible=not _ALLOW_IMPLAUSIBLE.get())

    # -- derived quantities ---------------------------------------------------------
    @property
    def A_1(self) -> float:
        """Hydraulic area of the main poppet, inferred ``pi d_1^2/4`` [m^2]."""
        return math.pi * self.d_1 ** 2 / 4.0

    @property
    def A_2(self) -> float:
        """Hydraulic area of the pilot poppet, inferred ``pi d_2^2/4`` [m^2]."""
        return math.pi * self.d_2 ** 2 / 4.0

    @property
    def G_r(self) -> float:
        """Laminar conductance of R2, Eq. (6): ``pi d_r2^4 / (128 mu l_r2)`` [m^3/(s Pa)]."""
        return math.pi * self.d_r2 ** 4 / (128.0 * self.mu * self.l_r2)  # Eq. (6)

    # -- construction helpers ---------------------------------------------------------
    def replace(self, allow_implausible: bool = False, **changes) -> "ValveParameters":
        """Return a modified copy; values may be SI numbers or strings with units.

        Unknown names raise :class:`ParameterError` suggesting the closest name.
        """
        return ValveParameters.from_mapping(changes, base=self, allow_implausible=allow_implausible)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], base: "ValveParameters | None" = None,
                     allow_implausible: bool = False, source: str | None = None) -> "ValveParameters":
        """Build from ``{name: value}``; values are SI numbers or strings with units."""
        base = cls() if base is None else base
        converted = {}
        for name, value in values.items():
            fname = resolve_name(name, source)
            meta = _FIELD_META[fname]
            if meta["kind"] == "stroke" and (value is None or (isinstance(value, str)
                                                               and value.strip().lower() == "none")):
                converted[fname] = None                  # no stop
                continue
            converted[fname] = to_si(_label(fname, source), value, meta["unit"])
        token = _ALLOW_IMPLAUSIBLE.set(allow_implausible)
        try:
            return dataclasses.replace(base, **converted)
        finally:
            _ALLOW_IMPLAUSIBLE.reset(token)

    @classmethod
    def from_toml(cls, path, allow_implausible: bool = False) -> "ValveParameters":
        """Load a parameter file (TOML, values may carry units; see ``examples/``).

        Keys are parameter names (:data:`PARAMETER_NAMES`), optionally inside a
        ``[parameters]`` table.  ``rated_flow`` (e.g. ``"40 L/min"``) is the valve's
        rating and so the default flow of every analysis.  The key ``flow`` of older
        files is read as ``rated_flow`` (it always meant the file's default operating
        flow); a file with both is refused.
        """
        values = load_parameter_file(path)
        return cls.from_mapping(values, allow_implausible=allow_implausible, source=str(path))

    def to_dict(self) -> dict:
        """Parameters as ``{name: SI value}``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_toml(self) -> str:
        """A TOML parameter file of this set, in the units Table 3 prints."""
        lines = ["# reliefvalve_lti parameter file (values with units; SI where no unit)"]
        for f in fields(self):
            meta = f.metadata
            tu = meta["table_unit"]
            val = getattr(self, f.name)
            if val is None:
                lines.append(f"# {f.name}: none ({meta['description']})")
                continue
            if tu:
                text = format_quantity(val, meta["unit"], tu, digits=10)
                lines.append(f'{f.name} = "{text.replace("**", "^")}"')
            else:
                lines.append(f"{f.name} = {val!r}")
        return "\n".join(lines) + "\n"

    def differences(self, other: "ValveParameters | None" = None) -> dict:
        """Fields that differ from ``other`` (default Table 3): ``{name: (self, other)}``."""
        other = ValveParameters() if other is None else other
        return {f.name: (getattr(self, f.name), getattr(other, f.name))
                for f in fields(self) if getattr(self, f.name) != getattr(other, f.name)}

    @classmethod
    def batch(cls, base: "ValveParameters | None" = None, **arrays) -> "ParameterBatch":
        """A :class:`ParameterBatch` from ``base`` with some fields replaced by arrays (SI)."""
        return ParameterBatch.from_base(base if base is not None else cls(), **arrays)


PARAMETER_NAMES: tuple[str, ...] = tuple(f.name for f in fields(ValveParameters))
"""Names of the fields of :class:`ValveParameters` (the paper's symbols), in Table 3's order."""
_FIELD_META = {f.name: f.metadata for f in fields(ValveParameters)}


def parameter_info(name: str) -> Mapping:
    """Metadata of a field: ``unit``, ``table_unit``, ``table_value``, ``description``, ``plausible``,
    ``kind`` and ``source`` (the paper's table the default comes from)."""
    return _FIELD_META[resolve_name(name)]


PARAMETER_TABLE_BEGIN = "<!-- BEGIN GENERATED: reliefvalve_lti.parameters.parameter_table_markdown() -->"
PARAMETER_TABLE_END = "<!-- END GENERATED PARAMETERS -->"


def parameter_table_markdown(extensions: bool = False) -> str:
    """Markdown table of the parameters from the fields' metadata (the README's table).

    Columns: symbol (the field name), meaning, the unit a file or ``--set`` is best written in
    (the unit the paper prints; a bare number is SI), SI unit, and the paper's value (Table 3,
    or Table 4 for ``rated_flow``).

    Parameters
    ----------
    extensions : bool
        Also list the fields that extend the paper's model (``y_max``, ``x_max``,
        ``restitution``; source :data:`EXTENSION_SOURCE`), with their defaults.

    Returns
    -------
    str
        The table, one row per field of :class:`ValveParameters`, ending with a newline.
    """
    def u(text):
        return (text or "-").replace("**", "^").replace("dimensionless", "-")
    rows = ["| symbol | meaning | unit | SI unit | paper's value |", "|---|---|---|---|---|"]
    for f in fields(ValveParameters):
        m = f.metadata
        if m["source"] == EXTENSION_SOURCE and not extensions:
            continue
        value = "none" if m["table_value"] is None else f"{m['table_value']:g}"
        if m["source"] != "Table 3":
            value += f" ({m['source']})"
        rows.append(f"| `{f.name}` | {m['description']} | {u(m['table_unit'])} | {u(m['unit'])} | {value} |")
    return "\n".join(rows) + "\n"


def _label(name, source):
    return f"{name} (in {source})" if source else name


def resolve_name(name: str, source: str | None = None) -> str:
    """Return ``name`` if it is a parameter, else raise with the closest suggestion."""
    if name in _FIELD_META:
        return name
    close = difflib.get_close_matches(name, PARAMETER_NAMES, n=1, cutoff=0.5)
    lower = {n.lower(): n for n in PARAMETER_NAMES}
    if not close and name.lower() in lower:
        close = [lower[name.lower()]]
    hint = f"; did you mean {close[0]!r}?" if close else f"; known names: {', '.join(PARAMETER_NAMES)}"
    where = f" in {source}" if source else ""
    raise ParameterError(f"unknown parameter {name!r}{where}{hint}")


def _check_value(name, val, meta, plausible=True):
    arr = np.asarray(val, dtype=float)
    unit = meta["unit"]
    kind = meta["kind"]
    if kind == "restitution":
        if not np.all(np.isfinite(arr)) or np.any(arr < 0.0) or np.any(arr >= 1.0):
            bad = arr[~(np.isfinite(arr) & (arr >= 0.0) & (arr < 1.0))].flat[0] if arr.ndim else val
            raise ParameterError(f"{name}: value {bad!r} must lie in [0, 1) ({meta['description']})")
        return
    if kind == "stroke":
        if arr.ndim == 0 and arr == np.inf:                 # inf: no stop
            return
        if arr.ndim:
            arr = arr[np.isfinite(arr) | (arr != np.inf)]
            if arr.size == 0:
                return
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: value {val!r} is not finite; expected a positive number in {unit}")
    if not np.all(arr > 0):
        bad = float(arr[arr <= 0].flat[0] if arr.ndim else arr)      # a plain float: no numpy repr in the message
        raise ParameterError(f"{name}: value {bad!r} must be positive ({meta['description']}, in {unit})")
    lo, hi = meta["plausible"]
    if kind == "coefficient" and np.any(arr > 1.0):
        raise ParameterError(f"{name}: value {val!r} must lie in (0, 1] ({meta['description']})")
    if kind == "angle" and np.any(arr >= math.pi / 2):
        raise ParameterError(
            f"{name}: value {val!r} rad must lie in (0, pi/2); bare numbers are radians, "
            f"write e.g. '{meta['table_value']} deg'")
    if plausible and kind in ("positive", "stroke") and (np.any(arr < lo) or np.any(arr > hi)):
        bad = float(arr[(arr < lo) | (arr > hi)].flat[0]) if arr.ndim else float(val)
        tu = meta["table_unit"]
        hint = ""
        if tu and tu != unit:
            hint = f"; bare numbers are SI ({unit}): did you mean '{bad:g} {tu}'?"
        raise ParameterError(
            f"{name}: value {bad:g} {unit} is implausible for the {meta['description']} "
            f"(expected {lo:g} to {hi:g} {unit}){hint} Pass allow_implausible=True "
            f"(CLI: --allow-implausible) to use it anyway")


FLOW_ALIAS = "flow"
"""Key of older parameter files read as ``rated_flow``."""


def read_toml(path) -> dict:
    """The contents of a TOML parameter file, as written; one-line :class:`ParameterFileError`
    for a missing, unreadable or malformed file.

    Parameters
    ----------
    path : str or path-like
        The file.
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterFileError(f"parameter file {path!r} does not exist") from None
    except IsADirectoryError:
        raise ParameterFileError(f"parameter file {path!r} is a directory, expected a TOML file") from None
    except PermissionError:
        raise ParameterFileError(f"parameter file {path!r} cannot be read (permission denied)") from None
    except OSError as exc:
        raise ParameterFileError(f"parameter file {path!r} cannot be read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterFileError(f"parameter file {path!r} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ParameterFileError(f"parameter file {path!r} is not valid TOML: not UTF-8 text") from None
    return data


def load_parameter_file(path) -> dict:
    """Read a TOML parameter file; return ``{key: value}`` as written (units not applied).

    The alias ``flow`` is renamed ``rated_flow``.  Raises :class:`ParameterFileError`
    for a missing or malformed file, or one that has both ``flow`` and ``rated_flow``.
    """
    data = read_toml(path)
    path = os.fspath(path)
    if "parameters" in data and isinstance(data["parameters"], dict):
        extra = {k: v for k, v in data.items() if k != "parameters"}
        data = {**data["parameters"], **extra}
    if FLOW_ALIAS in data:
        if "rated_flow" in data:
            raise ParameterFileError(
                f"parameter file {path!r} has both 'flow' and 'rated_flow'; keep only 'rated_flow' "
                f"(the valve's rating, the default flow of every analysis)")
        data["rated_flow"] = data.pop(FLOW_ALIAS)
    data.pop("circuit", None)   # the [circuit] table is read by reliefvalve_lti.circuit.load_circuit
    for key, value in data.items():
        if isinstance(value, dict):
            raise ParameterFileError(f"parameter file {path!r}: key {key!r} is a table, expected a value like '0.8 mm'")
        if not isinstance(value, (int, float, str)) or isinstance(value, bool):
            raise ParameterFileError(f"parameter file {path!r}: key {key!r} has value {value!r}, expected a number or a string like '0.8 mm'")
    return data


def _batch_array(name, values):
    """``values`` of field ``name`` as a float array (SI; a string with a unit, ``"0.8 mm"``, is
    converted as :meth:`ValveParameters.replace` does); a stroke limit None (no stop) becomes inf."""
    a = np.asarray(values, dtype=object)
    stroke = _FIELD_META[name]["kind"] == "stroke"
    if a.dtype == object and any(isinstance(v, str) or (stroke and v is None) for v in a.ravel()):
        unit = _FIELD_META[name]["unit"]
        return np.array([np.inf if v is None else (to_si(name, v, unit) if isinstance(v, str) else v)
                         for v in a.ravel()], dtype=float).reshape(a.shape)
    try:
        return np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: cannot read {values!r:.80} as numbers in {_FIELD_META[name]['unit']}") from None


class ParameterBatch:
    """Many parameter sets at once: every field an array of one common shape (SI).

    Attribute access mirrors :class:`ValveParameters` (``batch.d_r2``, ``batch.A_1``),
    so the vectorised physics accepts either.  ``batch[i]`` is a :class:`ValveParameters`.
    A stroke limit ``y_max`` / ``x_max`` of None (no stop) is stored as ``inf``.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray]):
        missing = set(PARAMETER_NAMES) - set(arrays)
        if missing:
            raise ParameterError(f"ParameterBatch: missing fields {sorted(missing)}")
        given = [_batch_array(n, arrays[n]) for n in PARAMETER_NAMES]
        try:
            bcast = np.broadcast_arrays(*given)
        except ValueError:
            shapes = {n: a.shape for n, a in zip(PARAMETER_NAMES, given) if a.ndim}
            raise ParameterError("ParameterBatch: the arrays do not broadcast to one shape: "
                                 + ", ".join(f"{n} {sh}" for n, sh in shapes.items())) from None
        if bcast[0].size == 0:
            raise ParameterError("ParameterBatch: no designs (the arrays are empty)")
        self._arrays = {n: np.array(a) for n, a in zip(PARAMETER_NAMES, bcast)}
        for n, a in self._arrays.items():
            _check_value(n, a, _FIELD_META[n], plausible=False)
        self.shape = bcast[0].shape if bcast else ()

    @classmethod
    def from_base(cls, base: ValveParameters, **arrays) -> "ParameterBatch":
        for n in arrays:
            resolve_name(n)
        vals = {n: arrays.get(n, getattr(base, n)) for n in PARAMETER_NAMES}
        return cls(vals)

    @classmethod
    def stack(cls, sets: Iterable[ValveParameters]) -> "ParameterBatch":
        sets = list(sets)
        return cls({n: np.array([getattr(s, n) for s in sets]) for n in PARAMETER_NAMES})

    def __getattr__(self, name):
        try:
            return self.__dict__["_arrays"][name]
        except KeyError:
            raise AttributeError(name) from None

    @property
    def A_1(self):
        return np.pi * self.d_1 ** 2 / 4.0

    @property
    def A_2(self):
        return np.pi * self.d_2 ** 2 / 4.0

    @property
    def G_r(self):
        return np.pi * self.d_r2 ** 4 / (128.0 * self.mu * self.l_r2)  # Eq. (6)

    def __len__(self):
        return int(np.prod(self.shape)) if self.shape else 1

    def __getitem__(self, index) -> ValveParameters:
        token = _ALLOW_IMPLAUSIBLE.set(True)
        try:
            return ValveParameters(**{n: float(a[index]) for n, a in self._arrays.items()})
        finally:
            _ALLOW_IMPLAUSIBLE.reset(token)

    def to_dict(self):
        return dict(self._arrays)

    def __repr__(self):
        return f"ParameterBatch(shape={self.shape})"


def resolve_params(params=None):
    """The one way to default a parameter argument: ``None`` means Table 3.

    Parameters
    ----------
    params : ValveParameters, ParameterBatch or None
        A parameter set, a batch of them, or None for :class:`ValveParameters` () (Table 3).

    Returns
    -------
    ValveParameters or ParameterBatch
        ``params`` itself, or the Table 3 set (a list or tuple of parameter sets, which the batch
        functions take, passes through too).

    Raises
    ------
    ParameterError
        For anything else (a file name, a dict): how to make a parameter set.
    """
    if params is None:
        return ValveParameters()
    if isinstance(params, (ValveParameters, ParameterBatch, list, tuple)):
        return params
    hint = ("read the file with ValveParameters.from_toml(path)" if isinstance(params, (str, os.PathLike))
            else "make one with ValveParameters(...) or ValveParameters().replace(name=value)")
    raise ParameterError(f"params: expected a ValveParameters or ParameterBatch, got {type(params).__name__} "
                         f"{params!r:.60}; {hint}")
