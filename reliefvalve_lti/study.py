"""Describing and running a chunked design study: axes, grids, default ranges and one ``run_points``.

A study (a stability map, a parameter sweep, a Monte Carlo) is a flat list of design
points: a base :class:`~reliefvalve_lti.parameters.ValveParameters`, per-point values of
some fields and a per-point flow.  :func:`run_points` splits the points into fixed chunks
(so results do not depend on the workers), evaluates each chunk with one of the
vectorised metrics of :mod:`reliefvalve_lti.batch` through
:func:`reliefvalve_lti.parallel.run_tasks` (local cores, a Dask cluster, resumable from a
results file) and concatenates the chunks.

Axes are any field of :class:`ValveParameters`, ``"flow"`` (``Q_p - Q_L`` [m^3/s]) or,
for a study of the valve in its circuit (``circuit=`` a :class:`~reliefvalve_lti.circuit.Circuit`),
a field of the circuit: ``"line_length"`` or ``"line_diameter"`` [m] (:data:`CIRCUIT_AXES`);
values are SI numbers or strings with units (:func:`axis_values`).  With a circuit every
point is evaluated with the coupled valve + line model
(:func:`reliefvalve_lti.linear_model.poles` with ``circuit=``; one modal line model per
distinct line of a chunk, reused by the chunks that share the same lines).
"""
from __future__ import annotations

import sys
from typing import Sequence

import numpy as np

from . import batch
from .circuit import Circuit
from .errors import ParameterError
from .parallel import run_tasks, chunk_slices
from .parameters import ParameterBatch, resolve_name, parameter_info
from .steady_state import default_flows, resolve_flow
from .units import to_si

__all__ = ["AXIS_FLOW", "FLOW_UNIT", "CIRCUIT_AXES", "is_circuit_axis", "check_circuit_axes", "D_R2_RANGE", "LINEAR_CHUNK", "DESIGN_CHUNK", "NONLINEAR_CHUNK",
           "TASKS", "CIRCUIT_TASKS", "axis_unit", "axis_values", "axis_spec", "check_axis_values", "default_axis",
           "grid_points", "study_description", "run_points"]

AXIS_FLOW = "flow"
"""Name of the flow axis of a study (``Q_p - Q_L`` [m^3/s])."""

FLOW_UNIT = "m**3/s"
"""SI unit of the flow axis."""

CIRCUIT_AXES = {
    "line_length": {"unit": "m", "plausible": (1e-3, 1e3), "table_unit": "m",
                    "description": "length of the inlet line"},
    "line_diameter": {"unit": "m", "plausible": (1e-3, 0.3), "table_unit": "mm",
                      "description": "inner diameter (bore) of the inlet line"},
}
"""Axes of a study of the valve in its circuit (fields of :class:`~reliefvalve_lti.circuit.Circuit`):
SI unit, plausible range [SI] (the CLI's check of a typed range), display unit and meaning."""

D_R2_RANGE = (0.2e-3, 2.0e-3)
"""Default range of the orifice diameter ``d_r2`` of the design studies [m]."""

MAX_PLAUSIBLE_FLOW = 1.0
"""A flow above this is taken for a unit mistake (a value without a unit is m^3/s) [m^3/s]."""

LINEAR_CHUNK = 2500
"""Design points per task of a linear (poles only) study (fixed, so results do not depend on the workers)."""

DESIGN_CHUNK = 500
"""Design points per task of a study of every linear metric (:func:`reliefvalve_lti.batch.evaluate_design`)."""

NONLINEAR_CHUNK = 64
"""Design points per task of a study that simulates every point."""

TASKS = ("linear", "design", "nonlinear")
"""What :func:`run_points` evaluates at each point: ``linear`` = :func:`~reliefvalve_lti.batch.evaluate_linear`;
``design`` = :func:`~reliefvalve_lti.batch.evaluate_design` (and, with option ``nonlinear``,
:func:`~reliefvalve_lti.batch.nonlinear_metrics`); ``nonlinear`` =
:func:`~reliefvalve_lti.batch.nonlinear_metrics` alone."""

CIRCUIT_TASKS = ("linear", "nonlinear")
"""The tasks of :data:`TASKS` available for the valve in its circuit (option ``circuit``):
the coupled valve + line poles, and the simulation of the valve fed through its line
(``design`` evaluates the isolated valve's loop margins and immunities)."""


# -- axes ---------------------------------------------------------------------------------------
def axis_unit(name: str) -> str:
    """SI unit of an axis: a parameter's unit or ``m**3/s`` for the flow.

    Examples
    --------
    >>> axis_unit("d_r2"), axis_unit("flow"), axis_unit("line_length")
    ('m', 'm**3/s', 'm')
    """
    if name == AXIS_FLOW:
        return FLOW_UNIT
    if name in CIRCUIT_AXES:
        return CIRCUIT_AXES[name]["unit"]
    return parameter_info(name)["unit"]


def is_circuit_axis(name: str) -> bool:
    """Whether ``name`` is an axis of the circuit (:data:`CIRCUIT_AXES`), not of the valve."""
    return name in CIRCUIT_AXES


def check_circuit_axes(names, circuit, *, option: str = "axis") -> None:
    """A circuit axis (``line_length``, ``line_diameter``) needs a circuit: raise
    :class:`~reliefvalve_lti.errors.ParameterError` naming the axis when ``circuit`` is None.

    Parameters
    ----------
    names : sequence of str
        Resolved axis names.
    circuit : Circuit or None
    option : str
        Name of the argument, for the message.
    """
    if circuit is not None and not isinstance(circuit, Circuit):
        raise ParameterError(f"circuit: expected a Circuit or None, got {type(circuit).__name__}")
    for name in names:
        if is_circuit_axis(name) and circuit is None:
            raise ParameterError(f"{option}: an axis over {name} needs circuit=Circuit(...) (the isolated valve "
                                 f"has no line)")


def axis_values(name: str, values, option: str | None = None) -> tuple[str, np.ndarray]:
    """Validate an axis: a parameter name (or ``"flow"``) and its values.

    Parameters
    ----------
    name : str
        A field of :class:`ValveParameters` (close misspellings are named in the error), ``"flow"``
        or a circuit axis (:data:`CIRCUIT_AXES`).
    values : float, str or array_like
        SI numbers [unit of the axis] or strings with units (``"20 mL"``).
    option : str, optional
        Name of the argument, for the error messages.

    Returns
    -------
    (str, ndarray)
        The resolved name and its values [SI].

    Examples
    --------
    >>> name, values = axis_values("V_A", ["20 mL", "1.5 L"])
    >>> name, [round(v, 12) for v in values.tolist()]
    ('V_A', [2e-05, 0.0015])
    """
    label = option or name
    if not isinstance(name, str):
        raise ParameterError(f"{label}: axis name must be a parameter name or 'flow', got {name!r}")
    if name != AXIS_FLOW and not is_circuit_axis(name):
        name = resolve_name(name, option)
    unit = axis_unit(name)
    vals = np.array([to_si(label, v, unit) if isinstance(v, str) else float(v) for v in np.ravel(values)],
                    dtype=float) if np.ndim(values) else np.array([to_si(label, values, unit)
                                                                   if isinstance(values, str) else float(values)])
    if vals.size == 0:
        raise ParameterError(f"{label}: no values given")
    if not np.all(np.isfinite(vals)) or np.any(vals <= 0):
        bad = float(vals[~(np.isfinite(vals) & (vals > 0))][0])
        raise ParameterError(f"{label}: value {bad!r} {unit} must be positive and finite")
    return name, vals


def check_axis_values(name: str, values, *, option: str, allow_implausible: bool = False) -> None:
    """Plausibility of the values of an axis given by a user (the CLI's check of a typed range).

    Flows must be positive and at most :data:`MAX_PLAUSIBLE_FLOW`; a parameter must be
    positive, within its plausible range (unless ``allow_implausible``) and a
    coefficient at most 1.  Raises :class:`~reliefvalve_lti.errors.ParameterError` naming
    ``option``, with a hint when a value looks like a unit mistake.

    Parameters
    ----------
    name : str
        Resolved axis name (a parameter or ``"flow"``).
    values : ndarray
        Values [SI].
    option : str
        Name of the option, for the message.
    allow_implausible : bool
        Skip the plausible-range check of parameters.
    """
    values = np.asarray(values, dtype=float)
    if name == AXIS_FLOW:
        if np.any(values <= 0):
            raise ParameterError(f"{option}: flows must be positive, got {float(values.min()):g} m^3/s")
        if np.any(values > MAX_PLAUSIBLE_FLOW):
            raise ParameterError(f"{option}: flow {float(values.max()):g} m^3/s is implausibly large; a value "
                                 f"without a unit is m^3/s: write e.g. 10:120L/min")
        return
    info = dict(CIRCUIT_AXES[name], kind="positive") if is_circuit_axis(name) else parameter_info(name)
    lo, hi = info["plausible"]
    if info["kind"] == "restitution":
        if np.any(values < 0) or np.any(values >= 1):
            raise ParameterError(f"{option}: {name} must lie in [0, 1)")
        return
    if np.any(values <= 0):
        raise ParameterError(f"{option}: {name} must be positive, got {float(values.min()):g} {info['unit']}")
    if not allow_implausible and info["kind"] in ("positive", "stroke") and (np.any(values < lo) or np.any(values > hi)):
        bad = float(values[(values < lo) | (values > hi)][0])
        tu = info["table_unit"]
        hint = f"; a value without a unit is SI ({info['unit']}): did you mean {tu}?" if tu and tu != info["unit"] else ""
        raise ParameterError(f"{option}: {name} = {bad:g} {info['unit']} is implausible (expected {lo:g} to {hi:g} "
                             f"{info['unit']}){hint}")
    if info["kind"] == "coefficient" and np.any(values > 1):
        raise ParameterError(f"{option}: {name} must lie in (0, 1]")


def default_axis(axis, params=None, n: int = 40):
    """An axis ``(name, values)``; ``values`` None gives the default for ``d_r2``
    (:data:`D_R2_RANGE`) or the flow (the valve's default range,
    :func:`~reliefvalve_lti.steady_state.default_flows`), ``n`` evenly spaced points."""
    if isinstance(axis, (tuple, list)) and len(axis) == 2 and axis[1] is None:
        name = axis[0]
        if name == "d_r2":
            return (name, np.linspace(*D_R2_RANGE, n))
        if name == AXIS_FLOW:
            return (name, default_flows(params, n))
        raise ParameterError(f"axis {name!r}: give its values, e.g. ({name!r}, values)")
    return axis


def axis_spec(axis, option: str) -> tuple[str, np.ndarray]:
    """Validate an axis given as ``(name, values)``; errors name ``option``."""
    try:
        name, values = axis
    except (TypeError, ValueError):
        raise ParameterError(f"{option}: expected (name, values), e.g. ('d_r2', [0.5e-3, 1e-3]), got {axis!r}") from None
    return axis_values(name, values, option)


def grid_points(base, axes: Sequence[tuple[str, np.ndarray]], *, flow=None):
    """Flattened design points of a grid: ``(fields {name: 1-D array}, flows 1-D array, shape)``.

    ``axes`` are ``(name, values)`` from slowest to fastest varying (a map passes
    ``[y, x]`` so the result reshapes to ``len(y) x len(x)``); ``flow`` [m^3/s] is the
    flow of every point when no axis is the flow (default the operating flow).
    """
    names = [a[0] for a in axes]
    if len(set(names)) != len(names):
        raise ParameterError(f"map axes: the same quantity {names[0]!r} is on both axes")
    mesh = np.meshgrid(*[a[1] for a in axes], indexing="ij")
    shape = mesh[0].shape
    fields, flows = {}, np.full(mesh[0].size, float(resolve_flow(base, flow)))
    for name, m in zip(names, mesh):
        if name == AXIS_FLOW:
            flows = m.ravel().copy()
        else:
            fields[name] = m.ravel().copy()
    return fields, flows, shape


def study_description(kind: str, base, axes, *, flow, model: str, extra: dict | None = None) -> dict:
    """What identifies a study (its results file refuses another study): kind, package version,
    base parameters, axes, flow [m^3/s], model and ``extra``."""
    # the package version, read from the loaded package (an import of it would point upwards)
    version = getattr(sys.modules.get(__package__), "__version__", "unknown")
    d = {"kind": kind, "version": version, "params": base.to_dict(),
         "axes": [[n, v] for n, v in axes], "flow": float(flow), "model": model}
    d.update(extra or {})
    return d


# -- running -------------------------------------------------------------------------------------
def _chunk_circuit(options, fields):
    """The chunk's circuit: the study's circuit (``options["circuit"]``, a ``Circuit.to_dict()``)
    with the chunk's values of the circuit axes; None for the isolated valve.  Returns
    ``(circuit, valve fields)``."""
    cdict = options.get("circuit")
    valve_fields = {k: v for k, v in fields.items() if not is_circuit_axis(k)}
    if cdict is None:
        return None, valve_fields
    cfields = {k: np.asarray(v, dtype=float) for k, v in fields.items() if is_circuit_axis(k)}
    values = {k: (np.asarray(v, dtype=float) if isinstance(v, list) else v) for k, v in cdict.items()}
    values.update(cfields)
    return Circuit(**values), valve_fields


def _run_chunk(payload):
    """One task: the chosen metric of one chunk of points (module level, so processes can run it)."""
    task, base, fields, flows, model, options = payload
    circuit, fields = _chunk_circuit(options, fields)
    p = ParameterBatch.from_base(base, **fields) if fields else base
    sim_options = dict(options.get("sim_options") or {})
    if circuit is not None:
        if task not in CIRCUIT_TASKS:
            raise ParameterError(f"task: {task!r} is not available for the valve in its circuit "
                                 f"(only {', '.join(map(repr, CIRCUIT_TASKS))})")
        if task == "linear":
            res = batch.evaluate_linear(p, flow=flows, model=model, circuit=circuit)
        else:
            res = batch.nonlinear_metrics(p, flow=flows, model=model, t_end=options.get("t_end"), circuit=circuit,
                                          **sim_options)
    elif task == "linear":
        res = batch.evaluate_linear(p, flow=flows, model=model)
    elif task == "design":
        res = batch.evaluate_design(p, flow=flows, model=model)
        if options.get("nonlinear"):
            res.update(batch.nonlinear_metrics(p, flow=flows, model=model, **sim_options))
    else:
        res = batch.nonlinear_metrics(p, flow=flows, model=model, t_end=options.get("t_end"), **sim_options)
    return {k: np.broadcast_to(np.asarray(v), flows.shape).copy() for k, v in res.items()}


def run_points(base, *, fields: dict, flows, task: str = "linear", model: str = "original",
               options: dict | None = None, executor=None, client=None, results_file=None, study=None,
               progress=None, desc: str = "design points", chunk_size: int | None = None) -> dict:
    """Evaluate flattened design points in fixed chunks on the chosen executor.

    Parameters
    ----------
    base : ValveParameters
        Base parameter set (every field not in ``fields``).
    fields : dict of 1-D ndarray
        Per-point values of the varied fields [SI].
    flows : 1-D ndarray
        Per-point flow [m^3/s].
    task : {"linear", "design", "nonlinear"}
        What is evaluated, see :data:`TASKS`.
    model : {"original", "contrast"}
    options : dict, optional
        ``nonlinear`` (bool, with ``task="design"``), ``t_end`` [s] (with ``task="nonlinear"``)
        and ``sim_options`` (passed to the simulator); ``circuit``: the study's circuit as
        ``Circuit.to_dict()`` (None or absent: the isolated valve).  With a circuit, only
        the tasks of :data:`CIRCUIT_TASKS` are available (the coupled valve + line poles, or
        the simulation of the valve in its circuit); ``fields`` may then hold the circuit axes
        (:data:`CIRCUIT_AXES`), which replace the circuit's values point by point, and the
        tasks run with one BLAS thread each (the stacked eigenvalue problems of the coupled
        model are many times slower with a threaded BLAS; see
        :mod:`reliefvalve_lti.linear_model`).
    executor, client, results_file, progress, desc
        See :func:`reliefvalve_lti.parallel.run_tasks`.
    study : dict, optional
        :func:`study_description` of the study (with ``results_file``); the chunk size, task
        and options are added to it.
    chunk_size : int, optional
        Points per task; default :data:`LINEAR_CHUNK`, :data:`DESIGN_CHUNK` or
        :data:`NONLINEAR_CHUNK` (a design study with the simulator uses the latter).

    Returns
    -------
    dict of 1-D ndarray
        The chunks' results, concatenated in point order.
    """
    if task not in TASKS:
        raise ParameterError(f"task: {task!r} is not one of {', '.join(TASKS)}")
    options = dict(options or {})
    if options.get("circuit") is None:
        options.pop("circuit", None)                          # the isolated valve: options as before
        check_circuit_axes(list(fields), None, option="fields")
    elif task not in CIRCUIT_TASKS:
        raise ParameterError(f"task: {task!r} is not available for the valve in its circuit "
                             f"(only {', '.join(map(repr, CIRCUIT_TASKS))})")
    options["sim_options"] = dict(options.get("sim_options") or {})
    nonlinear = task == "nonlinear" or (task == "design" and bool(options.get("nonlinear")))
    if chunk_size is None:
        chunk_size = NONLINEAR_CHUNK if nonlinear else (LINEAR_CHUNK if task == "linear" else DESIGN_CHUNK)
    flows = np.asarray(flows, dtype=float)
    slices = chunk_slices(flows.size, chunk_size)
    payloads = [(task, base, {k: v[s] for k, v in fields.items()}, flows[s], model, options) for s in slices]
    keys = [f"{s.start}-{s.stop}" for s in slices]
    if study is not None:
        study = dict(study, chunk_size=chunk_size, task=task, options=options)
        if nonlinear:       # a results file of an earlier version, with fewer step metrics, is refused
            study["nonlinear_metrics"] = list(batch.NONLINEAR_METRICS)
    with _blas_limit(options.get("circuit") is not None):
        parts = run_tasks(_run_chunk, payloads, keys=keys, executor=executor, client=client,
                          results_file=results_file, study=study, progress=progress, desc=desc)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


class _blas_limit:
    """One BLAS thread for the whole study (worker threads share the process-wide BLAS setting,
    so the limit is set once around them, not per task); a no-op when ``on`` is False or
    threadpoolctl is missing."""

    def __init__(self, on: bool):
        self.on = on
        self._ctx = None

    def __enter__(self):
        if self.on:
            try:
                from threadpoolctl import threadpool_limits
            except ImportError:                               # optional: without it, BLAS decides
                return self
            self._ctx = threadpool_limits(1, user_api="blas")
            self._ctx.__enter__()
        return self

    def __exit__(self, *exc):
        if self._ctx is not None:
            self._ctx.__exit__(*exc)
        return False
