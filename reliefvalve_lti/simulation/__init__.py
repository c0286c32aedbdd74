"""Nonlinear time-domain simulation of the valve, Eqs. (8)-(18): scenarios, metrics, batches, checks.

The model is :mod:`reliefvalve_lti.nonlinear_model` (both valves, seat contact as a
hybrid model with located events).  This package integrates it for the paper's
scenarios (Sec. 5):

* :func:`simulate_step` -- the flow stepped from 0 to 90 L/min at ``t = 50 ms`` from
  rest (Figs. 17-21), or from an equilibrium at ``flow_initial`` (small-step
  linear-vs-nonlinear checks);
* :func:`simulate_ramp` -- the flow ramped from 0 to 90 L/min (Fig. 15, p-Q
  characteristic), compared with the static curve of
  :func:`reliefvalve_lti.steady_state.static_characteristic`;
* :func:`simulate` -- any piecewise-linear flow :class:`FlowProfile`;
* :func:`simulate_batch` -- many parameter sets in one call, in parallel over the
  cores, optionally metrics only (no traces stored), for design sweeps;
* :func:`simulate_line` -- the inlet line ended by a fixed orifice (water hammer, the decay
  of the line's modes): the validation case of the line in the simulator;
* :func:`step_metrics` -- the time-domain metrics of a step response (reach time,
  settling time, overshoot, ripple, ...);
* :func:`linear_step_comparison`, :func:`charging_time_bound`,
  :func:`stiffness_report` -- checks against the linear model and bounds.

Stroke stops and impacts (beyond the paper): with ``ValveParameters(y_max=..., x_max=...,
restitution=e)`` a poppet reaching its seat or its stop leaves with ``-e v``, or is held there
when the rebound would be slower than 1 mm/s (always for ``e = 0``, the paper's perfectly
inelastic seat contact) while its net force keeps it there.  All three solver routes apply the
same law (kernels: located events; fixed-step RK: projection; scipy: terminal events).  The
metrics count the seat and stop impacts of both poppets, flag ``chatter`` (3 or more seat
impacts of one poppet within the metrics window while ``p_s`` oscillates) and give the
``dominant_frequency`` (FFT peak) of ``p_s`` in the window; definitions in
:mod:`reliefvalve_lti.simulation.metrics`.

The inlet line in the simulator
-------------------------------
Every scenario takes ``circuit=`` (:class:`reliefvalve_lti.circuit.Circuit`; None, the default,
is the isolated valve with results unchanged bit for bit): the pump flow then feeds the valve
through the line's modal model (:func:`reliefvalve_lti.line.modal_line`), appended to the
valve's states in the compiled RODAS4 kernel and coupled as the linear model couples them
(``valve.Q = line.Q_2``, ``line.p_2 = valve.p_s``, the residual compliance in chamber A).  The
simulator's Jacobian at an equilibrium is therefore the coupled linear model's ``A`` matrix, and
the small-signal growth rate of a simulation agrees with
:func:`reliefvalve_lti.linear_model.poles` (``circuit=``) by construction: the reason for the
modal route rather than the method of characteristics.  The line's turbulent friction is
linearised at the run's final flow.  Details: :mod:`reliefvalve_lti.simulation.inlet_line`.

The comparison with the paper's numbers (verdicts) is
:func:`reliefvalve_lti.reproduction.simulation.paper_comparison`.

Modules
-------
``scenarios``
    :func:`simulate`, :func:`simulate_step`, :func:`simulate_ramp`.
``batch``
    :func:`simulate_batch`, :class:`BatchResult`.
``result``
    :class:`SimulationResult`.
``inlet_line``
    The line's modal states in the kernel (packing, coupled equilibrium), :func:`simulate_line`.
``profile``
    :class:`FlowProfile`, the flow input.
``metrics``
    :func:`step_metrics` and the metric definitions.
``solvers``
    The solver routes (compiled RODAS4, scipy ``solve_ivp``, fixed-step RK), their
    tolerances and the packing of the parameters for the kernels.
``kernels``
    The numba kernels (RODAS4, fixed-step Dormand-Prince, metrics), compiled once and
    cached on disk (``cache=True``); not public API.
``dormand_prince``
    The Dormand-Prince tableau (one copy) and its stability function.
``checks``
    Linear-step comparison, charging-time bound, stiffness report.

Solver: see :mod:`reliefvalve_lti.simulation.solvers`.  Every run checks the solver
status: a run that cannot be completed (step size underflow, too many steps,
non-finite or diverging state) raises :class:`~reliefvalve_lti.errors.SimulationError`
naming the parameter set.

Examples
--------
>>> from reliefvalve_lti.simulation import simulate_step
>>> r = simulate_step(model="contrast")                # 0 -> 90 L/min at 50 ms, Table 3
>>> round(r.metrics["final_p_s"] / 1e6, 2), r.metrics["reach_time"] > charging_time_bound()
(23.12, True)
"""
from .profile import FlowProfile
from .solvers import (METHODS, DEFAULT_RTOL, DEFAULT_ATOL, DEFAULT_DT_FIXED, STATE_SCALE, kernel_constants, warm_up,
                      CompilationWarning, COMPILE_SECONDS, kernels_cached)
from .metrics import step_metrics, METRIC_NAMES, METRIC_UNITS, WINDOW
from .result import SimulationResult
from .scenarios import simulate, simulate_step, simulate_ramp
from .batch import simulate_batch, BatchResult
from .inlet_line import simulate_line
from .checks import linear_step_comparison, charging_time_bound, stiffness_report
from .dormand_prince import DP_REAL_STABILITY

__all__ = ["simulate", "simulate_step", "simulate_ramp", "simulate_batch", "simulate_line", "SimulationResult",
           "BatchResult", "FlowProfile", "step_metrics", "METHODS", "DEFAULT_RTOL", "DEFAULT_ATOL",
           "DEFAULT_DT_FIXED", "STATE_SCALE", "METRIC_NAMES", "METRIC_UNITS", "WINDOW", "charging_time_bound",
           "kernel_constants", "linear_step_comparison", "stiffness_report", "warm_up", "DP_REAL_STABILITY",
           "CompilationWarning", "COMPILE_SECONDS", "kernels_cached"]
