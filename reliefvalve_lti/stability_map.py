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
    unstable one as -1).  Points where the main poppet is seated have no linear
    model and hold NaN (``main_open`` False).
Nonlinear view
    ``ripple`` = peak-to-peak of ``p_s`` over the last part of a step response [Pa]
    (the paper's "pressure fluctuation amplitude", Sec. 5.3), from the batch
    simulator of :mod:`reliefvalve_lti.simulation`: a sustained oscillation shows as
    a ripple that does not decay.

Evaluation is vectorised (the operating points by vectorised bisection, the state
matrices by one lambdified call, the poles by stacked ``numpy.linalg.eigvals``) and
split into fixed chunks that :func:`reliefvalve_lti.parallel.run_tasks` runs on
local cores or a Dask cluster, optionally resumable from a results file.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .export import write_csv
from .errors import ReliefValveError, ParameterError
from .linear_model import check_model, state_matrices
from .parameters import ValveParameters, ParameterBatch, resolve_name, parameter_info
from .parallel import run_tasks, chunk_slices
from .steady_state import operating_point, RATED_FLOW
from .units import to_si

__all__ = ["linear_stability_map", "LinearStabilityMap", "nonlinear_stability_map", "NonlinearStabilityMap",
           "evaluate_linear", "axis_values", "AXIS_FLOW", "LINEAR_CHUNK", "axis_unit"]

AXIS_FLOW = "flow"
"""Name of the flow axis of a map (``Q_p - Q_L`` [m^3/s])."""

LINEAR_CHUNK = 2500
"""Design points per task of a linear study (fixed, so results do not depend on the workers)."""


# -- point evaluation ------------------------------------------------------------------------
STATIC_FIELDS = ("k_1", "k_2", "x_0", "y_0", "d_1", "d_2", "alpha", "beta", "d_r1", "C_r1", "C_d1", "C_d2",
                 "C_v1", "C_v2", "rho")
"""Fields that enter the static Eqs. (1)-(7).  The others (``d_r2, l_r2``: R2 carries no
flow in steady state; ``V_A, V_B, V_C, E``: compressibility; ``m_1, m_2`` ... damping
fields) act only on the dynamics, so designs that differ only in them share one
operating point.
``tests/test_stability_map.py`` checks that changing any other field leaves the
operating point unchanged."""


def _static_operating_point(p, flow, shape):
    """Operating points of many designs, solved once per distinct static design (1-D, C order)."""
    q = np.broadcast_to(np.asarray(flow, dtype=float), shape).ravel()
    if not isinstance(p, ParameterBatch):
        uq, inv = np.unique(q, return_inverse=True)
        op = operating_point(p, uq, warn=False)
        sub_p = p
    else:
        cols = [np.broadcast_to(getattr(p, n), shape).ravel() for n in STATIC_FIELDS]
        cols = [c for c in cols if c.size and np.ptp(c) > 0] + [q]
        key = np.column_stack(cols)
        ukey, inv = np.unique(key, axis=0, return_inverse=True)
        inv = np.ravel(inv)
        first = np.zeros(ukey.shape[0], dtype=int)
        first[inv[::-1]] = np.arange(inv.size)[::-1]               # first point of every distinct design
        arrays = {n: np.broadcast_to(a, shape).ravel()[first] for n, a in p.to_dict().items()}
        sub_p = ParameterBatch(arrays)
        op = operating_point(sub_p, q[first], warn=False)
    vals = {}
    for name in ("flow", "p_s", "p_b", "p_c", "x", "y", "Q_x", "Q_y", "Q_r1", "Q_r2", "main_open", "pilot_open"):
        vals[name] = np.atleast_1d(np.asarray(getattr(op, name)))[np.ravel(inv)]
    return type(op)(params=None, **vals)


def evaluate_linear(params=None, flow=RATED_FLOW, model: str = "original") -> dict:
    """Linear stability metrics of many designs at once, each at its own operating point.

    The operating point (Eqs. 1-7) is solved once per distinct *static* design
    (:data:`STATIC_FIELDS` and flow), the state matrices (Eqs. 19-27) and the poles for
    every design.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3; a batch evaluates every set.
    flow : float or array_like
        Flow ``Q_p - Q_L`` [m^3/s], broadcast against the batch.
    model : {"original", "contrast"}

    Returns
    -------
    dict of ndarray, broadcast shape of ``params`` and ``flow``
        ``max_real_part`` [rad/s], ``min_damping`` [-], ``least_damped_frequency``
        (``|p|`` of the least damped pole [rad/s]) and ``main_open`` (bool).  Where the
        main poppet is seated the metrics are NaN.
    """
    check_model(model)
    p = ValveParameters() if params is None else params
    q = np.asarray(flow, dtype=float)
    if not np.all(np.isfinite(q)) or np.any(q <= 0):
        operating_point(p, q, warn=False)                      # raises the toolkit's OperatingPointError
    shape = np.broadcast_shapes(np.shape(q), p.shape if isinstance(p, ParameterBatch) else ())
    op = _static_operating_point(p, q, shape)
    open_ = np.asarray(op.main_open, dtype=bool)
    n = open_.size
    out = {k: np.full(n, np.nan) for k in ("max_real_part", "min_damping", "least_damped_frequency")}
    out["main_open"] = open_.copy()
    if open_.any():
        if isinstance(p, ParameterBatch):
            flat_p = ParameterBatch({k: np.broadcast_to(a, shape).ravel() for k, a in p.to_dict().items()})
        else:
            flat_p = p
        if open_.all():
            sub_p, sub_op = flat_p, op
            idx = slice(None)
        else:
            idx = np.nonzero(open_)[0]
            sub_p, sub_op = _subset(flat_p, op, (n,), idx)
        A = state_matrices(sub_p, model=model, op=sub_op).A
        ev = np.linalg.eigvals(A.reshape((-1,) + A.shape[-2:]))
        mag = np.abs(ev)
        zeta = np.where(mag > 0, -ev.real / np.where(mag > 0, mag, 1.0), 1.0)
        k = np.argmin(zeta, axis=-1)
        out["max_real_part"][idx] = ev.real.max(axis=-1)
        out["min_damping"][idx] = zeta.min(axis=-1)
        out["least_damped_frequency"][idx] = np.take_along_axis(mag, k[:, None], -1)[:, 0]
    return {k: v.reshape(shape) for k, v in out.items()}


def _subset(p, op, shape, idx):
    """The parameter sets and operating points at flat indices ``idx`` (1-D)."""
    if isinstance(p, ParameterBatch):
        arrays = {n: np.broadcast_to(a, shape).ravel()[idx] for n, a in p.to_dict().items()}
        sub_p = ParameterBatch(arrays)
    else:
        sub_p = p
    vals = {}
    for name in ("flow", "p_s", "p_b", "p_c", "x", "y", "Q_x", "Q_y", "Q_r1", "Q_r2", "main_open", "pilot_open"):
        vals[name] = np.broadcast_to(np.asarray(getattr(op, name)), shape).ravel()[idx]
    sub_op = type(op)(params=sub_p, **vals)
    return sub_p, sub_op


# -- axes and grids ------------------------------------------------------------------------
def axis_unit(name: str) -> str:
    """SI unit of an axis: a parameter's unit or ``m**3/s`` for the flow."""
    return "m**3/s" if name == AXIS_FLOW else parameter_info(name)["unit"]


def axis_values(name: str, values, option: str | None = None) -> tuple[str, np.ndarray]:
    """Validate an axis: a parameter name (or ``"flow"``) and its values (SI numbers or
    strings with units).  Returns ``(name, float array)``."""
    label = option or name
    if not isinstance(name, str):
        raise ParameterError(f"{label}: axis name must be a parameter name or 'flow', got {name!r}")
    if name != AXIS_FLOW:
        name = resolve_name(name, option)
    unit = axis_unit(name)
    vals = np.array([to_si(label, v, unit) if isinstance(v, str) else float(v) for v in np.ravel(values)],
                    dtype=float) if np.ndim(values) else np.array([to_si(label, values, unit)
                                                                   if isinstance(values, str) else float(values)])
    if vals.size == 0:
        raise ParameterError(f"{label}: no values given")
    if not np.all(np.isfinite(vals)) or np.any(vals <= 0):
        bad = vals[~(np.isfinite(vals) & (vals > 0))][0]
        raise ParameterError(f"{label}: value {bad!r} {unit} must be positive and finite")
    return name, vals


def _spec(axis, option):
    try:
        name, values = axis
    except (TypeError, ValueError):
        raise ParameterError(f"{option}: expected (name, values), e.g. ('d_r2', [0.5e-3, 1e-3]), got {axis!r}") from None
    return axis_values(name, values, option)


def grid_points(base: ValveParameters, axes: Sequence[tuple[str, np.ndarray]], flow=RATED_FLOW):
    """Flattened design points of a grid: ``(fields {name: 1-D array}, flows 1-D array, shape)``.

    ``axes`` are ``(name, values)`` from slowest to fastest varying (a map passes
    ``[y, x]`` so the result reshapes to ``len(y) x len(x)``).
    """
    names = [a[0] for a in axes]
    if len(set(names)) != len(names):
        raise ParameterError(f"map axes: the same quantity {names[0]!r} is on both axes")
    mesh = np.meshgrid(*[a[1] for a in axes], indexing="ij")
    shape = mesh[0].shape
    fields, flows = {}, np.full(mesh[0].size, float(flow))
    for name, m in zip(names, mesh):
        if name == AXIS_FLOW:
            flows = m.ravel().copy()
        else:
            fields[name] = m.ravel().copy()
    return fields, flows, shape


def _linear_task(payload):
    base, fields, flows, model = payload
    p = ParameterBatch.from_base(base, **fields) if fields else base
    res = evaluate_linear(p, flows, model)
    return {k: np.broadcast_to(v, flows.shape).copy() for k, v in res.items()}


def run_linear_points(base, fields, flows, model="original", *, executor=None, client=None,
                      results_file=None, study=None, progress=None, desc="linear points",
                      chunk_size=LINEAR_CHUNK) -> dict:
    """:func:`evaluate_linear` over flattened points, in fixed chunks, on the chosen executor.

    Returns the concatenated dict of 1-D arrays."""
    n = flows.size
    slices = chunk_slices(n, chunk_size)
    payloads = [(base, {k: v[s] for k, v in fields.items()}, flows[s], model) for s in slices]
    keys = [f"{s.start}-{s.stop}" for s in slices]
    if study is not None:
        study = dict(study, chunk_size=chunk_size, kind_of_task="linear")
    parts = run_tasks(_linear_task, payloads, keys=keys, executor=executor, client=client,
                      results_file=results_file, study=study, progress=progress, desc=desc)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _study(kind, base, axes, flow, model, extra=None):
    from . import __version__
    d = {"kind": kind, "version": __version__, "params": base.to_dict(),
         "axes": [[n, v] for n, v in axes], "flow": float(flow), "model": model}
    d.update(extra or {})
    return d


# -- linear map ------------------------------------------------------------------------------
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
        """Draw the map (see :func:`reliefvalve_lti.plotting.design.plot_linear_map`)."""
        from .plotting.design import plot_linear_map
        return plot_linear_map(self, ax=ax, quantity=quantity, **kw)

    def to_dict(self) -> dict:
        return {"x_name": self.x_name, "x_values": self.x_values.tolist(), "y_name": self.y_name,
                "y_values": self.y_values.tolist(), "model": self.model, "flow": self.flow,
                "max_real_part": self.max_real_part.tolist(), "min_damping": self.min_damping.tolist(),
                "least_damped_frequency": self.least_damped_frequency.tolist(),
                "main_open": self.main_open.tolist(), "stable_fraction": self.stable_fraction,
                "boundary": self.boundary(), "units": {"x": axis_unit(self.x_name), "y": axis_unit(self.y_name),
                                                       "max_real_part": "rad/s", "min_damping": "1",
                                                       "least_damped_frequency": "rad/s"}}

    def to_csv(self, path=None) -> str:
        """Long-format CSV (one row per point, SI); written atomically to ``path`` if given."""
        Y, X = np.meshgrid(self.y_values, self.x_values, indexing="ij")
        cols = {self.x_name: X, self.y_name: Y, "max_real_part": self.max_real_part,
                "min_damping": self.min_damping, "least_damped_frequency": self.least_damped_frequency,
                "main_open": self.main_open.astype(int)}
        return write_csv(path, cols)


def linear_stability_map(params: ValveParameters | None = None, x=("d_r2", None), y=(AXIS_FLOW, None),
                         model: str = "original", flow: float = RATED_FLOW, *, executor=None, client=None,
                         results_file=None, progress: bool | None = None,
                         chunk_size: int = LINEAR_CHUNK) -> LinearStabilityMap:
    """Linear stability map over two parameters (or a parameter and the flow).

    Parameters
    ----------
    params : ValveParameters, optional
        Base parameter set, default Table 3.
    x, y : (str, array_like)
        Axis name (a parameter or ``"flow"``) and its values (SI numbers or strings with
        units).  ``None`` values give the defaults: ``d_r2`` 0.2-2.0 mm and flow 10-120 L/min,
        40 points each.
    model : {"original", "contrast"}
    flow : float
        Flow [m^3/s] when neither axis is the flow; default 90 L/min.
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
    >>> m = linear_stability_map(x=("d_r2", [0.2e-3, 0.8e-3]), y=("flow", [90 / 60e3]), executor="serial")
    >>> m.min_damping.shape, bool(m.stable[0, 1]), bool(m.stable[0, 0])
    ((1, 2), True, False)
    """
    check_model(model)
    base = ValveParameters() if params is None else params
    x = _default_axis(x)
    y = _default_axis(y)
    xa = _spec(x, "x")
    ya = _spec(y, "y")
    if model == "contrast" and {"d_r2", "l_r2"} & {xa[0], ya[0]}:
        raise ReliefValveError("model: the contrast valve has no orifice R2; an axis over d_r2 or l_r2 needs "
                               "model='original'")
    fields, flows, shape = grid_points(base, [ya, xa], flow)
    study = _study("linear_stability_map", base, [ya, xa], flow, model)
    res = run_linear_points(base, fields, flows, model, executor=executor, client=client,
                            results_file=results_file, study=study, progress=progress,
                            desc="linear stability map", chunk_size=chunk_size)
    r = {k: v.reshape(shape) for k, v in res.items()}
    return LinearStabilityMap(x_name=xa[0], x_values=xa[1], y_name=ya[0], y_values=ya[1],
                              max_real_part=r["max_real_part"], min_damping=r["min_damping"],
                              least_damped_frequency=r["least_damped_frequency"],
                              main_open=r["main_open"].astype(bool), model=model, flow=float(flow), params=base)


def _default_axis(axis):
    if isinstance(axis, (tuple, list)) and len(axis) == 2 and axis[1] is None:
        name = axis[0]
        if name == "d_r2":
            return (name, np.linspace(0.2e-3, 2.0e-3, 40))
        if name == AXIS_FLOW:
            return (name, np.linspace(10.0, 120.0, 40) / 60e3)
        raise ParameterError(f"axis {name!r}: give its values, e.g. ({name!r}, values)")
    return axis


# -- nonlinear map ---------------------------------------------------------------------------
NONLINEAR_CHUNK = 64
"""Design points per task of a nonlinear study."""


def _nonlinear_task(payload):
    base, fields, flows, model, t_end, sim_options = payload
    from .design import nonlinear_metrics
    p = ParameterBatch.from_base(base, **fields) if fields else base
    res = nonlinear_metrics(p, flows, model, t_end=t_end, **sim_options)
    return {k: np.broadcast_to(v, flows.shape).copy() for k, v in res.items()}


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

    @property
    def sustained(self) -> np.ndarray:
        return np.isfinite(self.oscillation_frequency)

    @property
    def main_open(self) -> np.ndarray:
        """All points are simulated (the nonlinear model needs no open main stage)."""
        return np.ones(self.ripple.shape, dtype=bool)

    def plot(self, ax=None, **kw):
        """Draw the ripple map (see :func:`reliefvalve_lti.plotting.design.plot_nonlinear_map`)."""
        from .plotting.design import plot_nonlinear_map
        return plot_nonlinear_map(self, ax=ax, **kw)

    def to_dict(self) -> dict:
        return {"x_name": self.x_name, "x_values": self.x_values.tolist(), "y_name": self.y_name,
                "y_values": self.y_values.tolist(), "model": self.model, "flow": self.flow,
                "ripple": self.ripple.tolist(), "sustained": self.sustained.tolist(),
                "oscillation_frequency": self.oscillation_frequency.tolist(),
                "reach_time": self.reach_time.tolist(), "settling_time": self.settling_time.tolist(),
                "ok": self.ok.tolist(),
                "units": {"x": axis_unit(self.x_name), "y": axis_unit(self.y_name), "ripple": "Pa",
                          "oscillation_frequency": "rad/s", "reach_time": "s", "settling_time": "s"}}

    def to_csv(self, path=None) -> str:
        """Long-format CSV (one row per point, SI)."""
        Y, X = np.meshgrid(self.y_values, self.x_values, indexing="ij")
        cols = {self.x_name: X, self.y_name: Y, "ripple": self.ripple, "sustained": self.sustained.astype(int),
                "oscillation_frequency": self.oscillation_frequency, "reach_time": self.reach_time,
                "settling_time": self.settling_time, "ok": self.ok.astype(int)}
        return write_csv(path, cols)


def nonlinear_stability_map(params: ValveParameters | None = None, x=("d_r2", None), y=(AXIS_FLOW, None),
                            model: str = "original", flow: float = RATED_FLOW, *, t_end: float | None = None,
                            sim_options: dict | None = None, executor=None, client=None, results_file=None,
                            progress: bool | None = None, chunk_size: int = NONLINEAR_CHUNK) -> NonlinearStabilityMap:
    """Nonlinear stability map: the sustained ripple of the step response over two parameters.

    Same axes and options as :func:`linear_stability_map`; every point is simulated by
    :func:`reliefvalve_lti.design.nonlinear_metrics` (step 0 -> Q at 50 ms, long enough
    for chamber A to charge unless ``t_end`` [s] is given).  The compiled simulator
    already uses every core, so local worker threads take turns; a Dask cluster with
    several machines runs chunks side by side.

    Returns
    -------
    NonlinearStabilityMap
        ``.ripple`` [Pa] of shape ``(len(y), len(x))``.
    """
    check_model(model)
    base = ValveParameters() if params is None else params
    xa = _spec(_default_axis(x), "x")
    ya = _spec(_default_axis(y), "y")
    if model == "contrast" and {"d_r2", "l_r2"} & {xa[0], ya[0]}:
        raise ReliefValveError("model: the contrast valve has no orifice R2; an axis over d_r2 or l_r2 needs "
                               "model='original'")
    fields, flows, shape = grid_points(base, [ya, xa], flow)
    sim_options = dict(sim_options or {})
    slices = chunk_slices(flows.size, chunk_size)
    payloads = [(base, {k: v[s] for k, v in fields.items()}, flows[s], model, t_end, sim_options) for s in slices]
    keys = [f"{s.start}-{s.stop}" for s in slices]
    study = _study("nonlinear_stability_map", base, [ya, xa], flow, model,
                   {"t_end": t_end, "sim_options": sim_options, "chunk_size": chunk_size})
    parts = run_tasks(_nonlinear_task, payloads, keys=keys, executor=executor, client=client,
                      results_file=results_file, study=study, progress=progress, desc="nonlinear stability map")
    r = {k: np.concatenate([p[k] for p in parts]).reshape(shape) for k in parts[0]}
    return NonlinearStabilityMap(x_name=xa[0], x_values=xa[1], y_name=ya[0], y_values=ya[1], ripple=r["ripple"],
                                 oscillation_frequency=r["oscillation_frequency"], reach_time=r["reach_time"],
                                 settling_time=r["settling_time"], ok=r["sim_ok"].astype(bool), model=model,
                                 flow=float(flow), params=base)
