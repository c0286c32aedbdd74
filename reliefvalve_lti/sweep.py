"""One-parameter sweeps over a flow range and the orifice trade-off (Sec. 6's design rule).

The paper ends with a design rule (Sec. 6): make the dynamic pressure feedback
orifice R2 small enough for stability but as large as possible for speed.
:func:`orifice_tradeoff` turns the rule into numbers for any parameter set over a flow
range; :func:`parameter_sweep` does the same for any parameter.  Every (value, flow)
is its own design at its own operating point; the metrics (stability, rapidity,
immunity, loop margins and, with the simulator, the step response) are those of
:mod:`reliefvalve_lti.batch` (:data:`~reliefvalve_lti.batch.METRIC_INFO`), run in fixed
chunks by :func:`reliefvalve_lti.study.run_points`.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .batch import FLOW_IMMUNITY_BAND, METRIC_INFO
from .errors import ReliefValveError, ParameterError
from .export import write_csv
from .linear_model import check_model
from .parameters import ValveParameters, resolve_params
from .study import (AXIS_FLOW, D_R2_RANGE, axis_unit, axis_values, check_circuit_axes, run_points,
                    study_description)
from .steady_state import default_flow_range, resolve_flow
from .export import json_ready

__all__ = ["parameter_sweep", "orifice_tradeoff", "SweepResult", "SWEEP_POINTS", "SWEEP_FLOWS"]

SWEEP_POINTS = 37
"""Values of ``d_r2`` of the default sweep (over :data:`reliefvalve_lti.study.D_R2_RANGE`)."""

SWEEP_FLOWS = 12
"""Flows of the default sweep (over :func:`reliefvalve_lti.steady_state.default_flow_range`)."""


@dataclass
class SweepResult:
    """Metrics of a one-parameter sweep over a set of flows.

    Attributes
    ----------
    name : str
        Swept parameter.
    values : ndarray, shape (n,)
        Its values, SI.
    flows : ndarray, shape (m,)
        Flows [m^3/s].
    metrics : dict of ndarray, shape (m, n)
        :data:`~reliefvalve_lti.batch.LINEAR_METRICS` (and :data:`~reliefvalve_lti.batch.NONLINEAR_METRICS` with the simulator), SI
        units as :data:`~reliefvalve_lti.batch.METRIC_INFO`; NaN where the main poppet is seated.
    main_open : ndarray of bool, shape (m, n)
    model : str
    params : ValveParameters
        Base parameter set.
    flow_immunity_band : (float, float)
        Band of the ``flow_immunity`` metric [rad/s].
    circuit : Circuit or None
        The base circuit of a sweep of the valve in its circuit (None: the isolated valve).
    """

    name: str
    values: np.ndarray
    flows: np.ndarray
    metrics: dict
    main_open: np.ndarray
    model: str = "original"
    params: ValveParameters = field(default_factory=ValveParameters, repr=False)
    flow_immunity_band: tuple = FLOW_IMMUNITY_BAND
    circuit: Any = field(default=None, repr=False)

    def worst(self, metric: str) -> np.ndarray:
        """Worst case of ``metric`` over the flows (direction from :data:`~reliefvalve_lti.batch.METRIC_INFO`), shape (n,)."""
        how = METRIC_INFO[metric][2]
        v = self.metrics[metric]
        with np.errstate(all="ignore"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                return np.nanmin(v, axis=0) if how == "min" else np.nanmax(v, axis=0)

    def worst_flow(self, metric: str) -> np.ndarray:
        """Flow [m^3/s] at which the worst case of ``metric`` occurs, per value."""
        how = METRIC_INFO[metric][2]
        v = np.where(np.isnan(self.metrics[metric]), np.inf if how == "min" else -np.inf, self.metrics[metric])
        k = np.argmin(v, axis=0) if how == "min" else np.argmax(v, axis=0)
        return self.flows[k]

    def at_flow(self, metric: str, flow: float) -> np.ndarray:
        """``metric`` at the sampled flow closest to ``flow``, shape (n,)."""
        return self.metrics[metric][int(np.argmin(np.abs(self.flows - flow)))]

    @property
    def unit(self) -> str:
        """SI unit of the swept parameter."""
        return axis_unit(self.name)

    @property
    def metric_units(self) -> dict:
        """``{metric: SI unit}`` of the metrics held."""
        return {k: METRIC_INFO[k][0] for k in self.metrics}

    def plot(self, ax=None, **kw):
        """Trade-off figure (see :func:`reliefvalve_lti.plotting.design.plot_tradeoff`); ``ax`` is a
        sequence of four axes or None.  Returns ``(axes, lines)``."""
        from .plotting.design import plot_tradeoff
        return plot_tradeoff(self, ax=ax, **kw)

    @json_ready
    def to_dict(self) -> dict:
        d = {"name": self.name, "values": self.values.tolist(), "flows": self.flows.tolist(),
             "model": self.model, "unit": self.unit,
             "metrics": {k: v.tolist() for k, v in self.metrics.items()},
             "worst_case": {k: self.worst(k).tolist() for k in self.metrics if METRIC_INFO[k][2]},
             "main_open": self.main_open.tolist(),
             "units": self.metric_units}
        if self.circuit is not None:
            d["circuit"] = self.circuit.to_dict()
        return d

    def to_csv(self, path=None) -> str:
        """Long-format CSV, one row per (value, flow), SI units."""
        F, V = np.meshgrid(self.flows, self.values, indexing="ij")
        cols = {self.name: V, "flow": F, "main_open": self.main_open.astype(int)}
        cols.update(self.metrics)
        return write_csv(path, cols)


def parameter_sweep(params=None, *, name: str = "d_r2", values=None, flows=None, model: str = "original",
                    nonlinear: bool = False, sim_options: dict | None = None, circuit=None, executor=None,
                    client=None, results_file=None, progress: bool | None = None,
                    chunk_size: int | None = None) -> SweepResult:
    """Sweep one parameter over a set of flows: stability, rapidity, immunity (and, with
    ``nonlinear=True``, step-response metrics from the batch simulator).

    Parameters
    ----------
    params : ValveParameters, optional
        Base parameter set, default Table 3.
    name : str
        The swept parameter (a field of :class:`ValveParameters`, or with a circuit
        ``"line_length"`` or ``"line_diameter"``).
    values : array_like, optional
        Its values (SI numbers or strings with units) [SI unit of the parameter]; default
        for ``d_r2``: 0.2-2.0 mm, 37 points.
    flows : array_like, optional
        Flows [m^3/s]; default 12 flows over :func:`~reliefvalve_lti.steady_state.default_flow_range`.
    model : {"original", "contrast"}
    nonlinear : bool
        Also simulate every (value, flow) step response (``reach_time``,
        ``settling_time``, ``ripple``).
    sim_options : dict, optional
        Passed to the simulator.
    circuit : Circuit, optional
        Sweep the valve in its circuit (:class:`reliefvalve_lti.circuit.Circuit`; ``V_A`` is the
        valve's own inlet chamber): the metrics are then the stability metrics of the coupled valve
        + line poles only (``max_real_part``, ``min_damping``, ``least_damped_frequency``; the
        paper's loop margins, bandwidths and immunities are those of the isolated valve), and with
        ``nonlinear=True`` the step-response metrics of the valve simulated in its circuit
        (:func:`reliefvalve_lti.batch.nonlinear_metrics` with ``circuit=``; with ``results_file``
        the simulated points go to ``results_file + ".nonlinear"``).  None (default): the isolated
        valve, results unchanged.
    executor, client, results_file, progress, chunk_size
        See :func:`reliefvalve_lti.study.run_points`.

    Returns
    -------
    SweepResult

    Examples
    --------
    >>> s = parameter_sweep(values=[0.2e-3, 0.8e-3], flows=[90 / 60e3], executor="serial")
    >>> bool(s.worst("min_damping")[0] < 0 < s.worst("min_damping")[1])
    True
    """
    check_model(model)
    base = resolve_params(params)
    if values is None:
        if name != "d_r2":
            raise ParameterError(f"values: give the values of {name!r} to sweep")
        values = np.linspace(*D_R2_RANGE, SWEEP_POINTS)
    name, values = axis_values(name, values, "name" if name == AXIS_FLOW else None)
    if name == AXIS_FLOW:
        raise ParameterError("name: sweep a parameter; flows are given with flows=")
    check_circuit_axes([name], circuit, option="name")
    if model == "contrast" and name in ("d_r2", "l_r2"):
        raise ReliefValveError(f"model: the contrast valve has no orifice R2, so sweeping {name} needs "
                               f"model='original'")
    if flows is None:
        flows = np.linspace(*default_flow_range(base), SWEEP_FLOWS)
    _, flows = axis_values(AXIS_FLOW, flows, "flows")
    F, V = np.meshgrid(flows, values, indexing="ij")
    fields = {name: V.ravel().copy()}
    if circuit is None:
        study = study_description("parameter_sweep", base, [[AXIS_FLOW, flows], [name, values]],
                                  flow=resolve_flow(base), model=model)
        task, options = "design", {"nonlinear": bool(nonlinear), "sim_options": sim_options}
    else:
        options = {"circuit": circuit.to_dict()}
        study = study_description("parameter_sweep", base, [[AXIS_FLOW, flows], [name, values]],
                                  flow=resolve_flow(base), model=model, extra=options)
        task = "linear"
    res = run_points(base, fields=fields, flows=F.ravel().copy(), task=task, model=model,
                     options=options, executor=executor,
                     client=client, results_file=results_file, study=study, progress=progress,
                     desc=f"sweep {name}", chunk_size=chunk_size)
    if circuit is not None and nonlinear:                     # the simulator, the valve fed through its line
        nl_options = dict(options, sim_options=dict(sim_options or {}))
        nl_study = dict(study, kind="parameter_sweep_nonlinear")
        res.update(run_points(base, fields=fields, flows=F.ravel().copy(), task="nonlinear", model=model,
                              options=nl_options, executor=executor, client=client,
                              results_file=None if results_file is None else f"{results_file}.nonlinear",
                              study=nl_study, progress=progress, desc=f"sweep {name} (simulated)"))
    shape = F.shape
    main_open = res.pop("main_open").reshape(shape).astype(bool)
    metrics = {k: v.reshape(shape) for k, v in res.items()}
    return SweepResult(name=name, values=values, flows=flows, metrics=metrics, main_open=main_open,
                       model=model, params=base, circuit=circuit)


def orifice_tradeoff(params=None, *, d_r2=None, flows=None, nonlinear: bool = False, **kw) -> SweepResult:
    """The orifice trade-off: :func:`parameter_sweep` over ``d_r2`` [m] (default 0.2-2.0 mm) and
    the operating flow range ``flows`` [m^3/s], original valve.  ``.plot()`` draws the trade-off figure."""
    return parameter_sweep(params, name="d_r2", values=d_r2, flows=flows, model="original", nonlinear=nonlinear, **kw)
