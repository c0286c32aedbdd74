"""Many parameter sets in one call: :func:`simulate_batch` (compiled RODAS4, parallel over the cores)
and its :class:`BatchResult` (metrics as arrays, optionally the traces)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SimulationError
from ..export import write_csv
from ..linear_model import check_model, STATE_NAMES
from ..nonlinear_model import EVENT_TIME_TOL, STATE_INDEX
from ..parameters import ParameterBatch, resolve_params
from ..steady_state import operating_point, resolve_flow
from .metrics import METRIC_NAMES, WINDOW, impact_metrics, metrics_arrays
from .profile import FlowProfile, check_flow, output_times
from .result import SimulationResult
from .solvers import (DEFAULT_RTOL, DEFAULT_ATOL, as_batch, check_solver_args, kernel_constants, warm_up,
                      set_impact_window, run_compiled, run_compiled_metrics, raise_failure)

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

    def __len__(self):
        return len(self.ok)

    def __getitem__(self, i) -> SimulationResult:
        """The ``i``-th run as a :class:`SimulationResult` (needs ``keep="all"``)."""
        if self.states is None:
            raise SimulationError("BatchResult: traces were not kept; call simulate_batch(..., keep='all')")
        if not self.ok[i]:
            raise SimulationError(f"BatchResult: run {i} failed: {self.errors.get(i, 'solver failure')}")
        return SimulationResult(t=self.t, states=self.states[i], model=self.model,
                                scenario=self.scenario, t_step=self.t_step,
                                metrics={k: float(v[i]) for k, v in self.metrics.items()},
                                solver={"method": "rodas4", "batch_index": i}, params=self.params[i],
                                profile=self.profile)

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
        cols.update({k: np.asarray(self.metrics[k], dtype=float) for k in self.metrics})
        return write_csv(path, cols)


def simulate_batch(params=None, *, model: str = "original", scenario: str = "step", keep: str = "none",
                   on_failure: str = "raise", chunk: int = 256, flow: float | None = None,
                   rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, dt_out: float = 1e-5,
                   window: float = WINDOW, max_steps: int = 2_000_000, h_max: float = 1e-2,
                   event_tol: float = EVENT_TIME_TOL, progress=None, **scenario_kw) -> BatchResult:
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
    flat = ParameterBatch({k: np.ravel(v) for k, v in batch.to_dict().items()})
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
    n = len(STATE_NAMES[model])
    q0 = float(profile.flows[0])
    C = set_impact_window(kernel_constants(flat), float(t_out[-1]) - window)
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
    n_store = n if keep == "all" else 1
    from . import kernels as K
    metrics = {k: np.full(m, np.nan) for k in METRIC_NAMES}
    ok = np.zeros(m, bool)
    errors = {}
    P_keep = np.zeros((m, len(t_out))) if keep == "p_s" else None
    S_keep = np.zeros((m, len(t_out), n)) if keep == "all" else None
    STATS_ALL = np.zeros((m, K.NSTAT))
    warm_up("rodas4")
    start = time.perf_counter()
    chunks = range(0, m, max(1, int(chunk)))
    if progress is not None:
        chunks = progress(chunks, desc=f"simulating {m} runs", total=len(chunks))
    for a in chunks:
        b = min(m, a + max(1, int(chunk)))
        if keep == "none":
            STATS, mm = run_compiled_metrics(C[a:b], model, Z0[a:b], SEAT0[a:b], profile, t_out, rtol, atol,
                                             max_steps, h_max, event_tol, t0, window)
        else:
            OUT, STATS, _ = run_compiled(C[a:b], model, Z0[a:b], SEAT0[a:b], profile, t_out, rtol, atol, n_store,
                                         max_steps, h_max, event_tol)
            mm = metrics_arrays(t_out, OUT[:, :, 0], t0, window)
        STATS_ALL[a:b] = STATS
        good = STATS[:, K.S_STATUS] == 0
        for j in np.nonzero(~good)[0]:
            try:
                raise_failure(STATS[j], flat[a + j], model, scenario, a + j, m)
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
            S_keep[a:b] = OUT
    wall = time.perf_counter() - start
    return BatchResult(metrics=metrics, ok=ok, errors=errors, t=t_out,
                       p_s=P_keep if keep == "p_s" else (S_keep[:, :, 0] if keep == "all" else None),
                       states=S_keep, params=flat, model=model, scenario=scenario, profile=profile,
                       t_step=float(t0), wall_time=wall, stats=STATS_ALL)
