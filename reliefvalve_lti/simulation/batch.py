"""Many parameter sets in one call: :func:`simulate_batch` (compiled RODAS4, parallel over the cores)
and its :class:`BatchResult` (metrics as arrays, optionally the traces)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SimulationError
from ..export import json_ready, write_csv
from ..linear_model import check_model, STATE_NAMES
from ..nonlinear_model import EVENT_TIME_TOL, STATE_INDEX
from ..parameters import ParameterBatch, resolve_params
from ..steady_state import operating_point, resolve_flow
from ..units import to_lpm
from .metrics import METRIC_NAMES, WINDOW, impact_metrics, metrics_arrays
from .profile import FlowProfile, check_flow, output_times
from .result import SimulationResult
from .solvers import (DEFAULT_RTOL, DEFAULT_ATOL, as_batch, check_solver_args, kernel_constants, warm_up,
                      set_impact_window, run_compiled, run_compiled_metrics, raise_failure)
from .inlet_line import (check_circuit, circuit_at, flat_circuits, line_equilibrium, line_pack,
                         with_port_compliance)

__all__ = ["simulate_batch", "BatchResult"]


@dataclass
class BatchResult:
    """Results of :func:`simulate_batch`: metrics as arrays, one entry per parameter set.

    Attributes
    ----------
    metrics : dict
        ``{name: ndarray (m,)}``, names :data:`~reliefvalve_lti.simulation.METRIC_NAMES`
        (NaN for failed runs).
    ok : ndarray of bool
        Whether each run completed.
    errors : dict
        ``{index: message}`` of failed runs (only with ``on_failure="nan"``).
    t : ndarray
        Output times [s].
    p_s : ndarray (m, len(t)) or None
        Inlet pressure traces [Pa] (``keep="p_s"`` or ``"all"``).
    states : ndarray (m, len(t), n) or None
        Full state traces (``keep="all"``).
    params : ParameterBatch
    model, scenario : str
    wall_time : float
        Seconds for the whole batch.
    p_pump : ndarray (m, len(t)) or None
        With a circuit: pump-end pressure traces [Pa] (``keep="p_s"`` or ``"all"``).
    circuit : Circuit or None
        With a circuit: the circuits of the runs, flattened (array fields of length m).
    line_orders : ndarray of int or None
        With a circuit: the modal order of each run's line.
    """

    metrics: dict
    ok: np.ndarray
    errors: dict
    t: np.ndarray
    p_s: np.ndarray | None
    states: np.ndarray | None
    params: Any
    model: str
    scenario: str
    profile: FlowProfile
    t_step: float
    wall_time: float
    stats: np.ndarray = field(repr=False, default=None)
    p_pump: np.ndarray | None = field(repr=False, default=None)
    circuit: Any = field(repr=False, default=None)
    line_orders: np.ndarray | None = field(repr=False, default=None)

    def __len__(self):
        return len(self.ok)

    def __getitem__(self, i) -> SimulationResult:
        """The ``i``-th run as a :class:`SimulationResult` (needs ``keep="all"``)."""
        if self.states is None:
            raise SimulationError("BatchResult: traces were not kept; call simulate_batch(..., keep='all')")
        if not self.ok[i]:
            raise SimulationError(f"BatchResult: run {i} failed: {self.errors.get(i, 'solver failure')}")
        extra = {}
        if self.circuit is not None:
            extra = dict(pump_pressure=self.p_pump[i], circuit=circuit_at(self.circuit, i),
                         line={"order": int(self.line_orders[i]), "states": 2 * int(self.line_orders[i])})
        return SimulationResult(t=self.t, states=self.states[i], model=self.model,
                                scenario=self.scenario, t_step=self.t_step,
                                metrics={k: float(v[i]) for k, v in self.metrics.items()},
                                solver={"method": "rodas4", "batch_index": i}, params=self.params[i],
                                profile=self.profile, **extra)

    @json_ready
    def to_dict(self) -> dict:
        """Metrics and status as lists (JSON-ready)."""
        return {"model": self.model, "scenario": self.scenario, "n_runs": len(self),
                "metrics": {k: v.tolist() for k, v in self.metrics.items()}, "ok": self.ok.tolist(),
                "errors": {str(k): v for k, v in self.errors.items()}, "wall_time": self.wall_time}

    def to_csv(self, path=None) -> str:
        """One row per run: index, ok, the metrics (SI), and the parameters that vary."""
        d = self.params.to_dict()
        varying = [k for k, v in d.items() if np.unique(np.ravel(v)).size > 1]     # inf (no stop) included
        cols = {"index": np.arange(len(self)), "ok": np.asarray(self.ok, dtype=bool)}
        cols.update({k: np.ravel(d[k]).astype(float) for k in varying})
        if self.circuit is not None:
            for k, v in self.circuit.to_dict().items():
                if k != "line_model" and v is not None and np.ptp(np.ravel(v)) > 0:
                    cols[k] = np.ravel(v).astype(float)
        cols.update({k: np.asarray(self.metrics[k], dtype=float) for k in self.metrics})
        return write_csv(path, cols)


def simulate_batch(params=None, *, model: str = "original", scenario: str = "step", keep: str = "none",
                   on_failure: str = "raise", chunk: int = 256, flow: float | None = None,
                   rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, dt_out: float = 1e-5,
                   window: float = WINDOW, max_steps: int = 2_000_000, h_max: float = 1e-2,
                   event_tol: float = EVENT_TIME_TOL, progress=None, circuit=None, line_order: int | None = None,
                   line_band: float | None = None, line_tol: float | None = None, **scenario_kw) -> BatchResult:
    """Simulate many parameter sets in one call, in parallel over the cores (compiled RODAS4).

    Parameters
    ----------
    params : ParameterBatch or sequence of ValveParameters, optional
        One run per set (a batch of any shape is flattened, C order); default Table 3
        (one run).
    model : {"original", "contrast"}
    scenario : {"step", "ramp"}
        The flow input, built like :func:`simulate_step` / :func:`simulate_ramp` from
        ``flow`` and ``scenario_kw`` (``t_step, t_end, flow_initial`` or ``t_ramp,
        t_hold, flow_initial, t_start``); the same for every run.
    keep : {"none", "p_s", "all"}
        Traces to keep: none (metrics only, cheapest), ``p_s`` only, or every state
        (then ``batch[i]`` is a full :class:`SimulationResult`).
    on_failure : {"raise", "nan"}
        A failed run raises :class:`SimulationError` naming it (default), or, with
        ``"nan"``, gets NaN metrics, ``ok[i] = False`` and its message in ``errors``.
    chunk : int
        Runs per compiled call (bounds the memory of the stored traces).
    flow : float, optional
        Final flow [m^3/s]; default the operating flow
        (:func:`reliefvalve_lti.steady_state.resolve_flow`, 90 L/min).
    rtol, atol, dt_out, window, max_steps, h_max, event_tol :
        As :func:`~reliefvalve_lti.simulate` [-, -, s, s, -, s, s].
    progress : callable, optional
        ``progress(iterable, desc=..., total=...)`` wrapper (e.g. tqdm) over the chunks.
    circuit : Circuit, optional
        Pump, source volume and inlet line of every run (as :func:`~reliefvalve_lti.simulate`);
        its array fields (e.g. a ``line_length`` array) broadcast against the parameter batch,
        one run per combination.  Each run's line has its own modal order (the kernel's line
        arrays are padded to the largest).  None (default): the isolated valve.
    line_order, line_band, line_tol : int, float, float, optional
        Options of :func:`reliefvalve_lti.line.modal_line` [-, rad/s, -].

    Returns
    -------
    BatchResult

    Examples
    --------
    >>> from reliefvalve_lti import ValveParameters
    >>> b = ValveParameters.batch(d_r2=[0.8e-3, 1.6e-3])
    >>> res = simulate_batch(b)
    >>> [round(float(v) / 1e6, 2) for v in res.metrics["final_p_s"]]
    [23.12, 23.12]
    """
    check_model(model)
    if keep not in ("none", "p_s", "all"):
        raise SimulationError(f"keep: {keep!r} is not one of 'none', 'p_s', 'all'")
    if on_failure not in ("raise", "nan"):
        raise SimulationError(f"on_failure: {on_failure!r} is not one of 'raise', 'nan'")
    check_solver_args("rodas4", rtol, atol, dt_out)
    batch = as_batch(resolve_params(params))
    flow = resolve_flow(batch, flow)
    if np.ndim(flow) and np.size(flow) > 1:
        q = np.asarray(flow, dtype=float)
        if not np.all(q == q.flat[0]):
            raise SimulationError("flow: the designs of the batch have different rated flows "
                                  f"({', '.join(f'{to_lpm(v):.4g}' for v in np.unique(q)[:4])} L/min), and a batch runs "
                                  "one flow input for all; give flow=..., or simulate each rating as its own "
                                  "batch (nonlinear_metrics does both)")
        flow = float(q.flat[0])
    if circuit is None:
        flat = ParameterBatch({k: np.ravel(v) for k, v in batch.to_dict().items()})
    else:
        check_circuit(circuit, single=False)
        bd = batch.to_dict()
        try:
            shape = np.broadcast_shapes(np.shape(next(iter(bd.values()))), circuit.shape)
        except ValueError:
            raise SimulationError(f"circuit: batch of shape {circuit.shape} does not broadcast against the "
                                  f"parameter batch of shape {np.shape(next(iter(bd.values())))}") from None
        flat = ParameterBatch({k: np.broadcast_to(v, shape).ravel().copy() for k, v in bd.items()})
        circuit = flat_circuits(circuit, shape)
    m = len(flat)
    check_flow(flow, "flow")
    if scenario == "step":
        allowed = {"t_step", "t_end", "flow_initial"}
        prof_kw = {k: scenario_kw[k] for k in scenario_kw if k in allowed}
        profile = FlowProfile.step(flow, **prof_kw)
        t0 = profile.times[1]
    elif scenario == "ramp":
        allowed = {"t_ramp", "t_hold", "flow_initial", "t_start"}
        prof_kw = {k: scenario_kw[k] for k in scenario_kw if k in allowed}
        profile = FlowProfile.ramp(flow, **prof_kw)
        t0 = profile.times[1]
    else:
        raise SimulationError(f"scenario: {scenario!r} is not one of 'step', 'ramp'")
    extra = set(scenario_kw) - allowed
    if extra:
        raise SimulationError(f"simulate_batch: unknown option(s) {sorted(extra)} for scenario {scenario!r}")
    t_out = output_times(profile, dt_out)
    nv = n = len(STATE_NAMES[model])
    q0 = float(profile.flows[0])
    C = set_impact_window(kernel_constants(flat), float(t_out[-1]) - window)
    pack = None
    if circuit is not None:
        pack = line_pack(flat, circuit=circuit, flow=float(profile.flows[-1]), line_order=line_order,
                         line_band=line_band, line_tol=line_tol)
        C = with_port_compliance(C, flat, pack.C_res)
        n = nv + pack.nl_max
    Z0 = np.zeros((m, n))
    SEAT0 = np.ones((m, 2), dtype=np.int64)
    if q0 > 0:
        op = operating_point(flat, flow=q0, warn=False)
        idx = STATE_INDEX[model]
        for k in ("p_s", "p_c", "x", "y"):
            Z0[:, idx[k]] = np.asarray(getattr(op, k))
        if model == "original":
            Z0[:, idx["p_b"]] = np.asarray(op.p_b)
        SEAT0[:, 0] = ~np.asarray(op.main_open, bool)
        SEAT0[:, 1] = ~np.asarray(op.pilot_open, bool)
        if pack is not None:
            Z0[:, nv:] = line_equilibrium(pack, q0, Z0[:, 0])
    n_store = nv if keep == "all" else 1
    with_p1 = pack is not None and keep != "none"
    P1_keep = np.zeros((m, len(t_out))) if with_p1 else None
    from . import kernels as K
    metrics = {k: np.full(m, np.nan) for k in METRIC_NAMES}
    ok = np.zeros(m, bool)
    errors = {}
    P_keep = np.zeros((m, len(t_out))) if keep == "p_s" else None
    S_keep = np.zeros((m, len(t_out), nv)) if keep == "all" else None
    STATS_ALL = np.zeros((m, K.NSTAT))
    warm_up("rodas4")
    start = time.perf_counter()
    chunks = range(0, m, max(1, int(chunk)))
    if progress is not None:
        chunks = progress(chunks, desc=f"simulating {m} runs", total=len(chunks))
    for a in chunks:
        b = min(m, a + max(1, int(chunk)))
        lp = None if pack is None else pack.rows(a, b)
        if keep == "none":
            STATS, mm = run_compiled_metrics(C[a:b], model, Z0[a:b], SEAT0[a:b], profile, t_out, rtol, atol,
                                             max_steps, h_max, event_tol, t0, window, line=lp)
        else:
            OUT, STATS, _ = run_compiled(C[a:b], model, Z0[a:b], SEAT0[a:b], profile, t_out, rtol, atol, n_store,
                                         max_steps, h_max, event_tol, line=lp, pump_pressure=with_p1)
            mm = metrics_arrays(t_out, OUT[:, :, 0], t0, window)
            if with_p1:
                P1_keep[a:b] = OUT[:, :, n_store]
        STATS_ALL[a:b] = STATS
        good = STATS[:, K.S_STATUS] == 0
        for j in np.nonzero(~good)[0]:
            try:
                raise_failure(STATS[j], flat[a + j], model, scenario if circuit is None else
                              f"{scenario}, {circuit_at(circuit, a + j).describe()}", a + j, m)
            except SimulationError as exc:
                if on_failure == "raise":
                    raise
                errors[a + j] = str(exc)
        ok[a:b] = good
        for k, v in mm.items():
            metrics[k][a:b] = np.where(good, v, np.nan)
        metrics["min_pressure"][a:b] = np.where(good, STATS[:, K.S_PMIN], np.nan)
        for k, v in impact_metrics(STATS, mm["ripple"], mm["final_p_s"]).items():
            metrics[k][a:b] = np.where(good, v, np.nan)
        if P_keep is not None:
            P_keep[a:b] = OUT[:, :, 0]
        if S_keep is not None:
            S_keep[a:b] = OUT[:, :, :nv]
    wall = time.perf_counter() - start
    return BatchResult(metrics=metrics, ok=ok, errors=errors, t=t_out,
                       p_s=P_keep if keep == "p_s" else (S_keep[:, :, 0] if keep == "all" else None),
                       states=S_keep, params=flat, model=model, scenario=scenario, profile=profile,
                       t_step=float(t0), wall_time=wall, stats=STATS_ALL, p_pump=P1_keep, circuit=circuit,
                       line_orders=None if pack is None else pack.orders.copy())
