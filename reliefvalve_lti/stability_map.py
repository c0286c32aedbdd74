"""Two-parameter stability maps of the valve: linear (poles) and nonlinear (sustained ripple).

Each point of a map is its own design: its own parameter set, its own operating
point (Eqs. 1-7) and its own full coupled linear model (Eqs. 19-27).  The axes are
any two fields of :class:`~reliefvalve_lti.parameters.ValveParameters` or ``"flow"``
(e.g. ``d_r2 x V_A``, ``d_r2 x flow``, ``d_r2 x l_r2``).

Linear view
    ``max_real_part`` = the largest real part of the poles [rad/s] (the valve is
    linearly stable where it is negative; the stability boundary is its zero
    contour) and ``min_damping`` = the smallest damping ratio
    ``zeta = -Re(p) / |p|`` over all poles [-] (a stable real pole counts as 1, an
    unstable one as -1, a pole at the origin as 0).  Points where the main poppet is
    seated have no linear model and hold NaN (``main_open`` False).
Nonlinear view
    ``ripple`` = peak-to-peak of ``p_s`` over the last part of a step response [Pa]
    (the paper's "pressure fluctuation amplitude", Sec. 5.3), from the batch
    simulator of :mod:`reliefvalve_lti.simulation`: a sustained oscillation shows as
    a ripple that does not decay.

The points are evaluated by :mod:`reliefvalve_lti.batch` (the operating points by
vectorised bisection, the state matrices by one lambdified call, the poles by stacked
``numpy.linalg.eigvals``) in fixed chunks run by :func:`reliefvalve_lti.study.run_points`
on local cores or a Dask cluster, optionally resumable from a results file.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .export import write_csv
from .errors import ReliefValveError
from .linear_model import check_model
from .parameters import ValveParameters, resolve_params
from .steady_state import RATED_FLOW, resolve_flow
from .study import (AXIS_FLOW, LINEAR_CHUNK, NONLINEAR_CHUNK, axis_spec, axis_unit, check_circuit_axes,
                    default_axis, grid_points, is_circuit_axis, run_points, study_description)
from .units import from_lpm  # noqa: F401  (used by the docstring example)
from .export import json_ready

__all__ = ["linear_stability_map", "LinearStabilityMap", "nonlinear_stability_map", "NonlinearStabilityMap"]


def _axes(x, y, model, params=None, circuit=None):
    """Validated axes ``(xa, ya)`` of a map; the contrast valve has no R2 to put on an axis, the
    isolated valve no line."""
    xa = axis_spec(default_axis(x, params), "x")
    ya = axis_spec(default_axis(y, params), "y")
    check_circuit_axes([xa[0]], circuit, option="x")
    check_circuit_axes([ya[0]], circuit, option="y")
    if model == "contrast" and {"d_r2", "l_r2"} & {xa[0], ya[0]}:
        raise ReliefValveError("model: the contrast valve has no orifice R2; an axis over d_r2 or l_r2 needs "
                               "model='original'")
    return xa, ya


@dataclass
class LinearStabilityMap:
    """Linear stability over a two-parameter grid (rows: ``y`` values, columns: ``x`` values).

    Attributes
    ----------
    x_name, y_name : str
        Parameter names or ``"flow"``.
    x_values, y_values : ndarray
        Grid values, SI (``flow`` in m^3/s).
    max_real_part : ndarray, shape (len(y), len(x))
        Largest real part of the poles of the full coupled model [rad/s].
    min_damping : ndarray, shape (len(y), len(x))
        Smallest damping ratio over all poles [-].
    least_damped_frequency : ndarray
        ``|p|`` of the least damped pole [rad/s].
    main_open : ndarray of bool
        False where the main poppet is seated (metrics NaN there).
    model : str
    flow : float
        Flow of the map when neither axis is the flow [m^3/s].
    params : ValveParameters
        The base parameter set (all fields not on an axis).
    circuit : Circuit or None
        The base circuit of a map of the valve in its circuit (its fields not on an axis);
        None for the isolated valve.
    """

    x_name: str
    x_values: np.ndarray
    y_name: str
    y_values: np.ndarray
    max_real_part: np.ndarray
    min_damping: np.ndarray
    least_damped_frequency: np.ndarray
    main_open: np.ndarray
    model: str = "original"
    flow: float = RATED_FLOW
    params: ValveParameters = field(default_factory=ValveParameters, repr=False)
    circuit: Any = field(default=None, repr=False)

    @property
    def x_unit(self) -> str:
        """SI unit of the x axis."""
        return axis_unit(self.x_name)

    @property
    def y_unit(self) -> str:
        """SI unit of the y axis."""
        return axis_unit(self.y_name)

    @property
    def stable(self) -> np.ndarray:
        """True where every pole has a negative real part (False where NaN)."""
        with np.errstate(invalid="ignore"):
            return np.asarray(self.max_real_part < 0)

    @property
    def stable_fraction(self) -> float:
        """Fraction of the grid points with the main stage open that are linearly stable."""
        n = int(np.count_nonzero(self.main_open))
        return float(np.count_nonzero(self.stable & self.main_open)) / n if n else float("nan")

    def boundary(self) -> list[tuple[float, float]]:
        """Points ``(x, y)`` of the stability boundary ``max_real_part = 0``, found along each
        row by linear interpolation between neighbouring grid points of opposite sign."""
        pts = []
        for i, yv in enumerate(self.y_values):
            r = self.max_real_part[i]
            for j in range(len(r) - 1):
                a, b = r[j], r[j + 1]
                if np.isfinite(a) and np.isfinite(b) and (a < 0) != (b < 0):
                    t = a / (a - b)
                    pts.append((float(self.x_values[j] + t * (self.x_values[j + 1] - self.x_values[j])), float(yv)))
        return pts

    def plot(self, ax=None, quantity: str = "min_damping", **kw):
        """Draw the map (see :func:`reliefvalve_lti.plotting.design.plot_linear_map`); returns what it drew."""
        from .plotting.design import plot_linear_map
        return plot_linear_map(self, ax=ax, quantity=quantity, **kw)

    @json_ready
    def to_dict(self) -> dict:
        d = {"x_name": self.x_name, "x_values": self.x_values.tolist(), "y_name": self.y_name,
             "y_values": self.y_values.tolist(), "model": self.model, "flow": self.flow,
             "max_real_part": self.max_real_part.tolist(), "min_damping": self.min_damping.tolist(),
             "least_damped_frequency": self.least_damped_frequency.tolist(),
             "main_open": self.main_open.tolist(), "stable_fraction": self.stable_fraction,
             "boundary": self.boundary(), "units": {"x": self.x_unit, "y": self.y_unit,
                                                    "max_real_part": "rad/s", "min_damping": "1",
                                                    "least_damped_frequency": "rad/s"}}
        if self.circuit is not None:
            d["circuit"] = self.circuit.to_dict()
        return d

    def to_csv(self, path=None) -> str:
        """Long-format CSV (one row per point, SI); written atomically to ``path`` if given."""
        Y, X = np.meshgrid(self.y_values, self.x_values, indexing="ij")
        cols = {self.x_name: X, self.y_name: Y, "max_real_part": self.max_real_part,
                "min_damping": self.min_damping, "least_damped_frequency": self.least_damped_frequency,
                "main_open": self.main_open.astype(int)}
        return write_csv(path, cols)


def linear_stability_map(params=None, *, x=("d_r2", None), y=(AXIS_FLOW, None), model: str = "original",
                         flow=None, circuit=None, executor=None, client=None, results_file=None,
                         progress: bool | None = None, chunk_size: int = LINEAR_CHUNK) -> LinearStabilityMap:
    """Linear stability map over two parameters (or a parameter and the flow).

    Parameters
    ----------
    params : ValveParameters, optional
        Base parameter set, default Table 3.
    x, y : (str, array_like)
        Axis name (a parameter or ``"flow"``) and its values (SI numbers or strings with
        units) [SI unit of the axis' parameter].  ``None`` values give the defaults: ``d_r2`` 0.2-2.0 mm and flow 10-120 L/min,
        40 points each.
    model : {"original", "contrast"}
    flow : float, optional
        Flow [m^3/s] when neither axis is the flow; default the operating flow (90 L/min).
    circuit : Circuit, optional
        Map the valve in its circuit (:class:`reliefvalve_lti.circuit.Circuit`): every point is the
        coupled valve + line model (``V_A`` is the valve's own inlet chamber), and the axes may
        also be ``"line_length"`` or ``"line_diameter"`` [m], which replace the circuit's value
        point by point.  None (default): the isolated valve, results unchanged.
    executor, client
        Where to run (:mod:`reliefvalve_lti.parallel`); default all local cores.
    results_file : path-like, optional
        Write finished chunks here; a re-run resumes from it.
    progress : bool, optional
        tqdm progress bar (default: when stderr is a terminal).
    chunk_size : int
        Points per task.

    Returns
    -------
    LinearStabilityMap
        ``.max_real_part`` and ``.min_damping`` of shape ``(len(y), len(x))``.

    Examples
    --------
    >>> m = linear_stability_map(x=("d_r2", [0.2e-3, 0.8e-3]), y=("flow", [from_lpm(90)]), executor="serial")
    >>> m.min_damping.shape, bool(m.stable[0, 1]), bool(m.stable[0, 0])
    ((1, 2), True, False)

    The valve (100 mL inlet chamber) behind a 16 mm line, line length x d_r2:

    >>> from reliefvalve_lti.circuit import Circuit
    >>> c = linear_stability_map(ValveParameters().replace(V_A=100e-6), x=("line_length", [0.5, 5.0]),
    ...                          y=("d_r2", [0.8e-3]), circuit=Circuit(line_length=1.0), executor="serial")
    >>> c.min_damping.shape, c.x_name
    ((1, 2), 'line_length')
    """
    check_model(model)
    base = resolve_params(params)
    flow = resolve_flow(base, flow)
    xa, ya = _axes(x, y, model, params, circuit)
    # a circuit axis on x only: the points run line by line (the slow axis), so that each chunk holds
    # its own lines (computed once, in parallel, each chunk with the modal order its lines need)
    by_line = circuit is not None and is_circuit_axis(xa[0]) and not is_circuit_axis(ya[0])
    axes = [xa, ya] if by_line else [ya, xa]
    fields, flows, shape = grid_points(base, axes, flow=flow)
    extra = None if circuit is None else {"circuit": circuit.to_dict()}
    study = study_description("linear_stability_map", base, axes, flow=flow, model=model, extra=extra)
    res = run_points(base, fields=fields, flows=flows, task="linear", model=model, executor=executor, client=client,
                     results_file=results_file, study=study, progress=progress, desc="linear stability map",
                     chunk_size=chunk_size, options=extra)
    r = {k: (np.ascontiguousarray(v.reshape(shape).T) if by_line else v.reshape(shape)) for k, v in res.items()}
    return LinearStabilityMap(x_name=xa[0], x_values=xa[1], y_name=ya[0], y_values=ya[1],
                              max_real_part=r["max_real_part"], min_damping=r["min_damping"],
                              least_damped_frequency=r["least_damped_frequency"],
                              main_open=r["main_open"].astype(bool), model=model, flow=float(flow), params=base,
                              circuit=circuit)



@dataclass
class NonlinearStabilityMap:
    """Nonlinear counterpart of :class:`LinearStabilityMap`: the step response of every
    design (flow 0 -> Q at 50 ms, Sec. 5.4), simulated with the batch simulator.

    Attributes
    ----------
    ripple : ndarray, shape (len(y), len(x))
        Peak-to-peak ``p_s`` over the final 20 ms [Pa] (the sustained oscillation
        amplitude; a decayed transient leaves ~0).
    sustained : ndarray of bool
        Where the simulator found a sustained oscillation (ripple >= 0.1 % of ``p_s``
        and not decaying within the window).
    oscillation_frequency : ndarray
        Its frequency [rad/s] (NaN where none).
    reach_time, settling_time : ndarray
        [s].
    ok : ndarray of bool
        Where the run completed (NaN metrics elsewhere).
    circuit : Circuit or None
        The base circuit of a map of the valve in its circuit (its fields not on an axis);
        None for the isolated valve.
    dominant_frequency : ndarray or None
        Spectral peak of ``p_s`` over the final window [rad/s] (NaN without ripple; also
        defined for a decaying oscillation).
    chatter : ndarray of bool or None
        Where a poppet chatters: it hits its seat at least 3 times in the final window while
        ``p_s`` oscillates (the ``chatter`` metric of :mod:`reliefvalve_lti.simulation`).
    pilot_seat_impacts, main_seat_impacts : ndarray or None
        Seat impacts of each poppet over the run [count].
    """

    x_name: str
    x_values: np.ndarray
    y_name: str
    y_values: np.ndarray
    ripple: np.ndarray
    oscillation_frequency: np.ndarray
    reach_time: np.ndarray
    settling_time: np.ndarray
    ok: np.ndarray
    model: str = "original"
    flow: float = RATED_FLOW
    params: ValveParameters = field(default_factory=ValveParameters, repr=False)
    circuit: Any = field(default=None, repr=False)
    dominant_frequency: np.ndarray | None = field(default=None, repr=False)
    chatter: np.ndarray | None = field(default=None, repr=False)
    pilot_seat_impacts: np.ndarray | None = field(default=None, repr=False)
    main_seat_impacts: np.ndarray | None = field(default=None, repr=False)

    @property
    def x_unit(self) -> str:
        """SI unit of the x axis."""
        return axis_unit(self.x_name)

    @property
    def y_unit(self) -> str:
        """SI unit of the y axis."""
        return axis_unit(self.y_name)

    @property
    def chatter_fraction(self) -> float:
        """Fraction of the completed runs that chatter [-] (NaN when the map holds no chatter flags)."""
        if self.chatter is None or not np.any(self.ok):
            return math.nan
        return float(np.mean(self.chatter[self.ok]))

    def _extra(self) -> dict:
        """The optional arrays that are present: ``{name: (array, SI unit)}``."""
        extra = {"dominant_frequency": (self.dominant_frequency, "rad/s"), "chatter": (self.chatter, "1"),
                 "pilot_seat_impacts": (self.pilot_seat_impacts, "count"),
                 "main_seat_impacts": (self.main_seat_impacts, "count")}
        return {k: v for k, v in extra.items() if v[0] is not None}

    @property
    def sustained(self) -> np.ndarray:
        return np.isfinite(self.oscillation_frequency)

    @property
    def main_open(self) -> np.ndarray:
        """All points are simulated (the nonlinear model needs no open main stage)."""
        return np.ones(self.ripple.shape, dtype=bool)

    def plot(self, ax=None, **kw):
        """Draw the ripple map (see :func:`reliefvalve_lti.plotting.design.plot_nonlinear_map`); returns what it drew."""
        from .plotting.design import plot_nonlinear_map
        return plot_nonlinear_map(self, ax=ax, **kw)

    @json_ready
    def to_dict(self) -> dict:
        d = {"x_name": self.x_name, "x_values": self.x_values.tolist(), "y_name": self.y_name,
             "y_values": self.y_values.tolist(), "model": self.model, "flow": self.flow,
             "ripple": self.ripple.tolist(), "sustained": self.sustained.tolist(),
             "oscillation_frequency": self.oscillation_frequency.tolist(),
             "reach_time": self.reach_time.tolist(), "settling_time": self.settling_time.tolist(),
             "ok": self.ok.tolist(),
             "units": {"x": self.x_unit, "y": self.y_unit, "ripple": "Pa",
                       "oscillation_frequency": "rad/s", "reach_time": "s", "settling_time": "s"}}
        for k, (v, unit) in self._extra().items():
            d[k] = np.asarray(v, dtype=float).tolist()
            d["units"][k] = unit
        if self.circuit is not None:
            d["circuit"] = self.circuit.to_dict()
        return d

    def to_csv(self, path=None) -> str:
        """Long-format CSV (one row per point, SI)."""
        Y, X = np.meshgrid(self.y_values, self.x_values, indexing="ij")
        cols = {self.x_name: X, self.y_name: Y, "ripple": self.ripple, "sustained": self.sustained.astype(int),
                "oscillation_frequency": self.oscillation_frequency, "reach_time": self.reach_time,
                "settling_time": self.settling_time, "ok": self.ok.astype(int)}
        cols.update({k: np.asarray(v, dtype=float) for k, (v, _) in self._extra().items()})
        return write_csv(path, cols)


def nonlinear_stability_map(params=None, *, x=("d_r2", None), y=(AXIS_FLOW, None), model: str = "original",
                            flow=None, t_end: float | None = None, sim_options: dict | None = None, circuit=None,
                            executor=None, client=None, results_file=None, progress: bool | None = None,
                            chunk_size: int = NONLINEAR_CHUNK) -> NonlinearStabilityMap:
    """Nonlinear stability map: the sustained ripple of the step response over two parameters.

    Same axes and options as :func:`linear_stability_map`; every point is simulated by
    :func:`reliefvalve_lti.batch.nonlinear_metrics` (step 0 -> Q at 50 ms, long enough
    for chamber A to charge unless ``t_end`` [s] is given).  The compiled simulator
    already uses every core, so local worker threads take turns; a Dask cluster with
    several machines runs chunks side by side.

    Parameters
    ----------
    params : ValveParameters, optional
        Base parameter set, default Table 3.
    x, y : (str, array_like)
        Axes, as :func:`linear_stability_map` [SI unit of the axis' parameter].
    model : {"original", "contrast"}
    flow : float, optional
        Final flow of the step [m^3/s] when neither axis is the flow; default the operating flow.
    t_end : float, optional
        End time of every run [s] (default per design, :func:`reliefvalve_lti.batch.simulation_end_time`).
    sim_options : dict, optional
        Passed to the simulator (with a circuit also ``line_order``, ``line_band``, ``line_tol``).
    circuit : Circuit, optional
        Simulate every point with the valve fed through its circuit
        (:class:`reliefvalve_lti.circuit.Circuit`; the flow is the pump's, ``V_A`` the valve's
        own chamber, see :func:`reliefvalve_lti.simulation.simulate_batch`); an axis may then
        also be ``"line_length"`` or ``"line_diameter"`` [m], which replace the circuit's value.
        The default end time counts the line's volume
        (:func:`reliefvalve_lti.batch.simulation_end_time`).  None (default): the isolated valve.
    executor, client, results_file, progress, chunk_size
        As :func:`linear_stability_map`.

    Returns
    -------
    NonlinearStabilityMap
        ``.ripple`` [Pa] of shape ``(len(y), len(x))``.
    """
    check_model(model)
    base = resolve_params(params)
    flow = resolve_flow(base, flow)
    xa, ya = _axes(x, y, model, params, circuit)
    fields, flows, shape = grid_points(base, [ya, xa], flow=flow)
    options = {"t_end": t_end, "sim_options": dict(sim_options or {})}
    extra = None
    if circuit is not None:
        extra = {"circuit": circuit.to_dict()}
        options.update(extra)
    study = study_description("nonlinear_stability_map", base, [ya, xa], flow=flow, model=model, extra=extra)
    res = run_points(base, fields=fields, flows=flows, task="nonlinear", model=model, options=options,
                     executor=executor, client=client, results_file=results_file, study=study, progress=progress,
                     desc="nonlinear stability map", chunk_size=chunk_size)
    r = {k: v.reshape(shape) for k, v in res.items()}
    return NonlinearStabilityMap(x_name=xa[0], x_values=xa[1], y_name=ya[0], y_values=ya[1], ripple=r["ripple"],
                                 oscillation_frequency=r["oscillation_frequency"], reach_time=r["reach_time"],
                                 settling_time=r["settling_time"], ok=r["sim_ok"].astype(bool), model=model,
                                 flow=float(flow), params=base, circuit=circuit,
                                 dominant_frequency=r["dominant_frequency"], chatter=r["chatter"] == 1.0,
                                 pilot_seat_impacts=r["pilot_seat_impacts"], main_seat_impacts=r["main_seat_impacts"])
