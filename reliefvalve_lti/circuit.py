"""The valve in its circuit: a pump, an inlet line and the valve's own inlet chamber.

:class:`Circuit` describes what lies upstream of the valve::

    pump (ideal flow source Q_p) -> source volume V_s -> line (length L, bore d) -> chamber A (V_A) -> valve

The pump is an ideal flow source feeding a pump-side volume ``source_volume``
(``V_s``, default 0: the line starts at the pump's outlet).  The line is a
distributed-parameter hydraulic line (:mod:`reliefvalve_lti.line`); its downstream
end is the valve's inlet chamber A.

With a circuit, ``ValveParameters.V_A`` means the valve's *own* inlet chamber, not
the whole inlet volume: the paper's 1.5 L (Table 3) lumps line, hoses and chamber into
one volume; a circuit puts most of that volume into the line, where it carries waves.
``circuit=None`` everywhere means the isolated valve of the paper (one lumped
``V_A``), with results unchanged.

Wall compliance (hose)
----------------------
Without wall properties the line is a rigid pipe, wave speed ``c = sqrt(E / rho)``
with ``E``, ``rho`` of :class:`~reliefvalve_lti.parameters.ValveParameters`.  With a
wall thickness ``e`` and wall modulus ``E_w`` (a hose or a thin-walled tube) the
effective bulk modulus is the thin-walled (Korteweg) formula

    1 / E_eff = 1 / E + d / (e E_w)

(Wylie & Streeter, *Fluid Transients in Systems*, 1993, Eq. 2.8 with the wall
restraint factor taken as 1), and ``c = sqrt(E_eff / rho)``.  A real hose has a
frequency-dependent, visco-elastic wall; its data-sheet "volumetric expansion" can be
turned into an equivalent ``E_w`` with this formula.

Examples
--------
>>> c = Circuit(line_length="7.46 m", line_diameter="16 mm")
>>> round(float(c.line_volume) * 1e3, 3)     # [L]
1.5
>>> round(float(c.wave_speed()), 1)          # rigid pipe, Table 3 fluid [m/s]
980.0
>>> round(float(Circuit.equal_volume(1.5e-3, line_diameter=16e-3).line_length), 3)
7.46
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from .errors import ParameterError, ParameterFileError
from .parameters import resolve_params
from .units import to_si

__all__ = ["Circuit", "LINE_MODELS", "CIRCUIT_FIELDS", "load_circuit", "circuit_from_mapping"]

LINE_MODELS = ("lossless", "dissipative")
"""Line models: ``"lossless"`` (no friction) or ``"dissipative"`` (laminar frequency-dependent
friction with the linearised turbulent correction, :mod:`reliefvalve_lti.line`)."""


def _f(default, unit, description, kind="positive"):
    return field(default=default, metadata=dict(unit=unit, description=description, kind=kind))


@dataclass(frozen=True)
class Circuit:
    """Pump, source volume and inlet line upstream of the valve (SI).

    Parameters
    ----------
    line_length : float or array_like
        Length of the inlet line ``L`` [m]; an array describes a batch of circuits.
    line_diameter : float or array_like
        Inner diameter (bore) of the line ``d`` [m]. Default 16 mm.
    source_volume : float or array_like
        Pump-side volume ``V_s`` between the pump and the line [m^3]. Default 0.
    wall_thickness : float, optional
        Wall thickness ``e`` [m] of a compliant line (hose); None for a rigid pipe.
    wall_modulus : float, optional
        Young's modulus of the wall ``E_w`` [Pa]; None for a rigid pipe.
    line_model : {"dissipative", "lossless"}
        Line model, default ``"dissipative"``.

    Values may be SI numbers or strings with units (``"16 mm"``, ``"0.5 L"``), as in
    :class:`~reliefvalve_lti.parameters.ValveParameters`.
    """

    line_length: Any = _f(None, "m", "length of the inlet line")
    line_diameter: Any = _f(16e-3, "m", "inner diameter of the inlet line")
    source_volume: Any = _f(0.0, "m**3", "pump-side volume", kind="non-negative")
    wall_thickness: Any = _f(None, "m", "wall thickness of the line", kind="optional")
    wall_modulus: Any = _f(None, "Pa", "Young's modulus of the line wall", kind="optional")
    line_model: str = field(default="dissipative", metadata=dict(unit="", description="line model", kind="choice"))

    def __post_init__(self):
        if self.line_length is None:
            raise ParameterError("line_length: a circuit needs a line length, e.g. '7.5 m'")
        for f in fields(self):
            if f.name == "line_model":
                continue
            val = getattr(self, f.name)
            if val is None and f.metadata["kind"] == "optional":
                continue
            if isinstance(val, str):
                val = to_si(f.name, val, f.metadata["unit"])
            try:
                arr = np.asarray(val, dtype=float)
            except (TypeError, ValueError):
                raise ParameterError(f"{f.name}: expected a number, got {val!r}") from None
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f"{f.name}: value {val!r} is not finite ({f.metadata['description']}, "
                                     f"in {f.metadata['unit']})")
            ok = arr >= 0 if f.metadata["kind"] == "non-negative" else arr > 0
            if not np.all(ok):
                bad = arr[~ok].flat[0] if arr.ndim else float(arr)
                need = ">= 0" if f.metadata["kind"] == "non-negative" else "positive"
                raise ParameterError(f"{f.name}: value {bad!r} must be {need} ({f.metadata['description']}, "
                                     f"in {f.metadata['unit']})")
            object.__setattr__(self, f.name, float(arr) if arr.ndim == 0 else arr)
        if (self.wall_thickness is None) != (self.wall_modulus is None):
            raise ParameterError("wall_thickness, wall_modulus: give both (a hose) or neither (a rigid pipe)")
        if self.line_model not in LINE_MODELS:
            raise ParameterError(f"line_model: {self.line_model!r} is not one of 'lossless', 'dissipative'")

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def equal_volume(cls, volume, *, line_diameter=16e-3, **kw) -> "Circuit":
        """A circuit whose line has the volume ``volume`` [m^3] in a bore ``line_diameter`` [m]."""
        d = to_si("line_diameter", line_diameter, "m") if isinstance(line_diameter, str) else line_diameter
        v = to_si("volume", volume, "m**3") if isinstance(volume, str) else volume
        return cls(line_length=np.asarray(v) / (math.pi * np.asarray(d) ** 2 / 4.0), line_diameter=d, **kw)

    def replace(self, **changes) -> "Circuit":
        """A modified copy (values SI numbers or strings with units)."""
        return dataclasses.replace(self, **changes)

    # -- derived quantities -------------------------------------------------------------------
    @property
    def line_area(self):
        """Flow area of the line ``A = pi d^2 / 4`` [m^2]."""
        return np.pi * np.asarray(self.line_diameter) ** 2 / 4.0

    @property
    def line_volume(self):
        """Volume of the line ``A L`` [m^3]."""
        return self.line_area * np.asarray(self.line_length)

    @property
    def is_hose(self) -> bool:
        """Whether wall properties are given (compliant line)."""
        return self.wall_thickness is not None

    @property
    def shape(self) -> tuple:
        """Broadcast shape of the array-valued fields (``()`` for one circuit)."""
        arrays = [np.asarray(getattr(self, n)) for n in ("line_length", "line_diameter", "source_volume")]
        if self.is_hose:
            arrays += [np.asarray(self.wall_thickness), np.asarray(self.wall_modulus)]
        return np.broadcast_shapes(*[a.shape for a in arrays])

    def effective_bulk_modulus(self, params=None):
        """Effective bulk modulus of fluid and wall ``E_eff`` [Pa].

        ``1/E_eff = 1/E + d/(e E_w)`` for a hose (module docstring), ``E`` for a rigid pipe.
        """
        p = resolve_params(params)
        if not self.is_hose:
            return np.asarray(p.E, dtype=float)
        return 1.0 / (1.0 / np.asarray(p.E) + np.asarray(self.line_diameter)
                      / (np.asarray(self.wall_thickness) * np.asarray(self.wall_modulus)))

    def wave_speed(self, params=None):
        """Wave speed of the lossless line ``c = sqrt(E_eff / rho)`` [m/s]."""
        p = resolve_params(params)
        return np.sqrt(self.effective_bulk_modulus(p) / np.asarray(p.rho))

    def characteristic_impedance(self, params=None):
        """Lossless characteristic impedance ``Z_0 = rho c / A`` [Pa s/m^3]."""
        p = resolve_params(params)
        return np.asarray(p.rho) * self.wave_speed(p) / self.line_area

    def reynolds_number(self, params=None, *, flow):
        """Reynolds number of the mean flow ``Re = 4 rho Q / (pi d mu)`` [-] at ``flow`` [m^3/s]."""
        p = resolve_params(params)
        return 4.0 * np.asarray(p.rho) * np.abs(flow) / (np.pi * np.asarray(self.line_diameter) * np.asarray(p.mu))

    def to_dict(self) -> dict:
        """Fields as ``{name: SI value or None}``, plus the line model."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def describe(self) -> str:
        """One line: length, bore, source volume, wall (SI with display units)."""
        from .units import to_mm
        if self.shape:
            return f"a batch of {int(np.prod(self.shape))} circuits"
        wall = (f", hose wall {to_mm(self.wall_thickness):.3g} mm / {self.wall_modulus / 1e9:.3g} GPa"
                if self.is_hose else ", rigid pipe")
        return (f"line {self.line_length:.4g} m x {to_mm(self.line_diameter):.3g} mm bore ({self.line_model}), "
                f"source volume {self.source_volume * 1e3:.3g} L{wall}")


CIRCUIT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(Circuit))


def circuit_from_mapping(values: Mapping[str, Any], *, source: str | None = None) -> Circuit:
    """A :class:`Circuit` from ``{name: value}`` (values SI numbers or strings with units).

    Unknown keys raise :class:`~reliefvalve_lti.errors.ParameterError` naming the key.
    """
    where = f" in {source}" if source else ""
    unknown = [k for k in values if k not in CIRCUIT_FIELDS]
    if unknown:
        raise ParameterError(f"unknown circuit key {unknown[0]!r}{where}; known keys: {', '.join(CIRCUIT_FIELDS)}")
    converted = {}
    for f in fields(Circuit):
        if f.name not in values:
            continue
        v = values[f.name]
        if f.name == "line_model":
            converted[f.name] = v
        else:
            converted[f.name] = to_si(f"{f.name}{where}", v, f.metadata["unit"])
    return Circuit(**converted)


def load_circuit(path) -> Circuit | None:
    """The ``[circuit]`` table of a TOML parameter file as a :class:`Circuit`, or None without one.

    Example file::

        d_r2 = "0.8 mm"
        [circuit]
        line_length = "7.5 m"
        line_diameter = "16 mm"
        source_volume = "0.1 L"
        line_model = "dissipative"
    """
    import os
    from .parameters import read_toml
    path = os.fspath(path)
    data = read_toml(path)
    table = data.get("circuit")
    if table is None:
        return None
    if not isinstance(table, dict):
        raise ParameterFileError(f"parameter file {path!r}: 'circuit' must be a table ([circuit])")
    return circuit_from_mapping(table, source=path)
