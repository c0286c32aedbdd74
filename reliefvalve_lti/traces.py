"""Measured traces: reading rig recordings (CSV with units in the header) into SI arrays.

A trace file is CSV text whose first non-comment line names each column with its unit
in brackets, for example::

    # rig 3, 0 -> 90 L/min step, 10 kHz
    t [s],Q [L/min],p_s [MPa],x [mm],y [mm]
    0.0,0.0,0.0,0.0,0.0
    ...

Lines starting with ``#`` are comments.  The column names are the toolkit's symbols:
``t`` (time, required), ``Q`` (the flow ``Q_p - Q_L`` into chamber A, optional; ``flow``
is accepted as a synonym) and at least one measured channel of :data:`CHANNELS`
(``p_s, p_b, p_c, x, y``).  Any unit pint knows may be used (``ms``, ``bar``, ``psi``,
``um``, ``gal/min``...); units are parsed by :func:`reliefvalve_lti.units.to_si`, never
evaluated.  Every bad file raises a one-line :class:`TraceError` (or
:class:`~reliefvalve_lti.errors.UnitError` for a unit) that names the file, the line and
the culprit; the CLI turns it into exit status 2.

When the trace has a flow column, :meth:`Trace.flow_profile` turns the sampled flow into
the piecewise-linear :class:`~reliefvalve_lti.simulation.FlowProfile` that drives the
simulation (:func:`flow_profile_from_samples`: the samples are thinned to the knots
needed to follow them within a tolerance, because the solvers never step across a knot).
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field

import numpy as np

from .errors import ReliefValveError, UnitError
from .export import write_csv
from .units import to_si, to_mpa, to_mm, to_lpm

__all__ = ["read_trace", "Trace", "TraceError", "CHANNELS", "flow_profile_from_samples"]

CHANNELS = ("p_s", "p_b", "p_c", "x", "y")
"""Measured channels a trace may hold (the simulator's outputs of the same names)."""

SI_UNITS = {"t": "s", "Q": "m**3/s", "p_s": "Pa", "p_b": "Pa", "p_c": "Pa", "x": "m", "y": "m"}
"""SI unit of every column a trace may hold."""

_SYNONYMS = {"flow": "Q", "time": "t"}

_DISPLAY = {  # name -> (label, display unit, SI -> display)
    "t": ("time $t$", "s", lambda v: v),
    "Q": ("flow $Q_p - Q_L$", "L/min", to_lpm),
    "p_s": ("inlet pressure $p_s$", "MPa", to_mpa),
    "p_b": ("chamber B pressure $p_b$", "MPa", to_mpa),
    "p_c": ("chamber C pressure $p_c$", "MPa", to_mpa),
    "x": ("pilot opening $x$", "mm", to_mm),
    "y": ("main opening $y$", "mm", to_mm),
}

_HEADER_CELL = re.compile(r"^\s*(?P<name>[^\[\]]*?)\s*\[(?P<unit>[^\[\]]*)\]\s*$")


class TraceError(ReliefValveError):
    """A trace file is missing, unreadable or malformed (the message names the file and line)."""


@dataclass(frozen=True)
class Trace:
    """A measured (or synthetic) response, SI units.

    Attributes
    ----------
    t : ndarray
        Sample times [s], strictly increasing.
    channels : dict
        ``{name: ndarray}`` of the measured channels (names from :data:`CHANNELS`) [Pa, m].
    flow : ndarray or None
        The flow ``Q_p - Q_L`` at ``t`` [m^3/s], when the file has a flow column.
    units : dict
        The unit each column was written in (as in the file header), for display.
    source : str
        The file the trace was read from, or a description.
    """

    t: np.ndarray
    channels: dict
    flow: np.ndarray | None = None
    units: dict = field(default_factory=dict)
    source: str = ""

    def __post_init__(self):
        t = np.asarray(self.t, float)
        if t.ndim != 1 or len(t) < 4:
            raise TraceError(f"trace {self.source}: time must be a 1-D array of >= 4 samples")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise TraceError(f"trace {self.source}: time must be finite and strictly increasing")
        if not self.channels:
            raise TraceError(f"trace {self.source}: no measured channel; expected one of {', '.join(CHANNELS)}")
        chans = {}
        for k, v in self.channels.items():
            if k not in CHANNELS:
                raise TraceError(f"trace {self.source}: unknown channel {k!r}; expected one of {', '.join(CHANNELS)}")
            a = np.asarray(v, float)
            if a.shape != t.shape or not np.all(np.isfinite(a)):
                raise TraceError(f"trace {self.source}: channel {k!r} must hold {len(t)} finite samples")
            chans[k] = a
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "channels", chans)
        if self.flow is not None:
            q = np.asarray(self.flow, float)
            if q.shape != t.shape or not np.all(np.isfinite(q)):
                raise TraceError(f"trace {self.source}: flow must hold {len(t)} finite samples")
            object.__setattr__(self, "flow", q)

    # -- access ---------------------------------------------------------------------------------
    @property
    def names(self) -> tuple:
        """Names of the measured channels, in file order."""
        return tuple(self.channels)

    def __getitem__(self, name) -> np.ndarray:
        return self.channels[name]

    def __iter__(self):
        """Unpacks as ``t, channels = trace``."""
        return iter((self.t, self.channels))

    def __len__(self):
        return len(self.t)

    @staticmethod
    def display(name: str):
        """``(label, unit, convert)`` for showing column ``name`` (``convert`` maps SI to ``unit``)."""
        return _DISPLAY[name]

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_simulation(cls, result, channels=("p_s",), *, every: int = 1, noise: float = 0.0, seed=None,
                        with_flow: bool = False, source: str = "simulation") -> "Trace":
        """A synthetic trace sampled from a simulated response.

        Parameters
        ----------
        result : SimulationResult
            Any object with ``t``, the channel attributes and (for ``with_flow``) ``flow``.
        channels : sequence of str
            Channels to keep (from :data:`CHANNELS`).
        every : int
            Keep every ``every``-th sample.
        noise : float
            Standard deviation of the added Gaussian noise, relative to each channel's
            largest absolute value [-] (0.005 is "0.5 % noise").
        seed : int or numpy Generator, optional
            Random source of the noise.
        with_flow : bool
            Also store the input flow (so the trace drives its own simulation).
        """
        rng = np.random.default_rng(seed)
        sl = slice(None, None, max(1, int(every)))
        t = np.asarray(result.t)[sl]
        chans = {}
        for c in channels:
            v = np.asarray(getattr(result, c), float)[sl]
            chans[c] = v + (noise * np.max(np.abs(v)) * rng.standard_normal(len(v)) if noise else 0.0)
        flow = np.asarray(result.flow)[sl] if with_flow else None
        return cls(t=t, channels=chans, flow=flow, source=source)

    # -- output -----------------------------------------------------------------------------------
    def to_csv(self, path=None) -> str:
        """The trace as CSV in SI units (``t [s]``, ``Q [m^3/s]``, ``p_s [Pa]``...), readable by
        :func:`read_trace`; written atomically when ``path`` is given.  Returns the text."""
        cols = {"t [s]": self.t}
        if self.flow is not None:
            cols["Q [m^3/s]"] = self.flow
        for k, v in self.channels.items():
            cols[f"{k} [{SI_UNITS[k]}]"] = v
        return write_csv(path, cols)

    def flow_profile(self, *, rtol: float = 1e-3):
        """The flow column as a :class:`~reliefvalve_lti.simulation.FlowProfile` [m^3/s]
        (see :func:`flow_profile_from_samples`); raises :class:`TraceError` without one."""
        if self.flow is None:
            raise TraceError(f"trace {self.source}: has no flow column (Q [L/min]); give the scenario explicitly")
        return flow_profile_from_samples(self.t, self.flow, rtol=rtol)

    def plot(self, ax=None, **kw):
        """The measured channels against time, one panel each
        (:func:`reliefvalve_lti.plotting.calibration.plot_trace`); returns ``{name: Line2D}``."""
        from .plotting.calibration import plot_trace
        return plot_trace(self, ax=ax, **kw)


def flow_profile_from_samples(t, q, *, rtol: float = 1e-3):
    """A piecewise-linear :class:`~reliefvalve_lti.simulation.FlowProfile` through sampled flows.

    The samples are thinned (Ramer-Douglas-Peucker) to the fewest knots whose
    linear interpolation stays within ``rtol * max|q|`` of every sample, because the
    solvers restart at every knot; a step recorded between two samples becomes a
    ramp over that sample interval.  Negative samples (meter offset or noise around
    zero flow) are clipped to zero, since the model's flow into chamber A is
    ``Q >= 0``.  The profile starts at ``t = 0``: when the samples start later, the
    first sample's flow is held from 0.

    Parameters
    ----------
    t : array_like
        Sample times [s], strictly increasing, ``t[0] >= 0``.
    q : array_like
        Flow at ``t`` [m^3/s].
    rtol : float
        Tolerance of the thinning, relative to the largest flow [-].

    Returns
    -------
    FlowProfile

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 0.1, 1001)
    >>> prof = flow_profile_from_samples(t, np.where(t < 0.05, 0.0, 1.5e-3))
    >>> len(prof.times), [round(v * 1e3, 2) for v in prof.flows]
    (4, [0.0, 0.0, 1.5, 1.5])
    """
    from .simulation import FlowProfile
    t = np.asarray(t, float)
    q = np.clip(np.asarray(q, float), 0.0, None)
    if t.ndim != 1 or t.shape != q.shape or len(t) < 2:
        raise TraceError("flow samples: t and q must be 1-D arrays of equal length >= 2")
    if t[0] < 0:
        raise TraceError(f"flow samples: the first time {t[0]:g} s is negative; the simulation starts at t = 0")
    tol = rtol * max(float(np.max(np.abs(q))), 1e-300)
    keep = _rdp(t, q, tol)
    tk, qk = t[keep], q[keep]
    if tk[0] > 0:
        tk, qk = np.concatenate([[0.0], tk]), np.concatenate([[qk[0]], qk])
    return FlowProfile(times=tuple(float(v) for v in tk), flows=tuple(float(v) for v in qk))


def _rdp(t, q, tol):
    """Indices kept by Ramer-Douglas-Peucker on the polyline ``(t, q)`` (vertical distance)."""
    keep = np.zeros(len(t), bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(t) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        seg = slice(a + 1, b)
        line = q[a] + (q[b] - q[a]) * (t[seg] - t[a]) / (t[b] - t[a])
        err = np.abs(q[seg] - line)
        k = int(np.argmax(err))
        if err[k] > tol:
            m = a + 1 + k
            keep[m] = True
            stack += [(a, m), (m, b)]
    return np.nonzero(keep)[0]


# -------------------------------------------------------------------------------------------
# reading
# -------------------------------------------------------------------------------------------
def read_trace(path) -> Trace:
    """Read a measured trace from a CSV file with units in the header (see the module docstring).

    Parameters
    ----------
    path : str or path-like
        The CSV file.

    Returns
    -------
    Trace
        Times [s], channels [Pa, m] and flow [m^3/s] in SI.

    Raises
    ------
    TraceError
        Missing or unreadable file; no header; a header cell without ``[unit]``; an
        unknown or repeated column; no time column or no measured channel; a line with
        the wrong number of fields, a cell that is not a number, NaN or empty; time not
        strictly increasing; fewer than 4 samples.
    UnitError
        An unknown unit, or a unit of the wrong dimension for its column.

    Examples
    --------
    >>> import os, tempfile
    >>> text = "t [ms],p_s [bar]\\n0,0\\n1,10\\n2,20\\n3,30\\n"
    >>> with tempfile.TemporaryDirectory() as d:
    ...     fn = os.path.join(d, "trace.csv")
    ...     _ = open(fn, "w").write(text)
    ...     tr = read_trace(fn)
    >>> float(tr.t[-1]), float(tr["p_s"][-1])
    (0.003, 3000000.0)
    """
    name = os.fspath(path)
    try:
        with open(name, encoding="utf-8-sig", newline="") as fh:      # -sig: a spreadsheet's BOM
            text = fh.read()
    except FileNotFoundError:
        raise TraceError(f"trace file {name!r} does not exist") from None
    except IsADirectoryError:
        raise TraceError(f"trace file {name!r} is a directory, expected a CSV file") from None
    except PermissionError:
        raise TraceError(f"trace file {name!r} cannot be read (permission denied)") from None
    except UnicodeDecodeError:
        raise TraceError(f"trace file {name!r} is not UTF-8 text") from None
    return _parse(text, name)


def _parse(text, name):
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        rows.append((lineno, next(csv.reader(io.StringIO(line)))))
    if not rows:
        raise TraceError(f"trace file {name!r} is empty; expected a header like 't [s],p_s [MPa]'")
    hline, header = rows[0]
    if len(header) == 1 and any(d in header[0] for d in ";\t"):
        raise TraceError(f"{name}, line {hline}: the header {header[0].strip()!r} is not comma separated; "
                         f"expected e.g. 't [s],p_s [MPa]'")
    cols, factors, units = [], [], {}
    for j, cell in enumerate(header, start=1):
        m = _HEADER_CELL.match(cell)
        if not m or not m.group("name"):
            raise TraceError(f"{name}, line {hline}: column {j} header {cell.strip()!r} has no unit in brackets; "
                             f"expected e.g. 'p_s [MPa]'")
        col = _SYNONYMS.get(m.group("name"), m.group("name"))
        unit = m.group("unit").strip()
        if col not in SI_UNITS:
            raise TraceError(f"{name}, line {hline}: unknown column {m.group('name')!r}; expected t, Q and "
                             f"measured channels {', '.join(CHANNELS)}")
        if col in units:
            raise TraceError(f"{name}, line {hline}: column {col!r} appears twice")
        factors.append(_unit_factor(name, hline, col, unit))
        cols.append(col)
        units[col] = unit
    if "t" not in units:
        raise TraceError(f"{name}, line {hline}: no time column; expected a column 't [s]'")
    if not set(units) & set(CHANNELS):
        raise TraceError(f"{name}, line {hline}: no measured channel; expected at least one of "
                         f"{', '.join(CHANNELS)} (e.g. 'p_s [MPa]')")
    data = np.empty((len(rows) - 1, len(cols)))
    for i, (lineno, cells) in enumerate(rows[1:]):
        if len(cells) != len(cols):
            raise TraceError(f"{name}, line {lineno}: {len(cells)} fields, expected {len(cols)} ({', '.join(cols)})")
        for j, cell in enumerate(cells):
            try:
                v = float(cell)
            except ValueError:
                what = "an empty cell" if not cell.strip() else f"{cell.strip()!r}, not a number"
                raise TraceError(f"{name}, line {lineno}: column {cols[j]!r} holds {what}") from None
            if not math.isfinite(v):
                raise TraceError(f"{name}, line {lineno}: column {cols[j]!r} is {cell.strip()}; every value must "
                                 f"be finite (remove or fill the row)")
            data[i, j] = v * factors[j]
    if len(data) < 4:
        raise TraceError(f"trace file {name!r} has {len(data)} data lines; expected at least 4")
    it = cols.index("t")
    t = data[:, it]
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if len(bad):
        k = int(bad[0]) + 1
        raise TraceError(f"{name}, line {rows[k + 1][0]}: time {t[k]:.9g} s does not increase "
                         f"(previous {t[k - 1]:.9g} s); times must be strictly increasing")
    chans = {c: data[:, j] for j, c in enumerate(cols) if c in CHANNELS}
    flow = data[:, cols.index("Q")] if "Q" in cols else None
    return Trace(t=t, channels=chans, flow=flow, units=units, source=name)


def _unit_factor(name, line, col, unit):
    """SI per unit of ``unit`` for column ``col`` (every unit here is linear: no offset)."""
    if not unit:
        raise TraceError(f"{name}, line {line}: column {col!r} has empty brackets; give its unit, "
                         f"e.g. '{col} [{SI_UNITS[col]}]'")
    try:
        return to_si(col, f"1 {unit}", SI_UNITS[col])
    except UnitError as exc:
        kind = "has the wrong dimension" if "wrong dimension" in str(exc) else "is not a unit pint knows"
        raise UnitError(f"{name}, line {line}: unit {unit!r} of column {col!r} {kind}; "
                        f"expected a unit convertible to {SI_UNITS[col].replace('**', '^')}") from None
    except ReliefValveError:
        raise UnitError(f"{name}, line {line}: unit {unit!r} of column {col!r} cannot be read; "
                        f"expected e.g. '{col} [{SI_UNITS[col].replace('**', '^')}]'") from None
