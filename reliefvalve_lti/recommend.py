"""The recommended orifice: the largest ``d_r2`` that meets a stated requirement over a flow range.

The paper's rule (Sec. 6): R2 small enough for stability, as large as possible for
speed.  :func:`recommend` scans the worst case over the flows of the smallest damping
ratio (:func:`reliefvalve_lti.batch.evaluate_linear`) and/or of the step-response ripple
(:func:`reliefvalve_lti.batch.nonlinear_metrics`) over a range of diameters, refines
every edge by bisection and re-checks the answer by direct per-design evaluation.

The exact boundary is not something one can drill: a hole comes in a series of sizes
and each is made within a tolerance.  :func:`recommend` therefore also returns an
:class:`OrificeChoice`: the largest *available* size (default the drill series
:func:`drill_series`, 0.05 mm steps over the searched range) whose whole tolerance band
(default +/- :data:`DIAMETER_TOLERANCE` = 0.01 mm) meets the requirement at every
sampled flow, with the margin at the worst point of the band.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .batch import evaluate_linear, nonlinear_metrics
from .errors import ReliefValveError, OperatingPointError
from .export import write_csv
from .lti import auto_levels, bisect
from .parameters import ParameterBatch, resolve_params
from .steady_state import cracking_pressures
from .steady_state import default_flow_range
from .study import D_R2_RANGE
from .units import to_lpm, to_mm, to_mpa, to_si
from .export import json_ready

__all__ = ["recommend", "Recommendation", "OrificeChoice", "drill_series", "DIAMETER_TOLERANCE", "DRILL_STEP",
           "BAND_POINTS"]

DIAMETER_TOLERANCE = 0.01e-3
"""Default manufacturing tolerance of the orifice diameter, +/- [m] (0.01 mm: a reamed or
carefully drilled small hole; an ordinary twist drill of 0.5-2 mm is nearer +/- 0.02 mm)."""

DRILL_STEP = 0.05e-3
"""Step of the default series of available sizes [m] (0.05 mm, the metric fine drill series)."""

BAND_POINTS = 5
"""Diameters evaluated across each tolerance band (ends, centre and quarter points) [-].

The worst-case damping against ``d_r2`` is not monotonic (at Table 3 it rises from
0.2 mm, peaks near 0.6 mm and falls again), so a band's worst point need not be one of
its ends.  Its *kinks* (where the worst flow or the least damped mode changes) are
minima of several smooth curves, which makes them local maxima; an interior minimum
is a smooth one.  Five evenly spaced points (5 um apart for +/- 0.01 mm) bracket it,
and the sampled minimum is then refined by bounded minimisation between its
neighbours, so the band's worst point is found to 1e-9 m.  The ripple (a simulated
quantity) is taken at the sampled points only."""


@dataclass
class Recommendation:
    """The largest ``d_r2`` that meets a stated requirement over a stated flow range.

    Attributes
    ----------
    d_r2 : float or None
        Recommended orifice diameter [m]; None if no diameter in the searched range
        meets the requirement.
    requirement : dict
        ``{"min_damping": Z}`` [-] and/or ``{"max_ripple": R}`` [Pa].
    flow_range : (float, float)
        Flow range [m^3/s]; the requirement is checked at ``flows``.
    flows : ndarray
        The sampled flows [m^3/s] (``n_flows`` evenly spaced, ends included).
    d_r2_range : (float, float)
        Searched range [m].
    margin : dict
        By how much the recommendation meets each requirement, in the requirement's
        unit: ``achieved worst-case damping - Z`` and ``R - achieved worst-case ripple``.
    achieved : dict
        Worst case over the flows at ``d_r2`` of each required metric, and ``worst_flow``.
    above : dict
        The same at ``d_r2_above``, the nearest diameter above found to fail (None when
        the requirement still holds at the top of the range).
    d_r2_above : float or None
        [m]; ``d_r2_above - d_r2 <= tol``.
    limited_by : str
        ``"requirement"`` (the requirement fails just above) or ``"search range"`` (it
        holds up to the top of the searched range) or ``"infeasible"``.
    feasible_intervals : list of (float, float)
        Every interval of ``d_r2`` in the searched range that meets the requirement
        (edges refined by bisection) [m].
    grid : dict
        The coarse scan: ``d_r2`` [m] and the worst case of each required metric.
    verified : bool
        The requirement was re-checked by direct, per-design evaluation (one
        :func:`reliefvalve_lti.linear_model.poles` call per flow) at ``d_r2`` (holds) and
        at ``d_r2_above`` (fails).
    tol : float
        Bisection tolerance on ``d_r2`` reached [m].
    best : dict
        The best worst-case value over the searched range of each required metric, and
        ``d_r2`` [m] where it was found (the coarse scan's best point, refined by bounded
        optimisation for the damping); what one can reach when nothing meets the requirement.
    choice : OrificeChoice or None
        The size to drill: the largest available size whose whole tolerance band meets
        the requirement.
    circuit : Circuit or None
        The circuit of a recommendation for the valve in its circuit (None: the isolated valve).
    line_lengths : ndarray or None
        The line lengths [m] over which the worst case is also taken (with a circuit).
    """

    d_r2: float | None
    requirement: dict
    flow_range: tuple
    flows: np.ndarray
    d_r2_range: tuple
    margin: dict
    achieved: dict
    above: dict | None
    d_r2_above: float | None
    limited_by: str
    feasible_intervals: list
    grid: dict
    verified: bool
    tol: float = 1e-6
    best: dict | None = None
    choice: "OrificeChoice | None" = None
    circuit: Any = None
    line_lengths: Any = None

    @property
    def feasible(self) -> bool:
        """Whether some diameter of the searched range meets the requirement (the exact boundary)."""
        return self.d_r2 is not None

    @property
    def manufacturable(self) -> bool:
        """Whether an available size meets the requirement over its whole tolerance band."""
        return self.choice is not None and self.choice.feasible

    @property
    def units(self) -> dict:
        """SI units of the attributes (``d_r2`` [m], ``flow_range`` [m^3/s], requirements)."""
        return {"d_r2": "m", "flow_range": "m^3/s", "min_damping": "1", "max_ripple": "Pa"}

    def plot(self, ax=None, **kw):
        """Worst-case damping against d_r2 with the requirement and the recommendation marked;
        returns the artists drawn."""
        from .plotting.design import plot_recommendation
        return plot_recommendation(self, ax=ax, **kw)

    @json_ready
    def to_dict(self) -> dict:
        return {"d_r2": self.d_r2, "feasible": self.feasible, "requirement": dict(self.requirement),
                "flow_range": list(self.flow_range), "flows": np.asarray(self.flows).tolist(),
                "d_r2_range": list(self.d_r2_range), "margin": dict(self.margin), "achieved": dict(self.achieved),
                "above": self.above, "d_r2_above": self.d_r2_above, "limited_by": self.limited_by,
                "feasible_intervals": [list(i) for i in self.feasible_intervals],
                "grid": {k: np.asarray(v).tolist() for k, v in self.grid.items()},
                "verified": self.verified, "tol": self.tol, "best": None if self.best is None else dict(self.best),
                "choice": None if self.choice is None else self.choice.to_dict(), "units": self.units,
                **_circuit_dict(self.circuit, self.line_lengths)}

    def to_csv(self, path=None) -> str:
        """The coarse scan as CSV: ``d_r2`` [m] and the worst case of each required metric (SI)."""
        return write_csv(path, {k: np.asarray(v) for k, v in self.grid.items()})

    def summary(self) -> str:
        """One line: the exact boundary (the largest diameter of the search) and its margin
        (shown in mm, L/min, MPa).  The size to drill is :meth:`OrificeChoice.summary`."""
        req = ", ".join(f"min damping >= {v:.4g}" if k == "min_damping" else f"ripple <= {to_mpa(v):.4g} MPa"
                        for k, v in self.requirement.items())
        fr = f"{to_lpm(self.flow_range[0]):.4g}-{to_lpm(self.flow_range[1]):.4g} L/min"
        if not self.feasible:
            extra = ""
            if self.best:
                extra = "; " + _best_text(self.best)
            return (f"no d_r2 in {to_mm(self.d_r2_range[0]):.4g}-{to_mm(self.d_r2_range[1]):.4g} mm meets {req} "
                    f"over {fr}{extra}")
        parts = []
        for k, m in self.margin.items():
            parts.append(f"damping margin {m:+.4g}" if k == "min_damping" else f"ripple margin {to_mpa(m):+.4g} MPa")
        lim = ("the requirement fails just above, at "
               f"{to_mm(self.d_r2_above):.5g} mm" if self.limited_by == "requirement"
               else "the requirement holds up to the top of the searched range")
        return (f"d_r2 = {to_mm(self.d_r2):.5g} mm meets {req} over {fr} ({', '.join(parts)}); {lim}")


def _best_text(best: dict) -> str:
    """'the best worst-case damping is 0.0918, at d_r2 = 0.612 mm' from a ``best`` dict."""
    parts = []
    if "min_damping" in best:
        parts.append(f"the best worst-case damping is {best['min_damping']:.4g}")
    if "ripple" in best:
        parts.append(f"the smallest worst-case ripple is {to_mpa(best['ripple']):.3g} MPa")
    return " and ".join(parts) + f", at d_r2 = {to_mm(best['d_r2']):.3f} mm"


@dataclass
class OrificeChoice:
    """The size to drill: the largest available size whose whole tolerance band meets the
    requirement at every sampled flow.

    Attributes
    ----------
    d_r2 : float or None
        Nominal size [m]; None when no available size meets the requirement over its band.
    tolerance : float
        Manufacturing tolerance, +/- [m].
    sizes : ndarray
        The available sizes considered [m], ascending.
    band_points : int
        Diameters evaluated across each band (then refined, see :data:`BAND_POINTS`).
    worst : dict
        At ``d_r2``: the worst case over the band and the flows of each required metric
        (``min_damping`` [-], ``ripple`` [Pa]).
    worst_d_r2 : float or None
        Diameter in the band where the requirement is closest to failing [m].
    worst_flow : float or None
        Flow at which that happens [m^3/s].
    margin : dict
        ``worst min_damping - Z`` [-] and/or ``R - worst ripple`` [Pa] at the band's worst point.
    next_size : float or None
        The next larger available size [m] (None when ``d_r2`` is the largest), which fails.
    next_worst : dict or None
        Its worst case over its band (the sampled points; a sampled failure is a failure).
    next_worst_d_r2 : float or None
        Where in its band it fails [m].
    best : dict or None
        When no size meets: the best worst-case value of each required metric over the
        sizes and ``d_r2`` [m], the size where it was found.
    requirement : dict
        As :attr:`Recommendation.requirement`.
    """

    d_r2: float | None
    tolerance: float
    sizes: np.ndarray
    band_points: int
    worst: dict
    worst_d_r2: float | None
    worst_flow: float | None
    margin: dict
    next_size: float | None
    next_worst: dict | None
    next_worst_d_r2: float | None
    best: dict | None
    requirement: dict

    @property
    def feasible(self) -> bool:
        return self.d_r2 is not None

    @property
    def band(self) -> tuple | None:
        """``(d_r2 - tolerance, d_r2 + tolerance)`` [m]."""
        return None if self.d_r2 is None else (self.d_r2 - self.tolerance, self.d_r2 + self.tolerance)

    @json_ready
    def to_dict(self) -> dict:
        """SI values, for JSON."""
        return {"d_r2": self.d_r2, "feasible": self.feasible, "tolerance": self.tolerance,
                "sizes": np.asarray(self.sizes).tolist(), "band_points": self.band_points,
                "worst": dict(self.worst), "worst_d_r2": self.worst_d_r2, "worst_flow": self.worst_flow,
                "margin": dict(self.margin), "next_size": self.next_size,
                "next_worst": None if self.next_worst is None else dict(self.next_worst),
                "next_worst_d_r2": self.next_worst_d_r2, "best": None if self.best is None else dict(self.best),
                "requirement": dict(self.requirement)}

    def summary(self) -> str:
        """One line: the size to drill, its band and the margin at the band's worst point."""
        tol = f"+/- {to_mm(self.tolerance):.3g} mm"
        if not self.feasible:
            out = (f"no available size ({len(self.sizes)} sizes, {to_mm(self.sizes[0]):.2f}-"
                   f"{to_mm(self.sizes[-1]):.2f} mm) meets the requirement over its whole tolerance band ({tol})")
            return out + ("; " + _best_text(self.best) if self.best else "")
        parts = []
        if "min_damping" in self.margin:
            parts.append(f"worst damping {self.worst['min_damping']:.5f}, margin {self.margin['min_damping']:+.5f}")
        if "max_ripple" in self.margin:
            rip = self.worst["ripple"]
            parts.append(f"worst ripple {'< 0.001' if rip < 1e3 else format(to_mpa(rip), '.3g')} MPa, margin "
                         f"{to_mpa(self.margin['max_ripple']):+.3g} MPa")
        where = f"at d_r2 = {to_mm(self.worst_d_r2):.3f} mm, {to_lpm(self.worst_flow):.3g} L/min"
        nxt = (f"; the next size, {to_mm(self.next_size):.2f} mm, fails (at {to_mm(self.next_worst_d_r2):.3f} mm)"
               if self.next_size is not None else "; it is the largest available size")
        return f"drill d_r2 = {to_mm(self.d_r2):.2f} mm {tol}: {', '.join(parts)} ({where}){nxt}"


def drill_series(d_r2_range=D_R2_RANGE, *, step: float = DRILL_STEP) -> np.ndarray:
    """The available sizes by default: multiples of ``step`` within ``d_r2_range`` [m].

    Parameters
    ----------
    d_r2_range : (float, float)
        Lowest and highest diameter [m].
    step : float
        Size step [m], default :data:`DRILL_STEP` (0.05 mm).

    Returns
    -------
    ndarray
        Sizes [m], ascending.

    Examples
    --------
    >>> s = drill_series((0.2e-3, 2.0e-3))
    >>> s.size, [round(float(to_mm(v)), 3) for v in (s[0], s[1], s[-1])]
    (37, [0.2, 0.25, 2.0])
    """
    lo, hi = (float(v) for v in d_r2_range)
    k0, k1 = int(np.ceil(lo / step - 1e-9)), int(np.floor(hi / step + 1e-9))
    return np.round(np.arange(k0, k1 + 1) * step, 12)


def _circuit_dict(circuit, line_lengths):
    """``to_dict`` entries of a recommendation for the valve in its circuit (none without one)."""
    if circuit is None:
        return {}
    return {"circuit": circuit.to_dict(),
            "line_lengths": None if line_lengths is None else np.asarray(line_lengths).tolist()}


def _circuits(circuit, line_lengths):
    """The circuits over which the worst case is taken: ``[None]``, ``[circuit]`` or one per length."""
    if circuit is None:
        return [None]
    if line_lengths is None:
        return [circuit]
    return [circuit.replace(line_length=float(v)) for v in np.ravel(line_lengths)]


_LINEAR_CACHE: dict = {}
"""Results of :func:`_worst_linear` for the isolated valve, by their inputs (the recommendations of one
session share their scans and searches); at most ``_LINEAR_CACHE_SIZE`` entries, oldest dropped."""

_LINEAR_CACHE_SIZE = 2048


def _worst_linear(params, d, flows, model="original", circuit=None, line_lengths=None):
    """Worst-case (over flows, and line lengths with a circuit) min damping for each diameter in ``d`` (1-D) [-]."""
    if circuit is None:    # a pure function of its inputs: computed once per session
        key = (params, model, np.asarray(flows, dtype=float).tobytes(), np.asarray(d, dtype=float).tobytes())
        hit = _LINEAR_CACHE.get(key)
        if hit is None:
            hit = _worst_linear_eval(params, d, flows, model, None, None)
            if len(_LINEAR_CACHE) >= _LINEAR_CACHE_SIZE:
                del _LINEAR_CACHE[next(iter(_LINEAR_CACHE))]
            _LINEAR_CACHE[key] = hit
        return hit[0].copy(), hit[1].copy()
    return _worst_linear_eval(params, d, flows, model, circuit, line_lengths)


def _worst_linear_eval(params, d, flows, model, circuit, line_lengths):
    if circuit is not None:
        L = np.ravel(circuit.line_length) if line_lengths is None else np.ravel(line_lengths)
        D, F, LL = np.meshgrid(d, flows, L, indexing="ij")
        res = evaluate_linear(ParameterBatch.from_base(params, d_r2=D), flow=F, model=model,
                              circuit=circuit.replace(line_length=LL))
        res = {k: v.reshape(d.size, -1) for k, v in res.items()}
        F = F.reshape(d.size, -1)
        flows = F[0]
    else:
        D, F = np.meshgrid(d, flows, indexing="ij")
        res = evaluate_linear(ParameterBatch.from_base(params, d_r2=D), flow=F, model=model)
    z = res["min_damping"]
    if not res["main_open"].all():
        bad = F[~res["main_open"]].min()
        raise OperatingPointError(
            f"flow range: at {to_lpm(bad):.4g} L/min the main poppet is seated; the damping requirement needs "
            f"the main stage open (this valve opens its main stage at {to_lpm(cracking_pressures(params).main_flow):.4g} "
            f"L/min)")
    k = np.argmin(z, axis=1)
    return z.min(axis=1), flows[k]


def _worst_ripple(params, d, flows, model, sim_options):
    D, F = np.meshgrid(d, flows, indexing="ij")
    res = nonlinear_metrics(ParameterBatch.from_base(params, d_r2=D), flow=F, model=model, **sim_options)
    r = np.asarray(res["ripple"])
    k = np.argmax(r, axis=1)
    return r.max(axis=1), flows[k]


def recommend(params=None, *, min_damping: float | None = None, max_ripple: float | None = None,
              flow_range=None, n_flows: int = 12, d_r2_range=D_R2_RANGE, n_grid: int = 37, tol: float = 1e-6,
              ripple_flows: int = 3, ripple_tol: float = 1e-5, sim_options: dict | None = None,
              tolerance=DIAMETER_TOLERANCE, sizes=None, band_points: int = BAND_POINTS,
              circuit=None, line_lengths=None) -> Recommendation:
    """The largest orifice diameter ``d_r2`` that meets a requirement over a flow range.

    The paper's rule (Sec. 6): R2 small enough for stability, as large as possible for
    speed.  Requirements: the smallest damping ratio of the full coupled poles is at
    least ``min_damping`` at every sampled flow, and/or the nonlinear step-response
    ripple is at most ``max_ripple`` [Pa] at ``ripple_flows`` flows of the range.

    Method: the worst case over the flows is scanned on ``n_grid`` diameters over
    ``d_r2_range``; the largest diameter that meets the requirement and its failing
    neighbour above bracket the answer, refined by bisection to ``tol`` (``ripple_tol``
    with a ripple requirement).  Every feasible interval's edges are refined the same
    way.  Feasible islands narrower than the scan step can be missed; increase
    ``n_grid`` to look closer.  The result is re-checked by direct per-design
    evaluation (``verified``).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    min_damping : float, optional
        Required smallest damping ratio [-].
    max_ripple : float, optional
        Largest allowed ripple [Pa] (needs the nonlinear simulator).
    flow_range : (float, float), optional
        [m^3/s]; default :func:`~reliefvalve_lti.steady_state.default_flow_range`.
    n_flows : int
        Flows sampled evenly over the range, ends included.
    d_r2_range : (float, float)
        Searched diameters [m].
    n_grid : int
        Diameters of the coarse scan.
    tol : float
        Bisection tolerance on d_r2 [m].
    ripple_flows : int
        Flows of the range at which the ripple requirement is simulated (ends included).
    ripple_tol : float
        Bisection tolerance on d_r2 with a ripple requirement [m].
    sim_options : dict, optional
        Passed to the simulator.
    tolerance : float or str
        Manufacturing tolerance of the diameter, +/- [m] (or a string with a unit,
        ``"0.01 mm"``); default :data:`DIAMETER_TOLERANCE`, 0.01 mm.
    sizes : array_like, optional
        The available sizes [m] (or strings with units); default :func:`drill_series`
        over ``d_r2_range`` (0.05 mm steps).
    band_points : int
        Diameters evaluated across each tolerance band, ends included (then refined),
        default :data:`BAND_POINTS`.
    circuit : Circuit, optional
        Recommend for the valve in its circuit (:class:`reliefvalve_lti.circuit.Circuit`; ``V_A`` is
        the valve's own inlet chamber): the damping is that of the coupled valve + line poles
        (:func:`reliefvalve_lti.batch.evaluate_linear` with ``circuit=``).  The line's own wave
        modes keep small damping ratios (about 0.001-0.003 for a 16 mm line), so a circuit
        requirement is usually ``min_damping=0`` (stable) or a small positive value.  The ripple
        requirement (simulator of the isolated valve) is refused with a circuit.  None (default):
        the isolated valve, results unchanged.
    line_lengths : array_like, optional
        With a circuit: the line lengths [m] over which the worst case is taken as well (every
        flow at every length): "the largest d_r2 stable over a range of line lengths".  Default
        the circuit's own length.

    Returns
    -------
    Recommendation
        The exact boundary (``d_r2``, ``margin``, ...) and, in ``choice``, the size to
        drill: the largest available size whose whole band meets the requirement.

    Examples
    --------
    >>> r = recommend(min_damping=0.1, flow_range=(10 / 60e3, 120 / 60e3))
    >>> r.limited_by, round(to_mm(r.d_r2), 3)
    ('search range', 2.0)
    >>> r = recommend(min_damping=0.107, flow_range=(10 / 60e3, 120 / 60e3))
    >>> round(to_mm(r.d_r2), 4), round(to_mm(r.choice.d_r2), 2), round(to_mm(r.choice.next_size), 2)
    (0.7078, 0.65, 0.7)
    """
    base = resolve_params(params)
    if min_damping is None and max_ripple is None:
        raise ReliefValveError("requirement: give min_damping and/or max_ripple")
    if circuit is None and line_lengths is not None:
        raise ReliefValveError("line_lengths: a range of line lengths needs circuit=Circuit(...)")
    if circuit is not None and max_ripple is not None:
        raise ReliefValveError("max_ripple: the simulator models the isolated valve; with a circuit give "
                               "min_damping only")
    if line_lengths is not None:
        line_lengths = np.atleast_1d(np.asarray(line_lengths, dtype=float)).ravel()
        if line_lengths.size == 0 or not np.all(np.isfinite(line_lengths)) or np.any(line_lengths <= 0):
            raise ReliefValveError(f"line_lengths: {line_lengths.tolist()!r} m must be positive lengths")
    req = {}
    if min_damping is not None:
        if not np.isfinite(min_damping) or not -1.0 <= min_damping <= 1.0:
            raise ReliefValveError(f"min_damping: {min_damping!r} must be a damping ratio between -1 and 1")
        req["min_damping"] = float(min_damping)
    if max_ripple is not None:
        if not np.isfinite(max_ripple) or max_ripple <= 0:
            raise ReliefValveError(f"max_ripple: {max_ripple!r} Pa must be positive")
        req["max_ripple"] = float(max_ripple)
    if flow_range is None:
        flow_range = default_flow_range(base)
    try:
        q_lo, q_hi = (float(v) for v in flow_range)
    except (TypeError, ValueError):
        raise ReliefValveError(f"flow range: expected (low, high) in m^3/s, got {flow_range!r}") from None
    if not (0 < q_lo <= q_hi) or not np.isfinite(q_hi):
        raise ReliefValveError(f"flow range: ({q_lo!r}, {q_hi!r}) m^3/s must satisfy 0 < low <= high")
    d_lo, d_hi = (float(v) for v in d_r2_range)
    if not (0 < d_lo < d_hi):
        raise ReliefValveError(f"d_r2 range: ({d_lo!r}, {d_hi!r}) m must satisfy 0 < low < high")
    flows = np.linspace(q_lo, q_hi, max(int(n_flows), 1)) if q_hi > q_lo else np.array([q_lo])
    sim_options = dict(sim_options or {})
    rflows = np.linspace(q_lo, q_hi, max(int(ripple_flows), 1)) if q_hi > q_lo else np.array([q_lo])

    tol_band, size_list, n_band = _check_sizes(tolerance, sizes, band_points, (d_lo, d_hi))

    def evaluate(d, metrics=("min_damping", "max_ripple")):
        d = np.atleast_1d(np.asarray(d, dtype=float))
        out, slack = {}, []
        if "min_damping" in req and "min_damping" in metrics:
            z, wf = _worst_linear(base, d, flows, circuit=circuit, line_lengths=line_lengths)
            out["min_damping"], out["worst_flow_damping"] = z, wf
            slack.append(z - req["min_damping"])
        if "max_ripple" in req and "max_ripple" in metrics:
            r, wf = _worst_ripple(base, d, rflows, "original", sim_options)
            out["ripple"], out["worst_flow_ripple"] = r, wf
            slack.append((req["max_ripple"] - r) / req["max_ripple"])
        return out, np.min(slack, axis=0)

    if not (isinstance(n_grid, (int, float, np.integer, np.floating)) and float(n_grid).is_integer() and n_grid >= 3):
        raise ReliefValveError(f"n_grid: {n_grid!r} must be a whole number of diameters, at least 3")
    grid = np.linspace(d_lo, d_hi, int(n_grid))
    g_out, g_slack = evaluate(grid)
    ok = g_slack >= 0
    step_tol = ripple_tol if "max_ripple" in req else tol

    # the damping of a few designs costs about what one costs: with the linear requirement alone the
    # bisection evaluates the midpoints of its next few halvings at once (the same midpoints)
    levels = auto_levels(flows.size) if set(req) == {"min_damping"} and circuit is None else 1

    def refine(a, b):
        """Edge between a (meets) and b (fails), returns (meets, fails)."""
        return bisect(lambda d: evaluate(d)[1] >= 0, a, b, n=200, at_lo=True, tol=step_tol, levels=levels)

    intervals = []
    i = 0
    while i < grid.size:
        if ok[i]:
            j = i
            while j + 1 < grid.size and ok[j + 1]:
                j += 1
            lo = grid[i] if i == 0 else refine(grid[i], grid[i - 1])[0]
            hi = grid[j] if j == grid.size - 1 else refine(grid[j], grid[j + 1])[0]
            intervals.append((float(lo), float(hi)))
            i = j + 1
        else:
            i += 1
    grid_out = {"d_r2": grid, **{k: v for k, v in g_out.items() if not k.startswith("worst_flow")}}
    best = _best(evaluate, req, grid, g_out, g_slack)
    choice = _choose(evaluate, req, size_list, tol_band, n_band)
    if not intervals:
        return Recommendation(d_r2=None, requirement=req, flow_range=(q_lo, q_hi), flows=flows,
                              d_r2_range=(d_lo, d_hi), margin={}, achieved={}, above=None, d_r2_above=None,
                              limited_by="infeasible", feasible_intervals=[], grid=grid_out, verified=False,
                              tol=step_tol, best=best, choice=choice, circuit=circuit, line_lengths=line_lengths)
    j = int(np.nonzero(ok)[0][-1])
    if j == grid.size - 1:
        d_rec, d_above, limited = float(grid[-1]), None, "search range"
    else:
        d_rec, d_above = refine(grid[j], grid[j + 1])
        d_rec, d_above, limited = float(d_rec), float(d_above), "requirement"
    rec_out, _ = evaluate(d_rec)
    achieved = {k: float(v[0]) for k, v in rec_out.items()}
    margin = {}
    if "min_damping" in req:
        margin["min_damping"] = achieved["min_damping"] - req["min_damping"]
    if "max_ripple" in req:
        margin["max_ripple"] = req["max_ripple"] - achieved["ripple"]
    above = None
    if d_above is not None:
        ab, _ = evaluate(d_above)
        above = {k: float(v[0]) for k, v in ab.items()}
    verified = _verify(base, d_rec, d_above, flows, req, achieved, above, _circuits(circuit, line_lengths))
    return Recommendation(d_r2=d_rec, requirement=req, flow_range=(q_lo, q_hi), flows=flows,
                          d_r2_range=(d_lo, d_hi), margin=margin, achieved=achieved, above=above,
                          d_r2_above=d_above, limited_by=limited, feasible_intervals=intervals, grid=grid_out,
                          verified=verified, tol=step_tol, best=best, choice=choice, circuit=circuit,
                          line_lengths=line_lengths)


def _check_sizes(tolerance, sizes, band_points, d_r2_range):
    """Validated ``(tolerance [m], sizes [m] ascending, points per band)``."""
    tol = to_si("tolerance", tolerance, "m")
    if not np.isfinite(tol) or tol < 0:
        raise ReliefValveError(f"tolerance: {tolerance!r} must be a diameter tolerance >= 0, e.g. 0.01 mm")
    if sizes is None:
        s = drill_series(d_r2_range)
        if s.size == 0:
            raise ReliefValveError(f"sizes: no multiple of {to_mm(DRILL_STEP):g} mm lies in the d_r2 range "
                                   f"{to_mm(d_r2_range[0]):g}-{to_mm(d_r2_range[1]):g} mm; give sizes")
    else:
        vals = np.ravel(np.asarray(sizes, dtype=object))
        s = np.array([to_si("sizes", v, "m") for v in vals], dtype=float)
        if s.size == 0:
            raise ReliefValveError("sizes: no size given")
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ReliefValveError(f"sizes: every size must be a positive diameter, got {s[~(s > 0)][0]!r} m")
        s = np.unique(s)
    if tol >= s[0]:
        raise ReliefValveError(f"tolerance: +/- {to_mm(tol):g} mm is not smaller than the smallest size "
                               f"{to_mm(s[0]):g} mm")
    try:
        n = int(band_points)
    except (TypeError, ValueError):
        raise ReliefValveError(f"band_points: {band_points!r} is not an integer") from None
    if n < 2:
        raise ReliefValveError(f"band_points: {n} must be at least 2 (the two ends of the band)")
    return float(tol), s, (1 if tol == 0 else n)


def _refine_damping(evaluate, d_pts, z_pts):
    """The band's worst damping: the sampled minimum refined by bounded minimisation between
    its neighbours.  Returns ``(d [m], z [-], worst flow [m^3/s])``."""
    from scipy.optimize import minimize_scalar
    k = int(np.argmin(z_pts))
    d_best, z_best = float(d_pts[k]), float(z_pts[k])
    lo, hi = float(d_pts[max(k - 1, 0)]), float(d_pts[min(k + 1, d_pts.size - 1)])
    if hi > lo:
        res = minimize_scalar(lambda d: float(evaluate(d, ("min_damping",))[0]["min_damping"][0]),
                              bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
        if res.fun < z_best:
            d_best, z_best = float(res.x), float(res.fun)
    wf = float(evaluate(d_best, ("min_damping",))[0]["worst_flow_damping"][0])
    return d_best, z_best, wf


def _best(evaluate, req, grid, g_out, g_slack) -> dict:
    """The best worst-case value over the searched range and where it was found."""
    k = int(np.nanargmax(g_slack))
    d = float(grid[k])
    if set(req) == {"min_damping"}:
        from scipy.optimize import minimize_scalar
        lo, hi = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, grid.size - 1)])
        res = minimize_scalar(lambda x: -float(evaluate(x)[0]["min_damping"][0]), bounds=(lo, hi),
                              method="bounded", options={"xatol": 1e-9})
        if -res.fun > g_out["min_damping"][k]:
            return {"min_damping": float(-res.fun), "d_r2": float(res.x)}
    out = {m: float(g_out[m][k]) for m in ("min_damping", "ripple") if m in g_out}
    out["d_r2"] = d
    return out


def _choose(evaluate, req, sizes, tol, n_band) -> OrificeChoice:
    """The largest size whose whole band [s - tol, s + tol] meets the requirement.

    The sizes are tried from the largest down; the damping of every band is evaluated
    at once, the ripple (a simulation) only for the sizes that pass the damping."""
    offs = np.linspace(-tol, tol, n_band)
    D = sizes[:, None] + offs[None, :]
    lin = None
    if "min_damping" in req:
        lin, _ = evaluate(D.ravel(), ("min_damping",))
        lin = {k: v.reshape(D.shape) for k, v in lin.items()}
    failed = None
    best_i = None
    for i in range(sizes.size - 1, -1, -1):
        worst = {}
        d_w = f_w = None
        if lin is not None:
            z = lin["min_damping"][i]
            d_w, z_w, f_w = float(D[i, np.argmin(z)]), float(np.min(z)), float(lin["worst_flow_damping"][i][np.argmin(z)])
            if z_w >= req["min_damping"]:
                d_w, z_w, f_w = _refine_damping(evaluate, D[i], z)
            worst["min_damping"] = z_w
            slack = z_w - req["min_damping"]
            if best_i is None or slack > best_i[1]:
                best_i = (i, slack, {"min_damping": z_w, "d_r2": float(sizes[i])})
            if slack < 0:
                failed = (i, worst, d_w)
                continue
        if "max_ripple" in req:
            rip, _ = evaluate(D[i], ("max_ripple",))
            r = rip["ripple"]
            kr = int(np.argmax(r))
            worst["ripple"] = float(r[kr])
            r_slack = (req["max_ripple"] - r[kr]) / req["max_ripple"]
            if lin is None and (best_i is None or r_slack > best_i[1]):
                best_i = (i, r_slack, {"ripple": float(r[kr]), "d_r2": float(sizes[i])})
            if lin is None or r_slack < worst["min_damping"] - req["min_damping"]:   # the closer to failing
                d_w, f_w = float(D[i, kr]), float(rip["worst_flow_ripple"][kr])
            if r_slack < 0:
                failed = (i, worst, float(D[i, kr]))
                continue
        margin = {}
        if "min_damping" in req:
            margin["min_damping"] = worst["min_damping"] - req["min_damping"]
        if "max_ripple" in req:
            margin["max_ripple"] = req["max_ripple"] - worst["ripple"]
        nxt = failed if failed is not None and failed[0] == i + 1 else None
        return OrificeChoice(d_r2=float(sizes[i]), tolerance=tol, sizes=sizes, band_points=n_band, worst=worst,
                             worst_d_r2=d_w, worst_flow=f_w, margin=margin,
                             next_size=None if nxt is None else float(sizes[i + 1]),
                             next_worst=None if nxt is None else dict(nxt[1]),
                             next_worst_d_r2=None if nxt is None else nxt[2], best=None, requirement=dict(req))
    return OrificeChoice(d_r2=None, tolerance=tol, sizes=sizes, band_points=n_band, worst={}, worst_d_r2=None,
                         worst_flow=None, margin={}, next_size=None, next_worst=None, next_worst_d_r2=None,
                         best=None if best_i is None else best_i[2], requirement=dict(req))


def _direct_min_damping(params, d, flows, circuits=(None,)):
    """Worst-case damping by the core's per-design route (one ``poles()`` call per flow and circuit)."""
    from .linear_model import poles
    p = params.replace(d_r2=d, allow_implausible=True)
    z = []
    for c in circuits:
        for q in flows:
            pl = poles(p, flow=float(q)) if c is None else poles(p, flow=float(q), circuit=c)
            pl = pl[np.isfinite(pl)]
            z.append(float(np.min(-pl.real / np.abs(pl))))
    return min(z)


def _verify(params, d_rec, d_above, flows, req, achieved, above, circuits=(None,)) -> bool:
    """Re-check the damping requirement per design; the ripple figure is re-used (it is a
    direct evaluation already)."""
    ok = True
    if "min_damping" in req:
        z = _direct_min_damping(params, d_rec, flows, circuits)
        ok &= z >= req["min_damping"] and abs(z - achieved["min_damping"]) <= 1e-9
        if d_above is not None and above is not None and "min_damping" in above:
            za = _direct_min_damping(params, d_above, flows, circuits)
            # above fails on the combined requirement; with damping alone it must fail on damping
            if "max_ripple" not in req:
                ok &= za < req["min_damping"]
    if "max_ripple" in req:
        ok &= achieved["ripple"] <= req["max_ripple"]
        if above is not None and "min_damping" not in req:
            ok &= above["ripple"] > req["max_ripple"]
    return bool(ok)
