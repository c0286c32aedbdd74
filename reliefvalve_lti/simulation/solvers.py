"""Solver routes of the nonlinear simulation: compiled RODAS4, compiled fixed-step RK, scipy ``solve_ivp``.

Internal to :mod:`reliefvalve_lti.simulation`: the scenario functions
(:mod:`~reliefvalve_lti.simulation.scenarios`, :mod:`~reliefvalve_lti.simulation.batch`)
pack the parameters with :func:`kernel_constants`, call a route and turn its raw
arrays into results.  The compiled kernels (:mod:`reliefvalve_lti.simulation.kernels`)
are imported inside the functions: loading numba costs about a second, which
``import reliefvalve_lti`` does not pay.

Routes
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
    (:mod:`reliefvalve_lti.simulation.kernels`, ``cache=True``).  Rosenbrock methods need no
    Newton iteration (one LU of a 7 x 7 matrix per step, six right-hand sides; with an inlet
    line the line's block is eliminated by its Schur complement, so the LU stays 7 x 7),
    which suits a small system with a cheap exact Jacobian and frequent restarts at
    the seat events.  Batches run in parallel over the cores (``numba.prange``).
    Why numba: the right-hand side is ~60 flops, so a Python-level solver spends
    >99 % of its time in interpreter overhead; compiling the whole integrator
    removes it (see ``bench/bench_simulation.py``).  The compile takes about 50 s
    once (measured 48 s on a 2-core machine; the fixed-step kernel 2-5 s more) and is
    cached on disk; :func:`warm_up` warns (:class:`CompilationWarning`) before a compile,
    never when the kernels load from the cache.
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
velocities), i.e. the absolute tolerance of a pressure is ``atol * 1e7`` Pa (the modal
states of an inlet line, :mod:`reliefvalve_lti.simulation.inlet_line`: scaled by their effect
on the port pressures, ``inlet_line.port_scales``).  The
defaults meet an error of 0.1 % of the final ``p_s`` with a wide margin (measured
in ``tests/test_simulation.py`` against a reference at ``rtol = 1e-11``).

Every run checks the solver status: a run that cannot be completed (step size
underflow, too many steps, non-finite or diverging state) raises
:class:`~reliefvalve_lti.errors.SimulationError` naming the parameter set.

"""
from __future__ import annotations

import math
import time

import numpy as np

from ..errors import SimulationError
from ..linear_model import STATE_NAMES
from ..nonlinear_model import PlainRHS, DP_REG
from ..parameters import ValveParameters, ParameterBatch
from ..solver_defaults import METHODS, DEFAULT_RTOL, DEFAULT_ATOL, DEFAULT_DT_FIXED
from ..steady_state import flow_force_coefficients
from .profile import FlowProfile

__all__ = ["METHODS", "DEFAULT_RTOL", "DEFAULT_ATOL", "DEFAULT_DT_FIXED", "STATE_SCALE", "kernel_constants",
           "set_impact_window", "CompilationWarning", "COMPILE_SECONDS", "kernels_cached", "as_batch", "state_scales", "describe_params", "check_solver_args", "warm_up", "run_compiled",
           "run_compiled_metrics", "run_fixed", "run_scipy", "raise_failure", "solver_info"]

# METHODS, DEFAULT_RTOL, DEFAULT_ATOL, DEFAULT_DT_FIXED: defined in ``reliefvalve_lti.solver_defaults``
# (a module that imports nothing, so that ``reliefvalve --help`` shows them without loading the simulator)

STATE_SCALE = {"p": 1e7, "y": 1e-3, "v": 1.0}
"""Scales of pressures [Pa], openings [m] and velocities [m/s] for ``atol`` and the solver."""


# -------------------------------------------------------------------------------------------
# packing for the kernels
# -------------------------------------------------------------------------------------------
def kernel_constants(params) -> np.ndarray:
    """Constants vector(s) of :mod:`reliefvalve_lti.simulation.kernels` for a parameter set or batch.

    Returns shape ``(NC,)`` for a :class:`ValveParameters`, ``(m, NC)`` for a
    :class:`ParameterBatch` or a sequence of sets.
    """
    from . import kernels as K
    p = as_batch(params) if not isinstance(params, ValveParameters) else params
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
        K.I_YMAX: _stop(p.y_max), K.I_XMAX: _stop(p.x_max),                        # stroke stops (inf: none)
        K.I_REST: p.restitution,                                                     # impact law, v -> -e v
        K.I_TW: -np.inf,                  # count every impact as in the window; the scenarios set the window
    }
    shape = np.shape(p.E)
    c = np.zeros(shape + (K.NC,))
    for i, v in cols.items():
        c[..., i] = v
    return c.reshape(-1, K.NC) if shape else c


def _stop(value):
    """A stroke limit as the kernels take it [m]: None (no stop) is inf."""
    return np.inf if value is None else value


def set_impact_window(C, t_start):
    """Count the seat impacts at ``t >= t_start`` [s] (the metrics window) in the statistics
    ``S_WSEATY``, ``S_WSEATX`` of the runs of the constants ``C`` (modified in place and returned)."""
    from . import kernels as K
    C[..., K.I_TW] = t_start
    return C


def as_batch(params) -> ParameterBatch:
    """A :class:`ParameterBatch` from a batch, one set or a sequence of sets."""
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


def state_scales(model):
    """Scale of each state of ``model`` (:data:`STATE_SCALE`): pressures, openings, velocities [SI].

    ``model="orifice"`` is the one chamber pressure of :func:`~reliefvalve_lti.simulation.simulate_line`."""
    if model == "orifice":
        return np.array([STATE_SCALE["p"]])
    names = STATE_NAMES[model]
    return np.array([STATE_SCALE["p"] if n.startswith("p") else
                     (STATE_SCALE["v"] if n.startswith("d") else STATE_SCALE["y"]) for n in names])


def describe_params(params) -> str:
    """Name a parameter set by its differences from Table 3 (SI)."""
    try:
        diffs = params.differences()
    except AttributeError:
        return "a parameter set"
    if not diffs:
        return "Table 3 parameters"
    return "parameters " + ", ".join(f"{k}={v[0]:.6g}" for k, v in diffs.items()) + " (SI; others Table 3)"


MODEL_CODES = {"original": 0, "contrast": 1, "orifice": 2}
"""Kernel model codes: the two valves, and the fixed orifice of ``simulate_line``."""


class NoLine:
    """The line arrays of runs without a line (zero line states), in the layout of
    :func:`reliefvalve_lti.simulation.kernels.integrate_many`."""

    def __init__(self, m):
        self.nl = np.zeros(m, dtype=np.int64)
        self.A = np.zeros((m, 0, 2))
        self.B = np.zeros((m, 0, 2))
        self.C = np.zeros((m, 2, 0))
        self.D = np.zeros((m, 2, 2))
        self.scale = np.zeros((m, 0))

    @property
    def nl_max(self):
        return int(self.A.shape[1])


def _scales(model, line, m, n):
    sv = state_scales(model)
    sc = np.ones((m, n))
    sc[:, :len(sv)] = sv
    if line.nl_max:
        sc[:, len(sv):] = line.scale
    return sc


def check_solver_args(method, rtol, atol, dt_out):
    """Raise :class:`SimulationError` for an unknown method, a non-positive tolerance or ``dt_out``, or
    an ``rtol`` outside ``[1e-13, 1)``."""
    if method not in METHODS:
        raise SimulationError(f"method: {method!r} is not one of {', '.join(METHODS)}")
    for name, v in (("rtol", rtol), ("atol", atol), ("dt_out", dt_out)):
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
            raise SimulationError(f"{name}: value {v!r} must be a positive number")
    if rtol < 1e-13:
        raise SimulationError(f"rtol: value {rtol!r} is below 1e-13, beyond double precision")
    if rtol >= 1.0:
        raise SimulationError(f"rtol: value {rtol!r} is a relative error of 100 % or more: no accuracy at all "
                              "(e.g. 1e-6)")


# -------------------------------------------------------------------------------------------
# runners: compiled RODAS4, compiled fixed-step RK, scipy solve_ivp
# -------------------------------------------------------------------------------------------
_WARM = set()

COMPILE_SECONDS = {"rodas4": 50.0, "fixed-rk": 5.0}
"""About how long the first compile of each kernel family takes [s] (measured on a 2-core
machine: 48 s for RODAS4 and its batch and metrics kernels, 2.3-4.6 s for the fixed-step RK;
longer under load); loading them from numba's cache takes about 1 s."""

_KERNELS = {"rodas4": ("metrics_many", "metrics_kernel", "integrate_rodas", "integrate_many_metrics",
                       "integrate_many"),
            "fixed-rk": ("integrate_fixed",)}


class CompilationWarning(UserWarning):
    """The compiled simulator is being compiled (once; later runs load it from numba's cache)."""


def kernels_cached(kind: str = "rodas4", dispatchers=None) -> bool | None:
    """Whether numba's on-disk cache holds the kernels of ``kind`` for the current source.

    Reads each kernel's cache index (an index written for another version of the source
    counts as empty, as numba itself treats it).  Returns None when the cache cannot be
    inspected (another numba version's layout).

    Parameters
    ----------
    kind : {"rodas4", "fixed-rk"}
    dispatchers : sequence, optional
        numba dispatchers to inspect instead of the kernels of ``kind`` (for tests).
    """
    if dispatchers is None:
        from . import kernels as K
        dispatchers = [getattr(K, name) for name in _KERNELS[kind]]
    try:
        return all(bool(d._cache._cache_file._load_index()) for d in dispatchers)
    except Exception:         # numba's private cache layout changed: say nothing rather than guess
        return None


def warm_up(kind: str = "rodas4") -> float:
    """Load (or compile, the first time on this machine) a compiled kernel; return the seconds taken.

    Called before the first timed run, so ``solver["wall_time"]`` measures the
    integration alone.  ``kind``: ``"rodas4"`` or ``"fixed-rk"``.  When the kernels are
    not in numba's cache yet (:func:`kernels_cached`), a :class:`CompilationWarning` says
    first that they are being compiled and about how long it takes
    (:data:`COMPILE_SECONDS`); the compiled code is cached, so this happens once per
    installation (and again only after the kernels' source changes).
    """
    if kind in _WARM:
        return 0.0
    from . import kernels as K
    if kernels_cached(kind) is False:
        import warnings
        warnings.warn(f"compiling the {'simulator' if kind == 'rodas4' else 'fixed-step simulator'} once "
                      f"(about {COMPILE_SECONDS[kind]:.0f} s on 2 idle cores, longer on a busy machine); "
                      "later runs load it from the cache", CompilationWarning, stacklevel=2)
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
        nol = NoLine(1)
        K.integrate_rodas(kernel_constants(p), 0, z0, seat, np.asarray(prof.times), np.asarray(prof.flows), t_out,
                          1e-6, 1e-6, state_scales("original"), 1e-7, 1e-3, 100, 1e-9, np.zeros((2, 1)),
                          np.zeros(K.NSTAT), np.zeros(7), 0, nol.A[0], nol.B[0], nol.C[0], nol.D[0], -1)
        K.integrate_many_metrics(C, 0, z0[None, :], seat[None, :], np.asarray(prof.times), np.asarray(prof.flows),
                                 t_out, 1e-6, 1e-6, state_scales("original")[None, :], 1e-7, 1e-3, 100, 1e-9, 0.0, 0.5,
                                 np.zeros((1, K.NM)), np.zeros((1, K.NSTAT)), np.zeros((1, 7)), nol.nl, nol.A, nol.B,
                                 nol.C, nol.D)
        K.integrate_many(C, 0, z0[None, :], seat[None, :], np.asarray(prof.times), np.asarray(prof.flows), t_out,
                         1e-6, 1e-6, state_scales("original")[None, :], 1e-7, 1e-3, 100, 1e-9,
                         np.zeros((1, 2, 1)), np.zeros((1, K.NSTAT)), np.zeros((1, 7)), nol.nl, nol.A, nol.B,
                         nol.C, nol.D, -1)
    else:
        K.integrate_fixed(kernel_constants(p), 0, z0, seat, np.asarray(prof.times), np.asarray(prof.flows), t_out,
                          1e-6, np.zeros((2, 1)), np.zeros(K.NSTAT), np.zeros(7))
    _WARM.add(kind)
    return time.perf_counter() - start


def run_compiled(C, model, Z0, SEAT0, profile, t_out, rtol, atol, n_store, max_steps, h_max, evt_tol, line=None,
                 pump_pressure=False):
    """Compiled RODAS4 for ``m`` runs (rows of ``C``, ``Z0``, ``SEAT0``); returns ``OUT, STATS, ZF``.

    ``line``: the line arrays of the runs (``nl, A, B, C, D, scale``, the layout of
    :func:`reliefvalve_lti.simulation.kernels.integrate_many`; None: no line).  With
    ``pump_pressure`` the last column of ``OUT`` is the pump-end pressure ``p_1`` [Pa], after
    ``n_store`` state columns."""
    from . import kernels as K
    m, n = Z0.shape
    line = NoLine(m) if line is None else line
    sc = _scales(model, line, m, n)
    OUT = np.zeros((m, len(t_out), n_store + (1 if pump_pressure else 0)))
    p1_col = n_store if pump_pressure else -1
    STATS = np.zeros((m, K.NSTAT))
    ZF = np.zeros((m, n))
    code = MODEL_CODES[model]
    if m == 1:      # one run: the serial kernel (a parallel launch costs more than it saves)
        K.integrate_rodas(np.ascontiguousarray(C[0]), code, np.ascontiguousarray(Z0[0]),
                          np.ascontiguousarray(SEAT0[0], dtype=np.int64), np.asarray(profile.times, float),
                          np.asarray(profile.flows, float), t_out, float(rtol), float(atol), sc[0], 1e-7,
                          float(h_max), int(max_steps), float(evt_tol), OUT[0], STATS[0], ZF[0], int(line.nl[0]),
                          np.ascontiguousarray(line.A[0]), np.ascontiguousarray(line.B[0]),
                          np.ascontiguousarray(line.C[0]), np.ascontiguousarray(line.D[0]), p1_col)
        return OUT, STATS, ZF
    K.integrate_many(np.ascontiguousarray(C), code, np.ascontiguousarray(Z0),
                     np.ascontiguousarray(SEAT0, dtype=np.int64), np.asarray(profile.times, float),
                     np.asarray(profile.flows, float), t_out, float(rtol), float(atol), sc, 1e-7, float(h_max),
                     int(max_steps), float(evt_tol), OUT, STATS, ZF, np.ascontiguousarray(line.nl, dtype=np.int64),
                     np.ascontiguousarray(line.A), np.ascontiguousarray(line.B), np.ascontiguousarray(line.C),
                     np.ascontiguousarray(line.D), p1_col)
    return OUT, STATS, ZF


def run_compiled_metrics(C, model, Z0, SEAT0, profile, t_out, rtol, atol, max_steps, h_max, evt_tol, t0, window,
                         line=None):
    """Compiled RODAS4 then the step metrics per run, no traces kept; returns ``STATS, {metric: (m,)}``."""
    from . import kernels as K
    m, n = Z0.shape
    line = NoLine(m) if line is None else line
    sc = _scales(model, line, m, n)
    METRICS = np.zeros((m, K.NM))
    STATS = np.zeros((m, K.NSTAT))
    ZF = np.zeros((m, n))
    K.integrate_many_metrics(np.ascontiguousarray(C), MODEL_CODES[model], np.ascontiguousarray(Z0),
                             np.ascontiguousarray(SEAT0, dtype=np.int64), np.asarray(profile.times, float),
                             np.asarray(profile.flows, float), t_out, float(rtol), float(atol), sc, 1e-7,
                             float(h_max), int(max_steps), float(evt_tol), float(t0), float(window), METRICS,
                             STATS, ZF, np.ascontiguousarray(line.nl, dtype=np.int64), np.ascontiguousarray(line.A),
                             np.ascontiguousarray(line.B), np.ascontiguousarray(line.C), np.ascontiguousarray(line.D))
    return STATS, {k: METRICS[:, i] for i, k in enumerate(K.METRIC_KEYS)}


def run_fixed(c, model, z0, seat0, profile, t_out, dt, n_store):
    """Compiled fixed-step Dormand-Prince for one run; returns ``out, stats, zf``."""
    from . import kernels as K
    n = len(z0)
    out = np.zeros((len(t_out), n_store))
    stats = np.zeros(K.NSTAT)
    zf = np.zeros(n)
    K.integrate_fixed(c, 0 if model == "original" else 1, z0.astype(float), seat0.astype(np.int64),
                      np.asarray(profile.times, float), np.asarray(profile.flows, float), t_out, float(dt),
                      out, stats, zf)
    return out, stats, zf


class PlainCircuitRHS:
    """:class:`~reliefvalve_lti.nonlinear_model.PlainRHS` with the inlet line's modal states appended
    (the plain-Python reference of the compiled kernel with a line, for ``solve_ivp``).

    ``A, B, C, D``: the line's dense matrices (inputs ``q_p, p_s``; outputs ``p_1, Q_2``); chamber A
    receives ``Q_2``; the residual compliance is in ``valve`` (its ``V_A`` increased by ``E C_res``).
    Seat modes, the flow segment (``q0, dq, t0``: the pump flow) and the forces as ``PlainRHS``."""

    def __init__(self, valve: PlainRHS, A, B, C, D):
        self.valve = valve
        self.nv = 7 if valve.original else 6
        self.A, self.B, self.C, self.D = (np.asarray(a, float) for a in (A, B, C, D))
        self.iy, self.ix = valve.iy, valve.ix
        self.q0 = self.dq = self.t0 = 0.0

    seat_y = property(lambda self: self.valve.seat_y, lambda self, v: setattr(self.valve, "seat_y", v))
    seat_x = property(lambda self: self.valve.seat_x, lambda self, v: setattr(self.valve, "seat_x", v))
    nfev = property(lambda self: self.valve.nfev)

    def __call__(self, t, z):
        nv = self.nv
        qp = self.q0 + self.dq * (t - self.t0)
        xl = np.asarray(z[nv:])
        v = self.valve
        v.q0, v.dq, v.t0 = float(self.C[1] @ xl + self.D[1, 0] * qp + self.D[1, 1] * z[0]), 0.0, t
        fv = v(t, z[:nv])
        return np.concatenate([fv, self.A @ xl + self.B[:, 0] * qp + self.B[:, 1] * z[0]])

    def force_y(self, z):
        return self.valve.force_y(z[:self.nv])

    def force_x(self, z):
        return self.valve.force_x(z[:self.nv])


def run_scipy(params, model, z0, seat0, profile, t_out, method, rtol, atol, max_events=100000, t_window=None,
              line=None, line_scale=None):
    """Hybrid integration with ``solve_ivp``: the seat and stop contacts are terminal events
    (impact law of :mod:`reliefvalve_lti.simulation.kernels`); seat impacts at ``t >= t_window``
    [s] are also counted in ``S_WSEATY``, ``S_WSEATX`` (None: all).

    ``line``: ``(A, B, C, D)`` of an inlet line (:class:`PlainCircuitRHS`; ``params.V_A`` then
    includes the residual compliance), with ``line_scale`` the scales of its states."""
    from scipy.integrate import solve_ivp
    from . import kernels as K
    f = PlainRHS(params, model=model)
    if line is not None:
        f = PlainCircuitRHS(f, *line)
    f.seat_y, f.seat_x = bool(seat0[0]), bool(seat0[1])
    n = len(z0)
    iy, ix = f.iy, f.ix
    atol_v = atol * (state_scales(model) if line is None else np.concatenate([state_scales(model), line_scale]))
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
    ymax, xmax = _stop(params.y_max), _stop(params.x_max)
    e_rest = float(params.restitution)
    t_window = -math.inf if t_window is None else float(t_window)
    stop_y = stop_x = False         # held at the stroke stop (with f.seat_y / f.seat_x true)

    def ev_y(t, z):
        return z[iy] + y_eps

    def ev_fy(t, z):
        return f.force_y(z) - f_eps

    def ev_x(t, z):
        return z[ix] + y_eps

    def ev_fx(t, z):
        return f.force_x(z) - f_eps

    def ev_ymax(t, z):
        return z[iy] - ymax - y_eps

    def ev_fymax(t, z):
        return f.force_y(z) + f_eps

    def ev_xmax(t, z):
        return z[ix] - xmax - y_eps

    def ev_fxmax(t, z):
        return f.force_x(z) + f_eps

    for e, d in ((ev_y, -1), (ev_fy, 1), (ev_x, -1), (ev_fx, 1), (ev_ymax, 1), (ev_fymax, -1), (ev_xmax, 1),
                 (ev_fxmax, -1)):
        e.terminal = True
        e.direction = d

    def impact(z, i, v_stop, at_stop, force):
        """Apply the impact law at the seat (``at_stop`` False) or stop of the state index ``i``;
        return whether the poppet is held there."""
        v = z[i + 1]
        z[i] = v_stop
        vr = -e_rest * v
        if (vr >= K.V_REBOUND_MIN) if not at_stop else (vr <= -K.V_REBOUND_MIN):
            z[i + 1] = vr
            return False
        z[i + 1] = 0.0
        return force(z) >= 0.0 if at_stop else force(z) <= 0.0

    status = 0
    for seg in range(len(tk) - 1):
        ta, tb = float(tk[seg]), float(tk[seg + 1])
        if tb <= ta:
            continue
        f.q0, f.t0 = float(qk[seg]), ta
        f.dq = (float(qk[seg + 1]) - float(qk[seg])) / (tb - ta)
        t = ta
        while t < tb:
            ey = [ev_fymax] if stop_y else [ev_fy] if f.seat_y else [ev_y] + ([ev_ymax] if ymax < math.inf else [])
            ex = [ev_fxmax] if stop_x else [ev_fx] if f.seat_x else [ev_x] + ([ev_xmax] if xmax < math.inf else [])
            events = ey + ex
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
                fired = {e for e, te in zip(events, sol.t_events) if len(te)}
                if ev_fy in fired or ev_fymax in fired:
                    f.seat_y = stop_y = False                # lift-off / release from the stop
                elif ev_y in fired:
                    stats[K.S_NSEATY] += 1
                    stats[K.S_WSEATY] += t >= t_window
                    f.seat_y = impact(z, iy, 0.0, False, f.force_y)
                elif ev_ymax in fired:
                    stats[K.S_NSTOPY] += 1
                    f.seat_y = stop_y = impact(z, iy, ymax, True, f.force_y)
                if ev_fx in fired or ev_fxmax in fired:
                    f.seat_x = stop_x = False
                elif ev_x in fired:
                    stats[K.S_NSEATX] += 1
                    stats[K.S_WSEATX] += t >= t_window
                    f.seat_x = impact(z, ix, 0.0, False, f.force_x)
                elif ev_xmax in fired:
                    stats[K.S_NSTOPX] += 1
                    f.seat_x = stop_x = impact(z, ix, xmax, True, f.force_x)
        if status:
            break
    stats[K.S_STATUS] = status
    stats[K.S_FEV] = f.nfev
    stats[K.S_EVENTS] = n_events
    stats[K.S_TLAST] = t
    stats[K.S_PMIN] = pmin
    stats[K.S_SEATY], stats[K.S_SEATX] = float(f.seat_y and not stop_y), float(f.seat_x and not stop_x)
    stats[K.S_STOPY], stats[K.S_STOPX] = float(stop_y), float(stop_x)
    return out, stats, z


def raise_failure(stats, params, model, scenario, index=None, n_runs=None):
    """Raise the :class:`SimulationError` of a failed run, naming the parameter set, time and cause."""
    from . import kernels as K
    status = int(stats[K.S_STATUS])
    where = f"run {index} of {n_runs}: " if index is not None else ""
    raise SimulationError(
        f"{where}simulation of the {model} valve ({scenario}) failed at t = {stats[K.S_TLAST]:.6g} s for "
        f"{describe_params(params)}: {K.STATUS_TEXT.get(status, 'solver failure')} after "
        f"{int(stats[K.S_STEPS])} steps")


def solver_info(method, rtol, atol, dt, stats, wall):
    """The ``solver`` dict of a result: method, tolerances or step, statistics, wall time [s]."""
    from . import kernels as K
    info = {"method": method, "n_steps": int(stats[K.S_STEPS]), "n_accepted": int(stats[K.S_ACCEPT]),
            "n_rejected": int(stats[K.S_REJECT]), "n_fev": int(stats[K.S_FEV]), "n_jev": int(stats[K.S_JEV]),
            "n_events": int(stats[K.S_EVENTS]), "wall_time": wall}
    if method == "fixed-rk":
        info["dt"] = dt
    else:
        info["rtol"], info["atol"] = rtol, atol
    return info

