"""Simulating the nonlinear model, Eqs. (8)-(18), for a flow input: :func:`simulate`, and the
paper's scenarios (Sec. 5) :func:`simulate_step` (Figs. 17-21) and :func:`simulate_ramp` (Fig. 15).

Solver routes: :mod:`reliefvalve_lti.simulation.solvers`; metrics:
:mod:`reliefvalve_lti.simulation.metrics`; many parameter sets at once:
:mod:`reliefvalve_lti.simulation.batch`.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..errors import ParameterError, SimulationError
from ..linear_model import check_model, STATE_NAMES
from ..nonlinear_model import EVENT_TIME_TOL, STATE_INDEX, equilibrium_state, seat_forces
from ..parameters import resolve_params
from ..steady_state import check_stops, operating_point, resolve_flow
from .metrics import METRIC_NAMES, WINDOW, impact_metrics, step_metrics
from .profile import FlowProfile, check_flow, output_times
from .result import SimulationResult
from .solvers import (DEFAULT_RTOL, DEFAULT_ATOL, DEFAULT_DT_FIXED, check_solver_args, kernel_constants,
                      set_impact_window, warm_up, run_compiled, run_fixed, run_scipy, raise_failure, solver_info)
from .inlet_line import check_circuit, line_equilibrium, line_pack, with_port_compliance

__all__ = ["simulate", "simulate_step", "simulate_ramp"]


def _initial(params, model, flow0):
    """Initial state and seat modes: rest (zero pressure, both seated) for ``flow0 = 0``,
    else the equilibrium at ``flow0`` (main seated below the main-stage opening flow)."""
    n = len(STATE_NAMES[model])
    if flow0 == 0.0:
        return np.zeros(n), np.array([1, 1], dtype=np.int64)
    op = operating_point(params, flow=flow0, warn=False)
    z0 = equilibrium_state(params, flow=flow0, model=model, op=op)
    idx = STATE_INDEX[model]
    for name, stop in (("y", params.y_max), ("x", params.x_max)):
        if stop is not None and z0[idx[name]] > stop:   # a stop below the equilibrium (allow_implausible)
            z0[idx[name]] = stop
    return z0, np.array([0 if op.main_open else 1, 0 if op.pilot_open else 1], dtype=np.int64)


def _result(t_out, out, profile, model, scenario, t0, stats, solver, params, window, **extra):
    from . import kernels as K
    trace = step_metrics(t_out, out[:, 0], t_step=t0, window=window)
    trace["min_pressure"] = float(stats[K.S_PMIN])
    trace.update(impact_metrics(stats, trace["ripple"], trace["final_p_s"]))
    metrics = {k: trace[k] for k in METRIC_NAMES}
    return SimulationResult(t=t_out, states=out, model=model, scenario=scenario,
                            t_step=t0, metrics=metrics, solver=solver, params=params, profile=profile, **extra)


def simulate(params=None, *, model: str = "original", profile: FlowProfile | None = None,
             z0=None, seated=None, scenario: str = "custom", t_metrics: float | None = None,
             method: str = "rodas4", rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
             dt: float = DEFAULT_DT_FIXED, dt_out: float = 1e-5, window: float = WINDOW,
             max_steps: int = 2_000_000, h_max: float = 1e-2, event_tol: float = EVENT_TIME_TOL,
             circuit=None, line_order: int | None = None, line_band: float | None = None,
             line_tol: float | None = None, allow_implausible: bool = False) -> SimulationResult:
    """Simulate the nonlinear model for a piecewise-linear flow input, alone or fed through an inlet line.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (:func:`reliefvalve_lti.parameters.resolve_params`).
    model : {"original", "contrast"}
    profile : FlowProfile
        The flow ``Q(t)`` [m^3/s]; default the step 0 -> the default operating flow
        (90 L/min) at 50 ms.
    z0 : array_like, optional
        Initial state [SI]; default rest (zero flow at the start) or the equilibrium at
        the initial flow.  With a circuit the full state: the valve's states, then the line's
        modal states (e.g. ``final_state`` of an earlier run); the default is then rest, or
        the coupled equilibrium (the valve's equilibrium and the line's steady state for the
        initial flow and inlet pressure).
    seated : (bool, bool), optional
        Initial seat modes of (main, pilot); default from ``z0`` (seated where the
        opening is 0 and the net force holds the poppet).
    scenario : str
        Name stored in the result.
    t_metrics : float, optional
        Origin of the time metrics [s]; default the first change of the flow.
    method : {"rodas4", "LSODA", "Radau", "BDF", "fixed-rk"}
        See :mod:`reliefvalve_lti.simulation.solvers`.
    rtol, atol : float
        Tolerances of the adaptive methods [-] (``atol`` relative to
        :data:`~reliefvalve_lti.simulation.STATE_SCALE`).
    dt : float
        Step of ``"fixed-rk"`` [s]; default 1e-6 s (the paper's).
    dt_out : float
        Output sampling interval [s]; default 10 us.
    window : float
        Metrics window [s]; default 20 ms.
    max_steps : int
        Limit on attempted steps (compiled solver) [-].
    h_max : float
        Largest step [s].
    event_tol : float
        Time tolerance of the seat- and stop-event location [s].
    circuit : Circuit, optional
        Pump, source volume and inlet line (:class:`reliefvalve_lti.circuit.Circuit`); None
        (default) is the isolated valve, with results unchanged.  With a circuit the profile
        is the pump flow ``q_p``, ``params.V_A`` is the valve's own chamber, and the line is
        its modal model (:func:`reliefvalve_lti.line.modal_line`) linearised at the profile's
        final flow, coupled as in the linear model (see
        :mod:`reliefvalve_lti.simulation.inlet_line`).  ``method="rodas4"`` or, as a slow
        plain-Python reference, a scipy method; ``"fixed-rk"`` raises.
    line_order, line_band, line_tol : int, float, float, optional
        ``order``, ``band`` [rad/s] and ``tol`` [-] of :func:`reliefvalve_lti.line.modal_line`
        (None: its defaults).
    allow_implausible : bool
        Accept stroke stops (``y_max``, ``x_max``) below the equilibrium openings at the
        rated flow (:func:`reliefvalve_lti.steady_state.check_stops`).

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        For invalid solver settings, or when the solver cannot complete the run (the
        message names the parameter set and the time of failure).
    ParameterError
        For a stroke stop below the equilibrium opening, unless ``allow_implausible``.
    """
    check_model(model)
    p = resolve_params(params)
    profile = FlowProfile.step(resolve_flow(p, None)) if profile is None else profile
    check_solver_args(method, rtol, atol, dt_out)
    check_stops(p, allow_implausible=allow_implausible)
    if method == "fixed-rk" and not (math.isfinite(dt) and dt > 0):
        raise SimulationError(f"dt: value {dt!r} must be a positive step in s")
    t_out = output_times(profile, dt_out)
    q0 = float(profile.flows[0])
    if circuit is not None:
        check_circuit(circuit, method)
        return _simulate_circuit(p, model, profile, z0, seated, scenario, t_metrics, circuit, line_order, line_band,
                                 line_tol, t_out, rtol, atol, window, max_steps, h_max, event_tol, method)
    zi, si = _initial(p, model, q0)
    if z0 is not None:
        zi = np.asarray(z0, float)
        if zi.shape != (len(STATE_NAMES[model]),) or not np.all(np.isfinite(zi)):
            raise SimulationError(f"z0: expected {len(STATE_NAMES[model])} finite values for the {model} valve")
        if seated is None:
            F_y, F_x = seat_forces(z=zi, params=p, model=model)
            idx = STATE_INDEX[model]
            si = np.array([zi[idx["y"]] <= 0 and F_y <= 0, zi[idx["x"]] <= 0 and F_x <= 0], dtype=np.int64)
    if seated is not None:
        si = np.array([bool(seated[0]), bool(seated[1])], dtype=np.int64)
    if t_metrics is None:
        qk = np.asarray(profile.flows)
        tk = np.asarray(profile.times)
        ch = np.nonzero(qk != qk[0])[0]
        t_metrics = float(tk[ch[0] - 1]) if len(ch) else float(tk[0])
    if method in ("rodas4", "fixed-rk"):
        warm_up(method)
    start = time.perf_counter()
    t_window = float(t_out[-1]) - window          # seat impacts from here on count for the chatter flag
    if method == "rodas4":
        C = set_impact_window(kernel_constants(p)[None, :], t_window)
        OUT, STATS, ZF = run_compiled(C, model, zi[None, :], si[None, :], profile, t_out, rtol, atol,
                                       len(zi), max_steps, h_max, event_tol)
        out, stats, zf = OUT[0], STATS[0], ZF[0]
    elif method == "fixed-rk":
        out, stats, zf = run_fixed(set_impact_window(kernel_constants(p), t_window), model, zi, si, profile, t_out,
                                  dt, len(zi))
    else:
        out, stats, zf = run_scipy(p, model, zi, si, profile, t_out, method, rtol, atol, t_window=t_window)
    wall = time.perf_counter() - start
    if stats[0] != 0:
        raise_failure(stats, p, model, f"{scenario}, method {method}")
    from . import kernels as K
    return _result(t_out, out, profile, model, scenario, t_metrics,
                   stats, solver_info(method, rtol, atol, dt, stats, wall), p, window,
                   final_state=np.array(zf, float), final_seated=(bool(stats[K.S_SEATY]), bool(stats[K.S_SEATX])))


def _metrics_origin(profile, t_metrics):
    if t_metrics is None:
        qk = np.asarray(profile.flows)
        tk = np.asarray(profile.times)
        ch = np.nonzero(qk != qk[0])[0]
        t_metrics = float(tk[ch[0] - 1]) if len(ch) else float(tk[0])
    return t_metrics


def _simulate_circuit(p, model, profile, z0, seated, scenario, t_metrics, circuit, line_order, line_band, line_tol,
                      t_out, rtol, atol, window, max_steps, h_max, event_tol, method="rodas4"):
    """:func:`simulate` with the inlet line's modal states appended (compiled RODAS4, or the
    plain-Python reference with a scipy method)."""
    from . import kernels as K
    nv = len(STATE_NAMES[model])
    q_final = float(profile.flows[-1])
    pack = line_pack(p, circuit=circuit, flow=q_final, line_order=line_order, line_band=line_band,
                     line_tol=line_tol)
    nl = int(pack.nl[0])
    q0 = float(profile.flows[0])
    zv, si = _initial(p, model, q0)
    if z0 is None:
        zi = np.zeros(nv + nl)
        zi[:nv] = zv
        if q0 > 0:
            zi[nv:] = line_equilibrium(pack, q0, zv[0])[0, :nl]
    else:
        zi = np.asarray(z0, float)
        if zi.shape != (nv + nl,) or not np.all(np.isfinite(zi)):
            raise SimulationError(f"z0: expected {nv + nl} finite values ({nv} states of the {model} valve and "
                                  f"{nl} of the {nl // 2}-mode line)")
        if seated is None:
            F_y, F_x = seat_forces(z=zi[:nv], params=p, model=model)
            idx = STATE_INDEX[model]
            si = np.array([zi[idx["y"]] <= 0 and F_y <= 0, zi[idx["x"]] <= 0 and F_x <= 0], dtype=np.int64)
    if seated is not None:
        si = np.array([bool(seated[0]), bool(seated[1])], dtype=np.int64)
    t_metrics = _metrics_origin(profile, t_metrics)
    if method == "rodas4":
        warm_up("rodas4")
        start = time.perf_counter()
        C = with_port_compliance(set_impact_window(kernel_constants(p)[None, :], float(t_out[-1]) - window), p,
                                 pack.C_res)
        OUT, STATS, ZF = run_compiled(C, model, zi[None, :], si[None, :], profile, t_out, rtol, atol, nv, max_steps,
                                      h_max, event_tol, line=pack, pump_pressure=True)
        wall = time.perf_counter() - start
        out, p1, stats, zf = OUT[0, :, :nv], OUT[0, :, nv], STATS[0], ZF[0]
    else:
        Al, Bl, Cl, Dl = pack.modal.uniform().matrices()
        line = (Al[0], Bl[0], Cl[0], Dl[0])
        p_eff = p.replace(V_A=p.V_A + p.E * float(pack.C_res[0]))      # E / (V_A + E C_res), as the kernel
        start = time.perf_counter()
        full, stats, zf = run_scipy(p_eff, model, zi, si, profile, t_out, method, rtol, atol, line=line,
                                    line_scale=pack.scale[0, :nl], t_window=float(t_out[-1]) - window)
        wall = time.perf_counter() - start
        out = full[:, :nv]
        p1 = full[:, nv:] @ Cl[0, 0] + Dl[0, 0, 0] * profile(t_out) + Dl[0, 0, 1] * full[:, 0]
    if stats[0] != 0:
        raise_failure(stats, p, model, f"{scenario}, method {method}, {circuit.describe()}")
    solver = solver_info(method, rtol, atol, None, stats, wall)
    solver.update(line_order=int(pack.orders[0]), line_states=nl)
    line = {"order": int(pack.orders[0]), "states": nl, "residual_compliance": float(pack.C_res[0]),
            "flow": q_final}
    return _result(t_out, out, profile, model, scenario, t_metrics, stats, solver, p, window,
                   pump_pressure=p1, circuit=circuit, final_state=np.array(zf, float),
                   final_seated=(bool(stats[K.S_SEATY]), bool(stats[K.S_SEATX])), line=line)


def simulate_step(params=None, *, model: str = "original", flow: float | None = None,
                  t_step: float = 0.05, t_end: float = 0.15, flow_initial: float = 0.0, **solver) -> SimulationResult:
    """Response to a flow step ``flow_initial -> flow`` at ``t_step`` (Figs. 17-21).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    model : {"original", "contrast"}
    flow : float, optional
        Flow after the step [m^3/s]; default the operating flow
        (:func:`reliefvalve_lti.steady_state.resolve_flow`, 90 L/min).
    t_step : float
        Time of the step [s]; default 50 ms (Sec. 5.4).
    t_end : float
        End of the run [s]; default 150 ms.
    flow_initial : float
        Flow before the step [m^3/s]; 0 (default) starts from rest (zero pressure, both
        poppets seated), a positive flow from the equilibrium at that flow.
    **solver
        ``method, rtol, atol, dt, dt_out, window, max_steps, h_max, event_tol, allow_implausible`` and the
        circuit options ``circuit, line_order, line_band, line_tol`` of :func:`simulate`
        (with a circuit, ``flow`` is the pump flow and the run starts at rest or at the
        coupled equilibrium at ``flow_initial``).

    Returns
    -------
    SimulationResult
        Traces and :data:`~reliefvalve_lti.simulation.METRIC_NAMES` metrics (reach
        time etc. from ``t_step``).

    Examples
    --------
    >>> r = simulate_step(model="contrast")
    >>> round(r.metrics["final_p_s"] / 1e6, 2)     # the static operating point at 90 L/min
    23.12
    """
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    check_flow(flow, "flow")
    check_flow(flow_initial, "flow_initial", allow_zero=True)
    profile = FlowProfile.step(flow, t_step=t_step, t_end=t_end, flow_initial=flow_initial)
    return simulate(p, model=model, profile=profile, scenario="step", t_metrics=t_step, **solver)


def check_hold(t_hold, name="t_hold", *, window=WINDOW):
    """Refuse a hold after the ramp [s] shorter than the metrics window ``window`` [s] (default the
    last 20 ms): the ripple and frequencies of the window would then measure the ramp itself."""
    if not (np.isfinite(t_hold) and t_hold >= window - 1e-12):
        raise ParameterError(f"{name}: {t_hold * 1e3:g} ms is shorter than the {window * 1e3:g} ms window of the "
                             f"metrics (its ripple would be the ramp's); hold at least {window * 1e3:g} ms")


def simulate_ramp(params=None, *, model: str = "original", flow: float | None = None,
                  t_ramp: float = 1.0, t_hold: float = 0.05, flow_initial: float = 0.0, t_start: float = 0.0,
                  **solver) -> SimulationResult:
    """Response to a flow ramp ``flow_initial -> flow`` over ``t_ramp`` (Fig. 15, p-Q characteristic).

    The flow is held at ``flow_initial`` until ``t_start``, rises linearly to ``flow``
    at ``t_start + t_ramp`` and is held for ``t_hold``; the metrics window (last 20 ms)
    then lies at the final flow, so ``metrics["ripple"]`` is the fluctuation amplitude
    near the rated point.  The paper does not give its ramp rate ("gradually
    increased"); the default 1 s ramp (90 L/min per second) is slow against every
    time constant of the valve (chamber A: ``V_A / (E dQ/dp_s)`` = 48 ms at 90 L/min,
    Table 3), so that away from the pilot cracking transient the response follows
    the static curve (see :meth:`SimulationResult.static_deviation`).

    Parameters
    ----------
    params, model, flow, flow_initial :
        As :func:`simulate_step` [m^3/s].
    t_ramp : float
        Duration of the ramp [s]; default 1 s.
    t_hold : float
        Hold at ``flow`` after the ramp [s]; default 50 ms.
    t_start : float
        Start of the ramp [s]; default 0.
    **solver
        As :func:`simulate` (incl. ``circuit``, ``line_order``, ``line_band``, ``line_tol``).
    """
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    check_flow(flow, "flow")
    check_flow(flow_initial, "flow_initial", allow_zero=True)
    check_hold(t_hold, window=solver.get("window", WINDOW))
    profile = FlowProfile.ramp(flow, t_ramp=t_ramp, t_hold=t_hold, flow_initial=flow_initial, t_start=t_start)
    return simulate(p, model=model, profile=profile, scenario="ramp", t_metrics=t_start, **solver)

