"""Nonlinear time-domain simulation of the valve, Eqs. (8)-(18): scenarios, metrics, batches.

The model is :mod:`reliefvalve_lti.nonlinear_model` (both valves, seat contact as a
hybrid model with located events).  This module integrates it for the paper's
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
* :func:`paper_comparison` -- the response times and fluctuation amplitudes of
  Sec. 5 against the model, with bounds computed from the model where Table 3
  cannot produce the paper's number.

Solver
------
The system is stiff: the pressure equalisation of chambers B and C through R2 is a
real pole near ``-E G_r (1/V_B + 1/V_C)`` (-1.3e6 rad/s at Table 3, growing as
``d_r2^4``: -2e7 rad/s at 1.6 mm), chamber C alone has microsecond time constants,
while a run spans 0.15 s and the interesting dynamics are the poppets' (1e3 to 2e4
rad/s) and chamber A's (20 rad/s).  Explicit methods are limited by stability, not
accuracy, to steps of ``~2.8/|lambda_max|``; the default method is therefore
implicit:

``method="rodas4"`` (default)
    RODAS4 (Hairer & Wanner), an L-stable, stiffly accurate Rosenbrock method of
    order 4 with an embedded order-3 error estimate and order-3 dense output,
    with the analytic Jacobian of Eqs. (8)-(18), compiled with numba
    (:mod:`reliefvalve_lti._kernels`, ``cache=True``).  Rosenbrock methods need no
    Newton iteration (one LU of a 7 x 7 matrix per step, six right-hand sides),
    which suits a small system with a cheap exact Jacobian and frequent restarts at
    the seat events.  Batches run in parallel over the cores (``numba.prange``).
    Why numba: the right-hand side is ~60 flops, so a Python-level solver spends
    >99 % of its time in interpreter overhead; compiling the whole integrator
    removes it (see ``bench/bench_simulation.py``).  The compile takes ~10-20 s once
    and is cached on disk.
``method="LSODA" | "Radau" | "BDF"``
    ``scipy.integrate.solve_ivp`` on the plain-Python right-hand side
    :class:`reliefvalve_lti.nonlinear_model.PlainRHS`, with the seat contacts as
    terminal events: an independent route (used to test the compiled solver) and
    the benchmark baseline.
``method="fixed-rk"``
    The paper's approach (Sec. 5.1): the Dormand-Prince formula of ode45 at a fixed
    step ``dt`` (default 1e-6 s), seat contact by projection after each step.  It is
    stable only while ``dt |lambda_max| <~ 3.3``; when it blows up a
    :class:`~reliefvalve_lti.errors.SimulationError` is raised (never a bad trace).

Tolerances: ``rtol`` is relative; ``atol`` is relative to the state scales
:data:`STATE_SCALE` (10 MPa for pressures, 1 mm for openings, 1 m/s for
velocities), i.e. the absolute tolerance of a pressure is ``atol * 1e7`` Pa.  The
defaults meet an error of 0.1 % of the final ``p_s`` with a wide margin (measured
in ``tests/test_simulation.py`` against a reference at ``rtol = 1e-11``).

Every run checks the solver status: a run that cannot be completed (step size
underflow, too many steps, non-finite or diverging state) raises
:class:`~reliefvalve_lti.errors.SimulationError` naming the parameter set.

Metrics (:func:`response_metrics`, SI units)
--------------------------------------------
With ``t_0`` the time of the step (ramp: its start), ``W`` the window (default
the last 20 ms of the run):

``final_p_s`` [Pa]
    Mean of ``p_s`` over the last ``W`` (the set value the valve settles at).
``reach_time`` [s]
    From ``t_0`` until ``p_s`` first reaches 98 % of ``final_p_s`` (linear
    interpolation between samples); NaN if it never does.  The paper's "response
    time" (Sec. 5.4).
``settling_time`` [s]
    From ``t_0`` until ``p_s`` enters the band ``final_p_s +- 2 %`` for the last time
    (0 if it never leaves it after ``t_0``).
``overshoot`` [-]
    ``(max p_s after t_0 - final_p_s) / final_p_s``, 0 if there is none.
``peak_p_s`` [Pa]
    ``max p_s`` after ``t_0``.
``ripple`` [Pa]
    Peak-to-peak of ``p_s`` over the last ``W``: the paper's "pressure fluctuation
    amplitude" (Sec. 5.3).
``oscillation_frequency`` [rad/s]
    Of a sustained oscillation of ``p_s`` in the last ``W``, from the crossings of its
    mean; NaN when there is none (ripple below ``1e-3 final_p_s``, or the second half
    of the window has less than half the ripple of the first, i.e. a decaying
    transient).
``min_pressure`` [Pa]
    Lowest chamber pressure over the run (the model has no cavitation; negative
    values flag a transient outside its validity).
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .export import write_csv
from .errors import SimulationError, ReliefValveError
from .linear_model import check_model, STATE_NAMES
from .nonlinear_model import (PlainRHS, DP_REG, EVENT_TIME_TOL, STATE_INDEX, equilibrium_state)
from .parameters import ValveParameters, ParameterBatch
from .steady_state import RATED_FLOW, operating_point, flow_force_coefficients, static_characteristic

__all__ = ["simulate", "simulate_step", "simulate_ramp", "simulate_batch", "SimulationResult",
           "BatchResult", "FlowProfile", "response_metrics", "METHODS", "DEFAULT_RTOL", "DEFAULT_ATOL",
           "STATE_SCALE", "METRIC_NAMES", "charging_time_bound", "paper_comparison", "ComparisonRow",
           "kernel_constants", "linear_step_comparison", "stiffness_report", "warm_up"]

METHODS = ("rodas4", "LSODA", "Radau", "BDF", "fixed-rk")
"""Integration methods (see the module docstring)."""

DEFAULT_RTOL = 1e-6
"""Default relative tolerance of the adaptive methods."""

DEFAULT_ATOL = 1e-6
"""Default absolute tolerance, relative to :data:`STATE_SCALE`."""

DEFAULT_DT_FIXED = 1e-6
"""Step of ``method="fixed-rk"``, the paper's 1e-6 s (Sec. 5.1) [s]."""

STATE_SCALE = {"p": 1e7, "y": 1e-3, "v": 1.0}
"""Scales of pressures [Pa], openings [m] and velocities [m/s] for ``atol`` and the solver."""

METRIC_NAMES = ("final_p_s", "reach_time", "settling_time", "overshoot", "peak_p_s", "ripple",
                "oscillation_frequency", "min_pressure")
"""Keys of ``SimulationResult.metrics`` (see the module docstring for definitions)."""

WINDOW = 0.02
"""Default metrics window: the last 20 ms of a run [s]."""

L_PER_MIN = 60e3


# -------------------------------------------------------------------------------------------
# flow input
# -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FlowProfile:
    """Piecewise-linear flow ``Q(t) = Q_p - Q_L`` into chamber A.

    ``times`` [s] non-decreasing, ``flows`` [m^3/s]; two equal consecutive times make
    a jump.  The solvers never step across a knot.
    """

    times: tuple
    flows: tuple

    def __post_init__(self):
        t = np.asarray(self.times, float)
        q = np.asarray(self.flows, float)
        if t.ndim != 1 or t.shape != q.shape or len(t) < 2:
            raise SimulationError("flow profile: times and flows must be equal-length sequences of >= 2 values")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise SimulationError("flow profile: times and flows must be finite")
        if np.any(np.diff(t) < 0) or t[-1] <= t[0]:
            raise SimulationError(f"flow profile: times {t.tolist()} must be non-decreasing and span a positive interval")
        if np.any(q < 0):
            raise SimulationError(f"flow profile: flow {q.min():g} m^3/s is negative; expected flows >= 0")

    @classmethod
    def step(cls, flow=RATED_FLOW, t_step=0.05, t_end=0.15, flow_initial=0.0) -> "FlowProfile":
        """``flow_initial`` until ``t_step``, then ``flow`` until ``t_end`` [m^3/s, s]."""
        if not 0.0 <= t_step < t_end:
            raise SimulationError(f"t_step: {t_step!r} s must satisfy 0 <= t_step < t_end = {t_end!r} s")
        return cls((0.0, t_step, t_step, t_end), (flow_initial, flow_initial, flow, flow))

    @classmethod
    def ramp(cls, flow=RATED_FLOW, t_ramp=1.0, t_hold=0.05, flow_initial=0.0, t_start=0.0) -> "FlowProfile":
        """Hold ``flow_initial`` until ``t_start``, ramp to ``flow`` over ``t_ramp``, hold ``t_hold``."""
        if not (t_ramp > 0 and t_hold >= 0 and t_start >= 0):
            raise SimulationError(f"ramp: t_ramp = {t_ramp!r} s must be > 0, t_hold = {t_hold!r} s and "
                                  f"t_start = {t_start!r} s >= 0")
        return cls((0.0, t_start, t_start + t_ramp, t_start + t_ramp + t_hold),
                   (flow_initial, flow_initial, flow, flow))

    @property
    def t_end(self) -> float:
        return float(self.times[-1])

    def __call__(self, t):
        """Flow at times ``t`` [m^3/s] (right-continuous at a jump)."""
        t = np.asarray(t, float)
        tk = np.asarray(self.times, float)
        qk = np.asarray(self.flows, float)
        idx = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
        t0, t1, q0, q1 = tk[idx], tk[idx + 1], qk[idx], qk[idx + 1]
        span = np.where(t1 > t0, t1 - t0, 1.0)
        frac = np.clip(np.where(t1 > t0, (t - t0) / span, 1.0), 0.0, 1.0)
        return q0 + frac * (q1 - q0)


# -------------------------------------------------------------------------------------------
# packing for the kernels
# -------------------------------------------------------------------------------------------
def kernel_constants(params) -> np.ndarray:
    """Constants vector(s) of :mod:`reliefvalve_lti._kernels` for a parameter set or batch.

    Returns shape ``(NC,)`` for a :class:`ValveParameters`, ``(m, NC)`` for a
    :class:`ParameterBatch` or a sequence of sets.
    """
    from . import _kernels as K
    p = _as_batch(params) if not isinstance(params, ValveParameters) else params
    K_D, K_G = flow_force_coefficients(p)
    rq = np.sqrt(2.0 / np.asarray(p.rho, float))
    cols = {
        K.I_EVA: p.E / p.V_A, K.I_EVB: p.E / p.V_B, K.I_EVC: p.E / p.V_C, K.I_EVBC: p.E / (p.V_B + p.V_C),
        K.I_A1: p.A_1, K.I_A2: p.A_2,
        K.I_CY: p.C_d1 * np.pi * p.d_1 * np.sin(p.alpha) * rq,                      # Eq. (3)
        K.I_CR1: p.C_r1 * np.pi * p.d_r1 ** 2 / 4 * rq,                              # Eq. (4)
        K.I_CX: p.C_d2 * np.pi * p.d_2 * np.sin(p.beta) * rq,                        # Eq. (7)
        K.I_GR: p.G_r,                                                               # Eq. (6)
        K.I_K1: p.k_1, K.I_Y0: p.y_0, K.I_K2: p.k_2, K.I_X0: p.x_0, K.I_KD: K_D, K.I_KG: K_G,
        K.I_M1: p.m_1, K.I_M2: p.m_2,
        K.I_FM1: p.mu * p.A_m / p.delta_1,                                           # Eq. (11)
        K.I_FT1: p.C_d1 * np.pi * p.d_1 * p.l_1 * np.sin(p.alpha) * np.sqrt(2 * np.asarray(p.rho, float)),  # Eq. (12)
        K.I_FM2: p.mu * p.A_p / p.delta_2,                                           # Eq. (17)
        K.I_FT2: p.C_d2 * np.pi * p.d_2 * p.l_2 * np.sin(p.beta) * np.sqrt(2 * np.asarray(p.rho, float)),   # Eq. (18)
        K.I_REG: DP_REG,
    }
    shape = np.shape(p.E)
    c = np.zeros(shape + (K.NC,))
    for i, v in cols.items():
        c[..., i] = v
    return c.reshape(-1, K.NC) if shape else c


def _as_batch(params) -> ParameterBatch:
    if isinstance(params, ParameterBatch):
        return params
    if isinstance(params, ValveParameters):
        return ParameterBatch.stack([params])
    sets = list(params)
    if not sets:
        raise SimulationError("params: empty list of parameter sets")
    for i, s in enumerate(sets):
        if not isinstance(s, ValveParameters):
            raise SimulationError(f"params[{i}]: expected a ValveParameters, got {type(s).__name__}")
    return ParameterBatch.stack(sets)


def _scales(model):
    names = STATE_NAMES[model]
    return np.array([STATE_SCALE["p"] if n.startswith("p") else
                     (STATE_SCALE["v"] if n.startswith("d") else STATE_SCALE["y"]) for n in names])


def _describe(params) -> str:
    """Name a parameter set by its differences from Table 3 (SI)."""
    try:
        diffs = params.differences()
    except AttributeError:
        return "a parameter set"
    if not diffs:
        return "Table 3 parameters"
    return "parameters " + ", ".join(f"{k}={v[0]:.6g}" for k, v in diffs.items()) + " (SI; others Table 3)"


def _initial(params, model, flow0):
    """Initial state and seat modes: rest (zero pressure, both seated) for ``flow0 = 0``,
    else the equilibrium at ``flow0`` (main seated below the main-stage opening flow)."""
    n = len(STATE_NAMES[model])
    if flow0 == 0.0:
        return np.zeros(n), np.array([1, 1], dtype=np.int64)
    op = operating_point(params, flow0, warn=False)
    z0 = equilibrium_state(params, flow0, model, op)
    return z0, np.array([0 if op.main_open else 1, 0 if op.pilot_open else 1], dtype=np.int64)


def _check_solver_args(method, rtol, atol, dt_out):
    if method not in METHODS:
        raise SimulationError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    for name, v in (("rtol", rtol), ("atol", atol), ("dt_out", dt_out)):
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
            raise SimulationError(f"{name}: value {v!r} must be a positive number")
    if rtol < 1e-13:
        raise SimulationError(f"rtol: value {rtol!r} is below 1e-13, beyond double precision")


# -------------------------------------------------------------------------------------------
# runners: compiled RODAS4, compiled fixed-step RK, scipy solve_ivp
# -------------------------------------------------------------------------------------------
_WARM = set()


def warm_up(kind: str = "rodas4") -> float:
    """Load (or compile, the first time on this machine) a compiled kernel; return the seconds taken.

    Called before the first timed run, so ``solver["wall_time"]`` measures the
    integration alone.  ``kind``: ``"rodas4"`` or ``"fixed-rk"``.
    """
    if kind in _WARM:
        return 0.0
    from . import _kernels as K
    start = time.perf_counter()
    p = ValveParameters()
    prof = FlowProfile((0.0, 1e-6), (0.0, 0.0))
    t_out = np.array([0.0, 1e-6])
    z0 = np.zeros(7)
    seat = np.ones(2, dtype=np.int64)
    if kind == "rodas4":
        C = kernel_constants(p)[None, :]
        t4 = np.linspace(0.0, 1.0, 4)
        K.metrics_many(t4, np.zeros((1, 4)), 0.0, 0.5, np.zeros((1, K.NM)))
        K.metrics_kernel(t4, np.zeros(4), 0.0, 0.5, np.zeros(K.NM))
        K.integrate_rodas(kernel_constants(p), 0, z0, seat, np.asarray(prof.times), np.asarray(prof.flows), t_out,
                          1e-6, 1e-6, _scales("original"), 1e-7, 1e-3, 100, 1e-9, np.zeros((2, 1)),
                          np.zeros(K.NSTAT), np.zeros(7))
        K.integrate_many_metrics(C, 0, z0[None, :], seat[None, :], np.asarray(prof.times), np.asarray(prof.flows),
                                 t_out, 1e-6, 1e-6, _scales("original")[None, :], 1e-7, 1e-3, 100, 1e-9, 0.0, 0.5,
                                 np.zeros((1, K.NM)), np.zeros((1, K.NSTAT)), np.zeros((1, 7)))
        K.integrate_many(C, 0, z0[None, :], seat[None, :], np.asarray(prof.times), np.asarray(prof.flows), t_out,
                         1e-6, 1e-6, _scales("original")[None, :], 1e-7, 1e-3, 100, 1e-9,
                         np.zeros((1, 2, 1)), np.zeros((1, K.NSTAT)), np.zeros((1, 7)))
    else:
        K.integrate_fixed(kernel_constants(p), 0, z0, seat, np.asarray(prof.times), np.asarray(prof.flows), t_out,
                          1e-6, np.zeros((2, 1)), np.zeros(K.NSTAT), np.zeros(7))
    _WARM.add(kind)
    return time.perf_counter() - start


def _run_compiled(C, model, Z0, SEAT0, profile, t_out, rtol, atol, n_store, max_steps, h_max, evt_tol):
    from . import _kernels as K
    m, n = Z0.shape
    sc = np.broadcast_to(_scales(model), (m, n)).copy()
    OUT = np.zeros((m, len(t_out), n_store))
    STATS = np.zeros((m, K.NSTAT))
    ZF = np.zeros((m, n))
    if m == 1:      # one run: the serial kernel (a parallel launch costs more than it saves)
        K.integrate_rodas(np.ascontiguousarray(C[0]), 0 if model == "original" else 1, np.ascontiguousarray(Z0[0]),
                          np.ascontiguousarray(SEAT0[0], dtype=np.int64), np.asarray(profile.times, float),
                          np.asarray(profile.flows, float), t_out, float(rtol), float(atol), sc[0], 1e-7,
                          float(h_max), int(max_steps), float(evt_tol), OUT[0], STATS[0], ZF[0])
        return OUT, STATS, ZF
    K.integrate_many(np.ascontiguousarray(C), 0 if model == "original" else 1, np.ascontiguousarray(Z0),
                     np.ascontiguousarray(SEAT0, dtype=np.int64), np.asarray(profile.times, float),
                     np.asarray(profile.flows, float), t_out, float(rtol), float(atol), sc, 1e-7, float(h_max),
                     int(max_steps), float(evt_tol), OUT, STATS, ZF)
    return OUT, STATS, ZF


def _run_compiled_metrics(C, model, Z0, SEAT0, profile, t_out, rtol, atol, max_steps, h_max, evt_tol, t0, window):
    from . import _kernels as K
    m, n = Z0.shape
    sc = np.broadcast_to(_scales(model), (m, n)).copy()
    METRICS = np.zeros((m, K.NM))
    STATS = np.zeros((m, K.NSTAT))
    ZF = np.zeros((m, n))
    K.integrate_many_metrics(np.ascontiguousarray(C), 0 if model == "original" else 1, np.ascontiguousarray(Z0),
                             np.ascontiguousarray(SEAT0, dtype=np.int64), np.asarray(profile.times, float),
                             np.asarray(profile.flows, float), t_out, float(rtol), float(atol), sc, 1e-7,
                             float(h_max), int(max_steps), float(evt_tol), float(t0), float(window), METRICS,
                             STATS, ZF)
    return STATS, {k: METRICS[:, i] for i, k in enumerate(K.METRIC_KEYS)}


def _run_fixed(c, model, z0, seat0, profile, t_out, dt, n_store):
    from . import _kernels as K
    n = len(z0)
    out = np.zeros((len(t_out), n_store))
    stats = np.zeros(K.NSTAT)
    zf = np.zeros(n)
    K.integrate_fixed(c, 0 if model == "original" else 1, z0.astype(float), seat0.astype(np.int64),
                      np.asarray(profile.times, float), np.asarray(profile.flows, float), t_out, float(dt),
                      out, stats, zf)
    return out, stats, zf


def _run_scipy(params, model, z0, seat0, profile, t_out, method, rtol, atol, max_events=100000):
    """Hybrid integration with ``solve_ivp``: the seat contacts are terminal events."""
    from scipy.integrate import solve_ivp
    from . import _kernels as K
    f = PlainRHS(params, model)
    f.seat_y, f.seat_x = bool(seat0[0]), bool(seat0[1])
    n = len(z0)
    iy, ix = f.iy, f.ix
    atol_v = atol * _scales(model)
    out = np.zeros((len(t_out), n))
    stats = np.zeros(K.NSTAT)
    z = np.array(z0, float)
    ko = 0
    t = float(profile.times[0])
    while ko < len(t_out) and t_out[ko] <= t:
        out[ko] = z
        ko += 1
    pmin = min(z[0], z[1], z[2] if model == "original" else z[1])
    tk, qk = profile.times, profile.flows
    n_events = 0

    # thresholds a hair beyond zero, so that an event function is never exactly 0 at the
    # start of a segment (just after an impact or a lift-off), where scipy's root
    # bracketing would otherwise fail
    y_eps, f_eps = 1e-15, 1e-12     # [m], [N]

    def ev_y(t, z):
        return z[iy] + y_eps

    def ev_fy(t, z):
        return f.force_y(z) - f_eps

    def ev_x(t, z):
        return z[ix] + y_eps

    def ev_fx(t, z):
        return f.force_x(z) - f_eps

    for e, d in ((ev_y, -1), (ev_fy, 1), (ev_x, -1), (ev_fx, 1)):
        e.terminal = True
        e.direction = d
    status = 0
    for seg in range(len(tk) - 1):
        ta, tb = float(tk[seg]), float(tk[seg + 1])
        if tb <= ta:
            continue
        f.q0, f.t0 = float(qk[seg]), ta
        f.dq = (float(qk[seg + 1]) - float(qk[seg])) / (tb - ta)
        t = ta
        while t < tb:
            events = [ev_fy if f.seat_y else ev_y, ev_fx if f.seat_x else ev_x]
            try:
                sol = solve_ivp(f, (t, tb), z, method=method, rtol=rtol, atol=atol_v, events=events,
                                dense_output=True)
            except ValueError:        # scipy's event bracketing failed
                status = K.EVENT_FAILED
                break
            stats[K.S_STEPS] += len(sol.t) - 1
            if sol.status == -1 or not np.all(np.isfinite(sol.y)):
                status = K.STEP_UNDERFLOW
                t = float(sol.t[-1])
                break
            t_new = float(sol.t[-1])
            k1 = int(np.searchsorted(t_out, t_new, side="right"))
            if k1 > ko:
                out[ko:k1] = sol.sol(t_out[ko:k1]).T
                ko = k1
            pmin = min(pmin, float(np.min(sol.y[:3 if model == "original" else 2])))
            z = sol.y[:, -1].copy()
            t = t_new
            if sol.status == 1:
                n_events += 1
                if n_events > max_events:
                    status = K.MAX_STEPS
                    break
                if len(sol.t_events[0]):
                    if f.seat_y:
                        f.seat_y = False
                    else:
                        z[iy] = z[iy + 1] = 0.0
                        f.seat_y = f.force_y(z) <= 0.0
                if len(sol.t_events[1]):
                    if f.seat_x:
                        f.seat_x = False
                    else:
                        z[ix] = z[ix + 1] = 0.0
                        f.seat_x = f.force_x(z) <= 0.0
        if status:
            break
    stats[K.S_STATUS] = status
    stats[K.S_FEV] = f.nfev
    stats[K.S_EVENTS] = n_events
    stats[K.S_TLAST] = t
    stats[K.S_PMIN] = pmin
    stats[K.S_SEATY], stats[K.S_SEATX] = float(f.seat_y), float(f.seat_x)
    return out, stats, z


def _raise_failure(stats, params, model, scenario, index=None, n_runs=None):
    from . import _kernels as K
    status = int(stats[K.S_STATUS])
    where = f"run {index} of {n_runs}: " if index is not None else ""
    raise SimulationError(
        f"{where}simulation of the {model} valve ({scenario}) failed at t = {stats[K.S_TLAST]:.6g} s for "
        f"{_describe(params)}: {K.STATUS_TEXT.get(status, 'solver failure')} after "
        f"{int(stats[K.S_STEPS])} steps")


def _solver_info(method, rtol, atol, dt, stats, wall):
    from . import _kernels as K
    info = {"method": method, "n_steps": int(stats[K.S_STEPS]), "n_accepted": int(stats[K.S_ACCEPT]),
            "n_rejected": int(stats[K.S_REJECT]), "n_fev": int(stats[K.S_FEV]), "n_jev": int(stats[K.S_JEV]),
            "n_events": int(stats[K.S_EVENTS]), "wall_time": wall}
    if method == "fixed-rk":
        info["dt"] = dt
    else:
        info["rtol"], info["atol"] = rtol, atol
    return info


# -------------------------------------------------------------------------------------------
# metrics
# -------------------------------------------------------------------------------------------
def _metrics_arrays(t, P, t0, window=WINDOW):
    """Metrics of many ``p_s`` traces ``P`` (m, len(t)) on the common grid ``t``; dict of (m,) arrays.

    Computed by the compiled :func:`reliefvalve_lti._kernels.metrics_kernel` (the one
    implementation of the definitions in the module docstring), in parallel over rows."""
    from . import _kernels as K
    t = np.ascontiguousarray(t, dtype=float)
    P = np.ascontiguousarray(np.atleast_2d(P), dtype=float)
    out = np.zeros((P.shape[0], K.NM))
    if P.shape[0] == 1:
        K.metrics_kernel(t, P[0], float(t0), float(window), out[0])
    else:
        K.metrics_many(t, P, float(t0), float(window), out)
    return {k: out[:, i] for i, k in enumerate(K.METRIC_KEYS)}


def response_metrics(t, p_s, t_step=0.05, window=WINDOW) -> dict:
    """Metrics of one inlet-pressure response (definitions in the module docstring).

    Parameters
    ----------
    t : array_like
        Sample times [s], increasing, uniform or not.
    p_s : array_like
        Inlet pressure [Pa] at ``t``.
    t_step : float
        Time of the step (ramp: start of the ramp) [s].
    window : float
        Length of the final window for ``final_p_s``, ``ripple`` and the oscillation
        frequency [s]; default 20 ms.

    Returns
    -------
    dict
        ``final_p_s`` [Pa], ``reach_time`` [s], ``settling_time`` [s], ``overshoot`` [-],
        ``peak_p_s`` [Pa], ``ripple`` [Pa], ``oscillation_frequency`` [rad/s].

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 0.1, 10001)
    >>> p = 2e7 * (1 - np.exp(-np.maximum(t - 0.05, 0) / 2e-3))
    >>> m = response_metrics(t, p, t_step=0.05)
    >>> round(m["reach_time"] / 2e-3, 2)       # -ln(0.02) time constants
    3.91
    """
    t = np.asarray(t, float)
    p_s = np.asarray(p_s, float)
    if t.ndim != 1 or t.shape != p_s.shape or len(t) < 4:
        raise SimulationError("response_metrics: t and p_s must be 1-D arrays of equal length (>= 4)")
    if not t[-1] - t[0] > window:
        raise SimulationError(f"response_metrics: the run ({t[-1] - t[0]:g} s) must be longer than the window {window:g} s")
    m = _metrics_arrays(t, p_s[None, :], t_step, window)
    return {k: float(v[0]) for k, v in m.items()}


# -------------------------------------------------------------------------------------------
# results
# -------------------------------------------------------------------------------------------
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
        See :data:`METRIC_NAMES` and the module docstring.
    solver : dict
        Method, tolerances and statistics (steps, rejections, events, wall time [s]).
    params : ValveParameters
    profile : FlowProfile
        The input; ``flow`` is ``Q(t)`` at ``t`` [m^3/s].

    ``p_s, p_b, p_c`` [Pa], ``x, y`` [m], ``v_x, v_y`` [m/s] are views of ``states``
    (contrast: ``p_b`` is ``p_c``).  The result unpacks as ``t, p_s = result``.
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

    @functools.cached_property
    def flow(self) -> np.ndarray:
        """The input flow ``Q(t)`` at :attr:`t` [m^3/s]."""
        return self.profile(self.t)

    def _col(self, name):
        return self.states[:, STATE_INDEX[self.model][name]]

    p_s = property(lambda self: self._col("p_s"), doc="Inlet (chamber A) pressure [Pa].")
    p_b = property(lambda self: self._col("p_b"), doc="Chamber B pressure [Pa] (contrast: p_c).")
    p_c = property(lambda self: self._col("p_c"), doc="Chamber C pressure [Pa].")
    y = property(lambda self: self._col("y"), doc="Main poppet opening [m].")
    x = property(lambda self: self._col("x"), doc="Pilot poppet opening [m].")
    v_y = property(lambda self: self._col("v_y"), doc="Main poppet velocity [m/s].")
    v_x = property(lambda self: self._col("v_x"), doc="Pilot poppet velocity [m/s].")

    def __iter__(self):
        return iter((self.t, self.p_s))

    COLUMNS = ("t", "flow", "p_s", "p_b", "p_c", "y", "v_y", "x", "v_x")
    UNITS = {"t": "s", "flow": "m^3/s", "p_s": "Pa", "p_b": "Pa", "p_c": "Pa", "y": "m", "v_y": "m/s",
             "x": "m", "v_x": "m/s"}

    def columns(self) -> dict:
        """``{name: array}`` of the traces (:attr:`COLUMNS`), SI."""
        return {k: (self.t if k == "t" else self.flow if k == "flow" else getattr(self, k)) for k in self.COLUMNS}

    def to_dict(self, traces: bool = True) -> dict:
        """JSON-ready dict: ``model, scenario, t_step, parameters`` (differences from Table 3),
        ``metrics``, ``solver`` and (if ``traces``) ``traces`` ``{name: list}`` and ``units``."""
        d = {"model": self.model, "scenario": self.scenario, "t_step": self.t_step,
             "parameters": {k: v[0] for k, v in self.params.differences().items()},
             "metrics": dict(self.metrics), "solver": dict(self.solver)}
        if traces:
            d["units"] = dict(self.UNITS)
            d["traces"] = {k: np.asarray(v).tolist() for k, v in self.columns().items()}
        return d

    def to_csv(self, path=None) -> str:
        """Traces as CSV (header with units); written atomically to ``path`` if given. Returns the text."""
        cols = self.columns()
        return write_csv(path, {f"{k} [{self.UNITS[k]}]": np.asarray(cols[k], dtype=float) for k in self.COLUMNS})

    def plot(self, ax=None, **kwargs):
        """p_s, x, y against time (see :func:`reliefvalve_lti.plotting.timeresp.plot_time_response`)."""
        from .plotting.timeresp import plot_time_response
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
        ps_static = np.asarray(operating_point(self.params, uq, warn=False).p_s)[inv]
        return float(np.max(np.abs(self.p_s[sel] - ps_static) / ps_static))


def _result(t_out, out, profile, model, scenario, t0, stats, solver, params, window):
    from . import _kernels as K
    metrics = response_metrics(t_out, out[:, 0], t0, window)
    metrics["min_pressure"] = float(stats[K.S_PMIN])
    return SimulationResult(t=t_out, states=out, model=model, scenario=scenario,
                            t_step=t0, metrics=metrics, solver=solver, params=params, profile=profile)


def _t_out(profile, dt_out):
    t0, t1 = float(profile.times[0]), profile.t_end
    n = int(round((t1 - t0) / dt_out))
    if n < 4:
        raise SimulationError(f"dt_out: {dt_out!r} s gives fewer than 4 output samples over {t1 - t0:g} s")
    if n > 5_000_000:
        raise SimulationError(f"dt_out: {dt_out!r} s gives {n} output samples; choose a larger dt_out")
    return np.linspace(t0, t1, n + 1)


def simulate(params: ValveParameters | None = None, model: str = "original", profile: FlowProfile | None = None,
             *, z0=None, seated=None, scenario: str = "custom", t_metrics: float | None = None,
             method: str = "rodas4", rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
             dt: float = DEFAULT_DT_FIXED, dt_out: float = 1e-5, window: float = WINDOW,
             max_steps: int = 2_000_000, h_max: float = 1e-2, event_tol: float = EVENT_TIME_TOL) -> SimulationResult:
    """Simulate the nonlinear model for a piecewise-linear flow input.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    model : {"original", "contrast"}
    profile : FlowProfile
        The flow ``Q(t)`` [m^3/s]; default the 0 -> 90 L/min step at 50 ms.
    z0 : array_like, optional
        Initial state [SI]; default rest (zero flow at the start) or the equilibrium at
        the initial flow.
    seated : (bool, bool), optional
        Initial seat modes of (main, pilot); default from ``z0`` (seated where the
        opening is 0 and the net force holds the poppet).
    scenario : str
        Name stored in the result.
    t_metrics : float, optional
        Origin of the time metrics [s]; default the first change of the flow.
    method : {"rodas4", "LSODA", "Radau", "BDF", "fixed-rk"}
        See the module docstring.
    rtol, atol : float
        Tolerances of the adaptive methods (``atol`` relative to :data:`STATE_SCALE`).
    dt : float
        Step of ``"fixed-rk"`` [s]; default 1e-6 s (the paper's).
    dt_out : float
        Output sampling interval [s]; default 10 us.
    window : float
        Metrics window [s]; default 20 ms.
    max_steps : int
        Limit on attempted steps (compiled solver).
    h_max : float
        Largest step [s].
    event_tol : float
        Time tolerance of the seat-event location [s].

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationError
        For invalid solver settings, or when the solver cannot complete the run (the
        message names the parameter set and the time of failure).
    """
    check_model(model)
    p = ValveParameters() if params is None else params
    profile = FlowProfile.step() if profile is None else profile
    _check_solver_args(method, rtol, atol, dt_out)
    if method == "fixed-rk" and not (math.isfinite(dt) and dt > 0):
        raise SimulationError(f"dt: value {dt!r} must be a positive step in s")
    t_out = _t_out(profile, dt_out)
    q0 = float(profile.flows[0])
    zi, si = _initial(p, model, q0)
    if z0 is not None:
        zi = np.asarray(z0, float)
        if zi.shape != (len(STATE_NAMES[model]),) or not np.all(np.isfinite(zi)):
            raise SimulationError(f"z0: expected {len(STATE_NAMES[model])} finite values for the {model} valve")
        if seated is None:
            F_y, F_x = _forces(p, model, zi)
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
    if method == "rodas4":
        C = kernel_constants(p)[None, :]
        OUT, STATS, ZF = _run_compiled(C, model, zi[None, :], si[None, :], profile, t_out, rtol, atol,
                                       len(zi), max_steps, h_max, event_tol)
        out, stats = OUT[0], STATS[0]
    elif method == "fixed-rk":
        out, stats, _ = _run_fixed(kernel_constants(p), model, zi, si, profile, t_out, dt, len(zi))
    else:
        out, stats, _ = _run_scipy(p, model, zi, si, profile, t_out, method, rtol, atol)
    wall = time.perf_counter() - start
    if stats[0] != 0:
        _raise_failure(stats, p, model, f"{scenario}, method {method}")
    return _result(t_out, out, profile, model, scenario, t_metrics,
                   stats, _solver_info(method, rtol, atol, dt, stats, wall), p, window)


def _forces(p, model, z):
    from .nonlinear_model import seat_forces
    return seat_forces(z, p, model)


def simulate_step(params: ValveParameters | None = None, model: str = "original", flow: float = RATED_FLOW,
                  t_step: float = 0.05, t_end: float = 0.15, flow_initial: float = 0.0, **solver) -> SimulationResult:
    """Response to a flow step ``flow_initial -> flow`` at ``t_step`` (Figs. 17-21).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    model : {"original", "contrast"}
    flow : float
        Flow after the step [m^3/s]; default 90 L/min.
    t_step : float
        Time of the step [s]; default 50 ms (Sec. 5.4).
    t_end : float
        End of the run [s]; default 150 ms.
    flow_initial : float
        Flow before the step [m^3/s]; 0 (default) starts from rest (zero pressure, both
        poppets seated), a positive flow from the equilibrium at that flow.
    **solver
        ``method, rtol, atol, dt, dt_out, window, max_steps, h_max, event_tol`` of :func:`simulate`.

    Returns
    -------
    SimulationResult
        Traces and :data:`METRIC_NAMES` metrics (reach time etc. from ``t_step``).

    Examples
    --------
    >>> r = simulate_step(model="contrast")
    >>> round(r.metrics["final_p_s"] / 1e6, 2)     # the static operating point at 90 L/min
    23.12
    """
    _check_flow(flow, "flow")
    _check_flow(flow_initial, "flow_initial", allow_zero=True)
    return simulate(params, model, FlowProfile.step(flow, t_step, t_end, flow_initial), scenario="step",
                    t_metrics=t_step, **solver)


def simulate_ramp(params: ValveParameters | None = None, model: str = "original", flow: float = RATED_FLOW,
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
        As :func:`simulate`.
    """
    _check_flow(flow, "flow")
    _check_flow(flow_initial, "flow_initial", allow_zero=True)
    return simulate(params, model, FlowProfile.ramp(flow, t_ramp, t_hold, flow_initial, t_start),
                    scenario="ramp", t_metrics=t_start, **solver)


def _check_flow(q, name, allow_zero=False):
    try:
        qf = float(q)
    except (TypeError, ValueError):
        raise SimulationError(f"{name}: value {q!r} is not a number (m^3/s)") from None
    if not math.isfinite(qf) or qf < 0 or (qf == 0 and not allow_zero):
        raise SimulationError(f"{name}: value {q!r} must be a {'non-negative' if allow_zero else 'positive'} "
                              f"finite flow in m^3/s (90 L/min = {RATED_FLOW:.6g} m^3/s)")
    if qf > 1.0:
        raise SimulationError(f"{name}: value {q!r} m^3/s is implausibly large; flows are in m^3/s "
                              f"(90 L/min = {RATED_FLOW:.6g} m^3/s)")


# -------------------------------------------------------------------------------------------
# batches
# -------------------------------------------------------------------------------------------
@dataclass
class BatchResult:
    """Results of :func:`simulate_batch`: metrics as arrays, one entry per parameter set.

    Attributes
    ----------
    metrics : dict
        ``{name: ndarray (m,)}``, names :data:`METRIC_NAMES` (NaN for failed runs).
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
        varying = [k for k, v in d.items() if np.ptp(np.ravel(v)) > 0]
        cols = {"index": np.arange(len(self)), "ok": np.asarray(self.ok, dtype=bool)}
        cols.update({k: np.ravel(d[k]).astype(float) for k in varying})
        cols.update({k: np.asarray(self.metrics[k], dtype=float) for k in self.metrics})
        return write_csv(path, cols)


def simulate_batch(params, model: str = "original", scenario: str = "step", *, keep: str = "none",
                   on_failure: str = "raise", chunk: int = 256, flow: float = RATED_FLOW,
                   rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL, dt_out: float = 1e-5,
                   window: float = WINDOW, max_steps: int = 2_000_000, h_max: float = 1e-2,
                   event_tol: float = EVENT_TIME_TOL, progress=None, **scenario_kw) -> BatchResult:
    """Simulate many parameter sets in one call, in parallel over the cores (compiled RODAS4).

    Parameters
    ----------
    params : ParameterBatch or sequence of ValveParameters
        One run per set (a batch of any shape is flattened, C order).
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
    flow, rtol, atol, dt_out, window, max_steps, h_max, event_tol :
        As :func:`simulate_step` / :func:`simulate`.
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
    _check_solver_args("rodas4", rtol, atol, dt_out)
    batch = _as_batch(params)
    flat = ParameterBatch({k: np.ravel(v) for k, v in batch.to_dict().items()})
    m = len(flat)
    _check_flow(flow, "flow")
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
    t_out = _t_out(profile, dt_out)
    n = len(STATE_NAMES[model])
    q0 = float(profile.flows[0])
    C = kernel_constants(flat)
    Z0 = np.zeros((m, n))
    SEAT0 = np.ones((m, 2), dtype=np.int64)
    if q0 > 0:
        op = operating_point(flat, q0, warn=False)
        idx = STATE_INDEX[model]
        for k in ("p_s", "p_c", "x", "y"):
            Z0[:, idx[k]] = np.asarray(getattr(op, k))
        if model == "original":
            Z0[:, idx["p_b"]] = np.asarray(op.p_b)
        SEAT0[:, 0] = ~np.asarray(op.main_open, bool)
        SEAT0[:, 1] = ~np.asarray(op.pilot_open, bool)
    n_store = n if keep == "all" else 1
    from . import _kernels as K
    names = ("final_p_s", "reach_time", "settling_time", "overshoot", "peak_p_s", "ripple",
             "oscillation_frequency", "min_pressure")
    metrics = {k: np.full(m, np.nan) for k in names}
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
            STATS, mm = _run_compiled_metrics(C[a:b], model, Z0[a:b], SEAT0[a:b], profile, t_out, rtol, atol,
                                              max_steps, h_max, event_tol, t0, window)
        else:
            OUT, STATS, _ = _run_compiled(C[a:b], model, Z0[a:b], SEAT0[a:b], profile, t_out, rtol, atol, n_store,
                                          max_steps, h_max, event_tol)
            mm = _metrics_arrays(t_out, OUT[:, :, 0], t0, window)
        STATS_ALL[a:b] = STATS
        good = STATS[:, K.S_STATUS] == 0
        for j in np.nonzero(~good)[0]:
            try:
                _raise_failure(STATS[j], flat[a + j], model, scenario, a + j, m)
            except SimulationError as exc:
                if on_failure == "raise":
                    raise
                errors[a + j] = str(exc)
        ok[a:b] = good
        for k, v in mm.items():
            metrics[k][a:b] = np.where(good, v, np.nan)
        metrics["min_pressure"][a:b] = np.where(good, STATS[:, K.S_PMIN], np.nan)
        if P_keep is not None:
            P_keep[a:b] = OUT[:, :, 0]
        if S_keep is not None:
            S_keep[a:b] = OUT
    wall = time.perf_counter() - start
    return BatchResult(metrics=metrics, ok=ok, errors=errors, t=t_out,
                       p_s=P_keep if keep == "p_s" else (S_keep[:, :, 0] if keep == "all" else None),
                       states=S_keep, params=flat, model=model, scenario=scenario, profile=profile,
                       t_step=float(t0), wall_time=wall, stats=STATS_ALL)


# -------------------------------------------------------------------------------------------
# checks against the linear model and the paper
# -------------------------------------------------------------------------------------------
def linear_step_comparison(params: ValveParameters | None = None, model: str = "original",
                           flow: float = RATED_FLOW, rel_step: float = 0.01, t_end: float = 0.05,
                           **solver) -> dict:
    """A small flow step about the operating point: nonlinear vs linear response.

    The nonlinear model starts at the equilibrium at ``flow`` and the flow steps to
    ``flow (1 + rel_step)`` at ``t = 0``; the linear model
    (:func:`reliefvalve_lti.linear_model.state_space`) gets the same step through
    ``control.forced_response``.  Returns the deviation traces and the largest
    difference of each output relative to the size of its linear deviation.

    Returns
    -------
    dict
        ``t`` [s]; ``nonlinear``, ``linear``: ``{name: deviation array}`` for ``p_s, y, x``
        [Pa, m]; ``rel_error``: ``{name: max |nl - lin| / max |lin|}`` [-];
        ``final_p_s_nonlinear``, ``final_p_s_static`` [Pa].
    """
    import control
    from .linear_model import state_space
    p = ValveParameters() if params is None else params
    dq = rel_step * flow
    res = simulate_step(p, model, flow + dq, t_step=0.0, t_end=t_end, flow_initial=flow, **solver)
    sys = state_space(p, flow=flow, model=model)
    resp = control.forced_response(sys, T=res.t, U=np.full(len(res.t), dq))
    op = operating_point(p, flow)
    out = {"t": res.t, "nonlinear": {}, "linear": {}, "rel_error": {}}
    for name in ("p_s", "y", "x"):
        nl = getattr(res, name) - getattr(op, name)
        lin = np.asarray(resp.outputs[sys.output_labels.index(name)])
        out["nonlinear"][name] = nl
        out["linear"][name] = lin
        out["rel_error"][name] = float(np.max(np.abs(nl - lin)) / np.max(np.abs(lin)))
    out["final_p_s_nonlinear"] = float(res.p_s[-1])
    out["final_p_s_static"] = float(operating_point(p, flow + dq).p_s)
    return out


def charging_time_bound(params: ValveParameters | None = None, flow: float = RATED_FLOW,
                        p_target: float | None = None) -> float:
    """Least time for the inlet pressure to rise from 0 to ``p_target`` after a flow step [s].

    Eq. (8) gives ``dp_s/dt = E/V_A (Q - Q_r1 - Q_y - A_1 dy/dt)``.  Until ``p_s`` first
    reaches ``p_target`` (below the operating pressure) the outflows ``Q_r1, Q_y`` are
    non-negative (``p_s`` is the highest pressure) and the main poppet, seated at the
    start, has only moved up, so ``dp_s/dt <= E Q / V_A`` and ``t >= V_A p_target / (E Q)``.
    Default ``p_target``: 98 % of the operating pressure at ``flow`` (the reach-time
    threshold).
    """
    p = ValveParameters() if params is None else params
    if p_target is None:
        p_target = 0.98 * operating_point(p, flow, warn=False).p_s
    return p.V_A * p_target / (p.E * flow)


def stiffness_report(params: ValveParameters | None = None, flow: float = RATED_FLOW, model: str = "original",
                     dt: float = DEFAULT_DT_FIXED) -> dict:
    """Stiffness of the linear model and the linear stability of the paper's fixed-step RK.

    The fixed-step Dormand-Prince formula is stable on the linear model iff
    ``|R(dt lambda)| <= 1`` for every pole ``lambda``, with ``R`` its stability
    polynomial.  For each pole the largest stable step is found along the ray
    ``dt lambda`` (bisection); the smallest over the poles is the step limit.

    Returns
    -------
    dict
        ``lambda_max``: pole of largest modulus [rad/s]; ``limiting_pole``: the pole that
        sets the limit [rad/s]; ``dt_limit``: largest stable step [s]; ``dt`` [s];
        ``stable``: ``dt <= dt_limit``; ``amplification``: ``max |R(dt lambda)|`` [-].
    """
    from .linear_model import poles
    p = ValveParameters() if params is None else params
    pl = poles(p, flow=flow, model=model)
    limits = np.array([_dp_ray_limit(lam) for lam in pl])
    k = int(np.argmin(limits))
    lam_max = pl[np.argmax(np.abs(pl))]
    amp = float(max(abs(_dp_R(dt * lam)) for lam in pl))
    return {"lambda_max": complex(lam_max), "limiting_pole": complex(pl[k]), "dt_limit": float(limits[k]),
            "dt": dt, "stable": bool(dt <= limits[k]), "amplification": amp}


_DP_A = [[], [0.2], [3 / 40, 9 / 40], [44 / 45, -56 / 15, 32 / 9],
         [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
         [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]]
_DP_B = [35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]


def _dp_R(z):
    """Stability function of the 5th-order Dormand-Prince formula at ``z = h lambda``."""
    k = []
    for i in range(6):
        k.append(z * (1 + sum(_DP_A[i][j] * k[j] for j in range(i))))
    return 1 + sum(bi * ki for bi, ki in zip(_DP_B, k))


def _dp_ray_limit(lam):
    """Largest ``h`` with ``|R(h lambda)| <= 1`` on ``[0, h]`` along the ray of ``lambda`` [s]."""
    lam = complex(lam)
    if lam == 0:
        return math.inf
    r = np.linspace(0.0, 5.0, 5001)[1:]         # |h lambda| up to 5, beyond the region
    amp = np.abs(_dp_R(r * lam / abs(lam)))
    bad = np.nonzero(amp > 1.0 + 1e-12)[0]
    if len(bad) == 0:
        return math.inf
    i = bad[0]
    lo, hi = (r[i - 1] if i > 0 else 0.0), r[i]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if abs(_dp_R(mid * lam / abs(lam))) > 1.0:
            hi = mid
        else:
            lo = mid
    return lo / abs(lam)


def _dp_real_stability_limit():
    """Negative-real-axis stability limit of the Dormand-Prince formula, ``|h lambda|`` (computed)."""
    return _dp_ray_limit(-1.0)


_DP_REAL_STABILITY = _dp_real_stability_limit()


@dataclass(frozen=True)
class ComparisonRow:
    """One line of the comparison with Sec. 5 of the paper (SI values)."""

    item: str
    paper: float
    toolkit: float
    unit: str
    verdict: str
    reason: str
    source: str
    extra: dict = field(default_factory=dict)

    def to_dict(self):
        return {"item": self.item, "paper": self.paper, "toolkit": self.toolkit, "unit": self.unit,
                "verdict": self.verdict, "reason": self.reason, "source": self.source, **self.extra}


def paper_comparison(params: ValveParameters | None = None, flow: float = RATED_FLOW, results: dict | None = None,
                     time_tol: float = 0.05e-3, amplitude_tol: float = 0.005e6) -> list:
    """Response times (Sec. 5.4) and fluctuation amplitudes (Sec. 5.3) against the model.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (the paper's d_r2 = 1.6 mm case replaces only ``d_r2``).
    flow : float
        The step's final flow [m^3/s]; default 90 L/min.
    results : dict, optional
        Precomputed step results ``{"contrast": r, "d_r2=1.6mm": r, "d_r2=0.8mm": r,
        "original": r}`` (original = ``params`` itself); computed when missing.
    time_tol, amplitude_tol : float
        A value within this distance of the paper's counts as reproduced [s, Pa];
        default half a unit of the last printed digit (0.1 ms, 0.01 MPa).

    Returns
    -------
    list of ComparisonRow
        Response times: toolkit ``reach_time`` with the chamber-A charging bound
        :func:`charging_time_bound` in ``extra``; fluctuation amplitudes: toolkit
        ``ripple`` with the linear model's slowest decay rate in ``extra``.
    """
    from .paper_values import RESPONSE_TIMES, FLUCTUATION_AMPLITUDES
    from .linear_model import poles
    p = ValveParameters() if params is None else params
    results = dict(results or {})
    cases = {"contrast": ("contrast", p), "d_r2=1.6mm": ("original", p.replace(d_r2=1.6e-3)),
             "d_r2=0.8mm": ("original", p.replace(d_r2=0.8e-3)), "original": ("original", p)}
    for key, (model, pp) in cases.items():
        if key not in results:
            results[key] = simulate_step(pp, model, flow)
    rows = []
    for key, paper in RESPONSE_TIMES.items():
        model, pp = cases[key]
        r = results[key]
        ours = r.metrics["reach_time"]
        bound = charging_time_bound(pp, flow)
        ok = abs(ours - paper) <= time_tol
        if ok:
            reason = ""
        elif bound > paper:
            reason = (f"chamber A alone needs >= V_A 0.98 p_s/(E Q) = {bound * 1e3:.1f} ms to charge "
                      f"(V_A = {pp.V_A * 1e3:.4g} L, E = {pp.E / 1e6:.0f} MPa, Q = {flow * L_PER_MIN:.0f} L/min); "
                      f"a reach time of {paper * 1e3:.1f} ms needs V_A <= "
                      f"{pp.E * flow * paper / (0.98 * r.metrics['final_p_s']) * 1e3:.3g} L")
        else:
            reason = (f"{(ours - paper) * 1e3:+.1f} ms; the model's reach time is set by chamber A for every "
                      f"variant (charging bound {bound * 1e3:.1f} ms), not by R2")
        label = {"contrast": "contrast valve", "d_r2=1.6mm": "original, d_r2 = 1.6 mm",
                 "d_r2=0.8mm": "original, d_r2 = 0.8 mm"}[key]
        fig = {"contrast": "Fig. 17", "d_r2=1.6mm": "Fig. 18", "d_r2=0.8mm": "Fig. 21"}[key]
        rows.append(ComparisonRow(f"response time, {label}", paper, ours, "s",
                                  "reproduced" if ok else "differs", reason, f"Sec. 5.4, {fig}",
                                  {"charging_bound": bound}))
    for key, paper in FLUCTUATION_AMPLITUDES.items():
        model = key
        r = results["original" if key == "original" else "contrast"]
        pl = poles(p, flow=flow, model=model)
        slowest = float(np.max(pl.real))
        damping = float(np.min(-pl.real / np.abs(pl)))
        ours = r.metrics["ripple"]
        ok = abs(ours - paper) <= amplitude_tol
        t_settle = r.profile.t_end - WINDOW - r.t_step
        reason = "" if ok else (
            f"the linear model at 90 L/min is stable (slowest pole real part {slowest:.0f} rad/s, least "
            f"damping ratio {damping:.3f}): a disturbance decays by exp({slowest:.0f} x {t_settle * 1e3:.0f} ms) "
            f"= {math.exp(slowest * t_settle):.1e} before the last 20 ms; the simulated ripple is "
            f"{ours:.2g} Pa. The paper's amplitude is measured (experiment), not simulated")
        rows.append(ComparisonRow(f"fluctuation amplitude, {key} valve", paper, ours, "Pa",
                                  "reproduced" if ok else "differs", reason, "Sec. 5.3 (experiment)",
                                  {"slowest_pole_real": slowest, "least_damping_ratio": damping}))
    return rows
