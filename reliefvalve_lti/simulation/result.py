"""The result of one simulated run: :class:`SimulationResult` (traces, metrics, solver statistics)."""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SimulationError
from ..export import write_csv
from ..nonlinear_model import STATE_INDEX
from ..steady_state import operating_point
from .profile import FlowProfile
from ..export import json_ready

__all__ = ["SimulationResult"]

_ORIFICE_INDEX = {"p_s": 0}
"""State layout of the orifice model of ``simulate_line``: the pressure at the line's end."""


@dataclass(frozen=True)
class SimulationResult:
    """A simulated response of the nonlinear model (SI units).

    Attributes
    ----------
    t : ndarray
        Time [s].
    states : ndarray, shape (len(t), n)
        The state at ``t`` (layout of :data:`reliefvalve_lti.linear_model.STATE_NAMES`).
    model : str
        ``"original"`` or ``"contrast"``.
    scenario : str
        ``"step"``, ``"ramp"`` or ``"custom"``.
    t_step : float
        Time of the step (ramp: start) [s], the origin of the time metrics.
    metrics : dict
        ``{name: value}`` in SI (:data:`~reliefvalve_lti.simulation.METRIC_NAMES`,
        definitions in :mod:`reliefvalve_lti.simulation.metrics`).
    solver : dict
        Method, tolerances and statistics (steps, rejections, events, wall time [s]).
    params : ValveParameters
    profile : FlowProfile
        The input; ``flow`` is ``Q(t)`` at ``t`` [m^3/s] (with a circuit: the pump flow ``q_p``).
    pump_pressure : ndarray or None
        With a circuit: the pump-end pressure ``p_1`` at ``t`` [Pa] (read it as :attr:`p_pump`).
    circuit : Circuit or None
        The circuit upstream of the valve (None: the isolated valve).
    final_state : ndarray or None
        The full state at the end of the run [SI]: the valve's states, then (with a circuit)
        the line's modal states; pass it as ``z0`` to continue the run.
    final_seated : (bool, bool) or None
        Seat modes of (main, pilot) at the end of the run (pass as ``seated``).
    line : dict or None
        With a circuit: the modal line used (``order``, ``states``, ``residual_compliance``
        [m^3/Pa], ``flow`` [m^3/s] it is linearised at).

    ``p_s, p_b, p_c`` [Pa], ``x, y`` [m], ``v_x, v_y`` [m/s] are views of ``states``
    (contrast: ``p_b`` is ``p_c``); ``p_inlet`` is ``p_s`` and ``p_pump`` the pump pressure
    (``p_s`` itself without a circuit: the pump then feeds chamber A directly).  The result
    unpacks as ``t, p_s = result``.  ``model="orifice"`` (from
    :func:`~reliefvalve_lti.simulation.simulate_line`) has ``p_s`` only (the pressure at the
    line's end).
    :attr:`LABELS` and :attr:`DISPLAY_UNITS` tell the plots how to show each trace.

    Examples
    --------
    >>> from reliefvalve_lti.simulation import simulate_step
    >>> r = simulate_step(model="contrast", dt_out=1e-3)
    >>> t, p_s = r
    >>> r.to_csv().splitlines()[0]
    't [s],flow [m^3/s],p_s [Pa],p_b [Pa],p_c [Pa],y [m],v_y [m/s],x [m],v_x [m/s]'
    >>> round(float(p_s[-1]) / 1e6, 2)
    23.12
    """

    t: np.ndarray
    states: np.ndarray
    model: str
    scenario: str
    t_step: float
    metrics: dict
    solver: dict
    params: Any = field(repr=False)
    profile: FlowProfile = field(repr=False)
    pump_pressure: Any = field(default=None, repr=False)
    circuit: Any = field(default=None, repr=False)
    final_state: Any = field(default=None, repr=False)
    final_seated: Any = field(default=None, repr=False)
    line: Any = field(default=None, repr=False)

    @functools.cached_property
    def flow(self) -> np.ndarray:
        """The input flow ``Q(t)`` at :attr:`t` [m^3/s]."""
        return self.profile(self.t)

    def _col(self, name):
        index = _ORIFICE_INDEX if self.model == "orifice" else STATE_INDEX[self.model]
        if name not in index:
            raise SimulationError(f"{name}: the {self.model} model has no such trace")
        return self.states[:, index[name]]

    p_s = property(lambda self: self._col("p_s"), doc="Inlet (chamber A) pressure [Pa].")
    p_b = property(lambda self: self._col("p_b"), doc="Chamber B pressure [Pa] (contrast: p_c).")
    p_c = property(lambda self: self._col("p_c"), doc="Chamber C pressure [Pa].")
    y = property(lambda self: self._col("y"), doc="Main poppet opening [m].")
    x = property(lambda self: self._col("x"), doc="Pilot poppet opening [m].")
    v_y = property(lambda self: self._col("v_y"), doc="Main poppet velocity [m/s].")
    v_x = property(lambda self: self._col("v_x"), doc="Pilot poppet velocity [m/s].")
    p_inlet = property(lambda self: self._col("p_s"), doc="Pressure at the valve's inlet, ``p_s`` [Pa].")

    @property
    def p_pump(self) -> np.ndarray:
        """Pump pressure [Pa]: the line's pump-end pressure ``p_1`` with a circuit, else ``p_s``."""
        return self._col("p_s") if self.pump_pressure is None else self.pump_pressure

    def __iter__(self):
        return iter((self.t, self.p_s))

    COLUMNS = ("t", "flow", "p_s", "p_b", "p_c", "y", "v_y", "x", "v_x")
    UNITS = {"t": "s", "flow": "m^3/s", "p_s": "Pa", "p_pump": "Pa", "p_b": "Pa", "p_c": "Pa", "y": "m", "v_y": "m/s",
             "x": "m", "v_x": "m/s"}
    LABELS = {"t": "time $t$", "flow": "flow $Q_p - Q_L$", "p_s": "inlet pressure $p_s$",
              "p_pump": "pump pressure $p_1$",
              "p_b": "chamber B pressure $p_b$", "p_c": "chamber C pressure $p_c$", "y": "main opening $y$",
              "v_y": "main poppet velocity $v_y$", "x": "pilot opening $x$", "v_x": "pilot poppet velocity $v_x$"}
    """Axis labels of the traces (without unit), for the plots."""
    DISPLAY_UNITS = {"t": "ms", "flow": "L/min", "p_s": "MPa", "p_pump": "MPa", "p_b": "MPa", "p_c": "MPa", "y": "mm",
                     "v_y": "m/s", "x": "mm", "v_x": "m/s"}
    """Units the traces are shown in (conversions in :mod:`reliefvalve_lti.units`)."""

    def column_names(self) -> tuple:
        """Names of the traces of :meth:`columns`: :attr:`COLUMNS`, with ``p_pump`` after ``p_s``
        for a run with a circuit (``t, flow, p_s, p_pump`` for the orifice model)."""
        if self.model == "orifice":
            return ("t", "flow", "p_s", "p_pump")
        if self.circuit is None:
            return self.COLUMNS
        return self.COLUMNS[:3] + ("p_pump",) + self.COLUMNS[3:]

    def columns(self) -> dict:
        """``{name: array}`` of the traces (:meth:`column_names`), SI."""
        return {k: (self.t if k == "t" else self.flow if k == "flow" else getattr(self, k))
                for k in self.column_names()}

    @json_ready
    def to_dict(self, traces: bool = True) -> dict:
        """JSON-ready dict: ``model, scenario, t_step, parameters`` (differences from Table 3),
        ``metrics``, ``solver`` and (if ``traces``) ``traces`` ``{name: list}`` and ``units``."""
        d = {"model": self.model, "scenario": self.scenario, "t_step": self.t_step,
             "parameters": {k: v[0] for k, v in self.params.differences().items()},
             "metrics": dict(self.metrics), "solver": dict(self.solver)}
        if self.circuit is not None:
            d["circuit"] = self.circuit.to_dict()
            d["line"] = dict(self.line or {})
        if traces:
            d["units"] = {k: self.UNITS[k] for k in self.column_names()}
            d["traces"] = {k: np.asarray(v).tolist() for k, v in self.columns().items()}
        return d

    def to_csv(self, path=None) -> str:
        """Traces as CSV (header with units); written atomically to ``path`` if given. Returns the text."""
        cols = self.columns()
        return write_csv(path, {f"{k} [{self.UNITS[k]}]": np.asarray(cols[k], dtype=float) for k in cols})

    def plot(self, ax=None, **kwargs):
        """p_s, x, y against time (see :func:`reliefvalve_lti.plotting.timeresp.plot_time_response`).

        Returns ``{quantity: Line2D}`` of the traces drawn.  The orifice model of
        :func:`~reliefvalve_lti.simulation.simulate_line` draws ``p_s``, ``p_pump`` and the flow."""
        from ..plotting.timeresp import plot_time_response
        if self.model == "orifice":
            kwargs.setdefault("quantities", ("p_s", "p_pump", "flow"))
            kwargs.setdefault("mark_metrics", False)
            kwargs.setdefault("title", f"line ended by an orifice: {self.circuit.describe()}")
        return plot_time_response(self, ax=ax, **kwargs)

    def static_deviation(self, flow_min: float | None = None):
        """Largest relative deviation of ``p_s`` from the static curve at the same flow.

        Over the samples where ``Q(t) >= flow_min`` (default half the largest flow) and
        the flow is still rising or held: ``max |p_s - p_static(Q)| / p_static(Q)`` [-],
        with ``p_static`` from :func:`reliefvalve_lti.steady_state.operating_point`.
        """
        q = self.flow
        flow_min = 0.5 * float(np.max(q)) if flow_min is None else flow_min
        sel = (q >= flow_min) & (self.t >= self.t_step)
        if not np.any(sel):
            raise SimulationError(f"static_deviation: no sample has a flow >= {flow_min:g} m^3/s")
        qs = q[sel]
        uq, inv = np.unique(qs, return_inverse=True)
        ps_static = np.asarray(operating_point(self.params, flow=uq, warn=False).p_s)[inv]
        return float(np.max(np.abs(self.p_s[sel] - ps_static) / ps_static))
