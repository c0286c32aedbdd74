"""Design exploration: parameter sweeps, the orifice trade-off and the d_r2 recommendation.

The paper ends with a design rule (Sec. 6): make the dynamic pressure feedback
orifice R2 small enough for stability but as large as possible for speed.  This
module turns the rule into numbers for any parameter set, over a flow range:

stability
    ``min_damping`` (smallest damping ratio of the poles of the full coupled model,
    Eqs. 19-27), ``max_real_part`` [rad/s], and the gain and phase margins of the
    paper's loops (``main``: Eq. 32 / 34, ``pilot``: Eq. 28 / 31; loop-by-loop view).
rapidity
    ``bandwidth`` [rad/s]: the closed-loop bandwidth of ``p_s/Q`` of the full coupled
    model, as defined by the frequency-domain part (:func:`reliefvalve_lti.margins.bandwidth`).
    Beside it the toolkit reports ``flow_bandwidth`` [rad/s], the -3 dB frequency of
    ``T(jw) = 1 - jw (V_A / E) G_ps(jw)`` with ``G_ps = p_s / Q``.  By Eq. (8), ``T`` is
    the part of a flow disturbance ``Q`` that the valve carries away (through R1 and
    the main port) rather than storing it in the compressibility of chamber A:
    ``T(0) = 1`` (a relief valve passes all the extra flow in steady state) and
    ``T -> 0`` at high frequency, so ``T`` is the complementary sensitivity of the
    valve's pressure loop and ``flow_bandwidth`` the speed at which the valve takes
    over a flow change.  With the nonlinear simulator: ``reach_time`` and
    ``settling_time`` of the 0 -> Q step (Sec. 5.4).
immunity
    ``immunity`` [dB]: the high-frequency rejection of ``p_s/Q`` defined by the
    frequency-domain part (:func:`reliefvalve_lti.margins.immunity`, band 1e4-1e5
    rad/s).  Above 1e4 rad/s ``p_s/Q`` is set by the compliance of the large chamber
    A, so this measure hardly depends on R2; the toolkit therefore also reports
    ``flow_immunity`` [dB] = ``-20 log10 max |T(jw)|`` over :data:`IMMUNITY_BAND`
    (2e3-2e5 rad/s, which contains both poppet resonances): how much of a
    high-frequency flow disturbance makes the poppets move (the paper's "immunity",
    Secs. 4.2.1, 4.3.3).  Larger is better for both.
ripple
    peak-to-peak ``p_s`` at the end of the step response [Pa] (nonlinear; the
    paper's "pressure fluctuation amplitude", Sec. 5.3).

Everything is vectorised over designs (each design its own operating point) and
run in fixed chunks by :mod:`reliefvalve_lti.parallel` (local cores by default, a
Dask cluster with ``client=``; resumable with ``results_file=``).
"""
from __future__ import annotations

import functools
import threading
from dataclasses import dataclass, field
import numpy as np

from . import symbolic
from .errors import ReliefValveError, ParameterError, OperatingPointError
from .linear_model import check_model, state_matrices
from .parameters import ValveParameters, ParameterBatch
from .parallel import run_tasks, chunk_slices
from .stability_map import evaluate_linear, axis_values, axis_unit, _subset, _study, AXIS_FLOW
from .export import write_csv
from .steady_state import operating_point, cracking_pressures, RATED_FLOW

__all__ = ["frequency_metrics", "loop_margins", "pressure_loop_response", "evaluate_design",
           "parameter_sweep", "orifice_tradeoff", "SweepResult", "recommend", "Recommendation",
           "IMMUNITY_BAND", "DEFAULT_OMEGA", "LINEAR_METRICS", "NONLINEAR_METRICS", "METRIC_INFO",
           "default_flow_range"]

IMMUNITY_BAND = (2.0e3, 2.0e5)
"""Band of ``flow_immunity`` [rad/s]: above the pressure-loop bandwidth (a few hundred
rad/s at Table 3), containing both poppet resonances (about 5.5e3 and 1.7e4 rad/s at
Table 3).  (``immunity`` uses :data:`reliefvalve_lti.margins.IMMUNITY_BAND`.)"""

DEFAULT_OMEGA = np.logspace(0.0, 7.0, 701)
"""Frequency grid of the vectorised frequency-domain metrics [rad/s] (100 points per
decade; every crossing found on it is then refined by bisection)."""

LINEAR_METRICS = ("max_real_part", "min_damping", "least_damped_frequency", "bandwidth", "immunity",
                  "flow_bandwidth", "flow_immunity", "gain_margin_main", "phase_margin_main", "gain_margin_pilot",
                  "phase_margin_pilot")
NONLINEAR_METRICS = ("reach_time", "settling_time", "ripple", "oscillation_frequency", "final_p_s", "sim_ok")

METRIC_INFO = {
    "max_real_part": ("rad/s", "largest real part of the poles", "max"),
    "min_damping": ("1", "smallest damping ratio of the poles", "min"),
    "least_damped_frequency": ("rad/s", "|p| of the least damped pole", None),
    "bandwidth": ("rad/s", "closed-loop bandwidth of p_s/Q (margins.bandwidth)", "min"),
    "immunity": ("dB", "high-frequency rejection of p_s/Q (margins.immunity)", "min"),
    "flow_bandwidth": ("rad/s", "-3 dB bandwidth of T = 1 - jw (V_A/E) p_s/Q", "min"),
    "flow_immunity": ("dB", "attenuation of T over IMMUNITY_BAND", "min"),
    "gain_margin_main": ("dB", "gain margin of the main loop (Eq. 32/34)", "min"),
    "phase_margin_main": ("deg", "phase margin of the main loop (Eq. 32/34)", "min"),
    "gain_margin_pilot": ("dB", "gain margin of the pilot loop (Eq. 28/31)", "min"),
    "phase_margin_pilot": ("deg", "phase margin of the pilot loop (Eq. 28/31)", "min"),
    "reach_time": ("s", "step 0 -> Q: first time p_s reaches 98 % of its final value", "max"),
    "settling_time": ("s", "step 0 -> Q: time p_s stays within +-2 %", "max"),
    "ripple": ("Pa", "peak-to-peak p_s at the end of the step response", "max"),
    "oscillation_frequency": ("rad/s", "frequency of a sustained oscillation of p_s (NaN if none)", None),
    "final_p_s": ("Pa", "mean p_s over the final window", None),
    "sim_ok": ("1", "1 where the simulation completed", "min"),
}
"""``{metric: (SI unit, meaning, worst case over flows: 'min' or 'max')}``."""


# -- frequency-domain metrics, vectorised ----------------------------------------------------
_MINUS_3DB = 10.0 ** (-3.0 / 20.0)

@functools.lru_cache(maxsize=None)
def _loop_polys():
    return symbolic.loop_polynomials()


def _horner(coeffs, s):
    """Polynomial (coefficients (N,), descending powers) at ``s`` of shape (N, k)."""
    acc = None
    for c in coeffs:
        c = np.asarray(c, dtype=float)
        acc = c[..., None] * np.ones_like(s) if acc is None else acc * s + c[..., None]
    return acc


def _eval_loop(num, den, w):
    """``L(jw)`` for coefficient arrays (N,) and frequencies ``w`` of shape (N, k)."""
    s = 1j * w
    return _horner(num, s) / _horner(den, s)


def _bisect_log(f, lo, hi, n=48):
    """Vectorised bisection in ``log w`` of a sign change of ``f(w)`` between ``lo`` and ``hi``."""
    flo = f(lo)
    for _ in range(n):
        mid = np.sqrt(lo * hi)
        fm = f(mid)
        same = np.sign(fm) == np.sign(flo)
        lo = np.where(same, mid, lo)
        flo = np.where(same, fm, flo)
        hi = np.where(same, hi, mid)
    return np.sqrt(lo * hi)


def loop_margins(params=None, flow=RATED_FLOW, loop: str = "main-original", op=None, omega=None) -> dict:
    """Gain and phase margins of one of the paper's loops, vectorised over designs.

    The loop transfer functions are the exact ones of
    :func:`reliefvalve_lti.symbolic.loop_transfer_functions` (Eqs. 28, 31, 32, 34),
    each closed with negative feedback.  The conventions are python-control's
    (:func:`control.stability_margins`): phase crossings are where ``L(jw)`` crosses the
    negative real axis, the gain margin is ``1/|L|`` there, the phase margin is
    ``angle(L) mod 360 - 180`` at ``|L| = 1``; with several crossings the margin
    closest to instability is kept (smallest ``|log GM|``, smallest ``|PM|``).
    Crossings are located on ``omega`` and refined by bisection.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
    flow : float or array_like
        Flow [m^3/s].
    loop : {"main-original", "main-contrast", "pilot-original", "pilot-contrast"}
    op : OperatingPoint, optional
    omega : array_like, optional
        Search grid [rad/s], default :data:`DEFAULT_OMEGA`.

    Returns
    -------
    dict of ndarray (shape of the batch)
        ``gain_margin`` [dB] (``inf`` without a phase crossing), ``phase_margin`` [deg]
        (``inf`` without a gain crossing), ``phase_crossover`` and ``gain_crossover``
        [rad/s] (NaN where absent).
    """
    polys = _loop_polys()
    if loop not in polys:
        raise ReliefValveError(f"loop: {loop!r} is not one of {', '.join(polys)}")
    p = ValveParameters() if params is None else params
    if op is None:
        op = operating_point(p, flow, warn=False)
    op.require_main_open("the loop margins")
    w = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    num_e, den_e = polys[loop]
    vals = symbolic.numeric(tuple(num_e) + tuple(den_e), p, op)
    shape = np.broadcast(np.asarray(op.p_s), np.asarray(p.d_r2)).shape
    vals = [np.broadcast_to(np.asarray(v, dtype=float), shape).ravel() for v in vals]
    num, den = vals[:len(num_e)], vals[len(num_e):]
    N = vals[0].size
    W = np.broadcast_to(w, (N, w.size))
    L = _eval_loop(num, den, W)
    rows = np.arange(N)

    def at(ww):
        return _eval_loop(num, den, ww[:, None])[:, 0]

    # gain crossings |L| = 1
    lm = np.log(np.abs(L))
    cross = np.sign(lm[:, :-1]) != np.sign(lm[:, 1:])
    t = np.where(cross, lm[:, :-1] / np.where(cross, lm[:, :-1] - lm[:, 1:], 1.0), 0.0)
    Lc = L[:, :-1] + t * (L[:, 1:] - L[:, :-1])
    pm_grid = np.where(cross, np.remainder(np.angle(Lc, deg=True), 360.0) - 180.0, np.nan)
    has_gc = cross.any(axis=1)
    k = np.argmin(np.where(cross, np.abs(pm_grid), np.inf), axis=1)
    lo, hi = W[rows, k], W[rows, np.minimum(k + 1, w.size - 1)]
    wgc = _bisect_log(lambda ww: np.log(np.abs(at(ww))), lo, hi)
    pm = np.where(has_gc, np.remainder(np.angle(at(wgc), deg=True), 360.0) - 180.0, np.inf)
    wgc = np.where(has_gc, wgc, np.nan)
    # phase crossings: Im L changes sign with Re L < 0
    im = L.imag
    pcross = (np.sign(im[:, :-1]) != np.sign(im[:, 1:]))
    ti = np.where(pcross, im[:, :-1] / np.where(pcross, im[:, :-1] - im[:, 1:], 1.0), 0.0)
    Lp = L[:, :-1] + ti * (L[:, 1:] - L[:, :-1])
    pcross &= Lp.real < 0
    gm_grid = np.where(pcross, -np.log(np.abs(Lp)), np.nan)
    has_pc = pcross.any(axis=1)
    k = np.argmin(np.where(pcross, np.abs(gm_grid), np.inf), axis=1)
    lo, hi = W[rows, k], W[rows, np.minimum(k + 1, w.size - 1)]
    wpc = _bisect_log(lambda ww: at(ww).imag, lo, hi)
    gm = np.where(has_pc, -20.0 * np.log10(np.abs(at(wpc))), np.inf)
    wpc = np.where(has_pc, wpc, np.nan)
    return {"gain_margin": gm.reshape(shape), "phase_margin": pm.reshape(shape),
            "phase_crossover": wpc.reshape(shape), "gain_crossover": wgc.reshape(shape)}


def _modal(A, B, va_e):
    """Poles and residues of ``G_ps = p_s/Q`` (state 0) for stacked ``A`` (N,n,n), ``B`` (N,n,1)."""
    lam, V = np.linalg.eig(A)
    vb = np.linalg.solve(V, B.astype(complex))[..., 0]
    r = V[:, 0, :] * vb
    return lam, r, va_e


def _T(lam, r, va_e, w):
    """``T(jw) = 1 - jw (V_A/E) G_ps(jw)`` for frequencies ``w`` of shape (N, k)."""
    s = 1j * w
    G = np.zeros(w.shape, dtype=complex)
    for i in range(lam.shape[1]):
        G += r[:, i, None] / (s - lam[:, i, None])
    return 1.0 - s * va_e[:, None] * G                       # Eq. (8): Q - (V_A/E) s p_s = valve flow


def pressure_loop_response(params=None, flow=RATED_FLOW, model: str = "original", omega=None, op=None):
    """``T(jw) = 1 - jw (V_A/E) G_ps(jw)`` of the full coupled model, vectorised.

    ``G_ps = p_s / Q`` is the response of the full coupled linear model (Eqs. 19-27);
    by Eq. (8) ``T`` is the fraction of a flow disturbance that the valve carries
    away, the complementary sensitivity of its pressure loop.

    Returns
    -------
    ndarray, complex, shape ``batch + (len(omega),)``
    """
    p = ValveParameters() if params is None else params
    m = state_matrices(p, flow=flow, model=model, op=op)
    shape = m.A.shape[:-2]
    A = m.A.reshape((-1,) + m.A.shape[-2:])
    B = m.B.reshape((-1,) + m.B.shape[-2:])
    va_e = np.broadcast_to(np.asarray(p.V_A / p.E, dtype=float), shape).ravel()
    w = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    lam, r, va_e = _modal(A, B, va_e)
    T = _T(lam, r, va_e, np.broadcast_to(w, (A.shape[0], w.size)))
    return T.reshape(shape + (w.size,))


def frequency_metrics(params=None, flow=RATED_FLOW, model: str = "original", op=None, omega=None,
                      immunity_band=IMMUNITY_BAND) -> dict:
    """Rapidity, immunity and loop margins of many designs (main stage open everywhere).

    Returns
    -------
    dict of ndarray (shape of the batch)
        ``bandwidth`` [rad/s] and ``immunity`` [dB] of ``p_s/Q``
        (:func:`reliefvalve_lti.margins.bandwidth`, :func:`~reliefvalve_lti.margins.immunity`);
        ``flow_bandwidth`` [rad/s] (first frequency where ``|T|`` falls 3 dB below
        ``T(0) = 1``, i.e. below ``10^(-3/20)`` as in :func:`control.bandwidth`, refined by
        bisection) and ``flow_immunity`` [dB] (``-20 log10 max |T|`` over ``immunity_band``);
        ``gain_margin_main``, ``gain_margin_pilot`` [dB], ``phase_margin_main``,
        ``phase_margin_pilot`` [deg] of the paper's loops (:func:`loop_margins`).
    """
    from . import margins
    check_model(model)
    p = ValveParameters() if params is None else params
    if op is None:
        op = operating_point(p, flow, warn=False)
    m = state_matrices(p, model=model, op=op)
    shape = m.A.shape[:-2]
    A = m.A.reshape((-1,) + m.A.shape[-2:])
    B = m.B.reshape((-1,) + m.B.shape[-2:])
    N = A.shape[0]
    va_e = np.broadcast_to(np.asarray(p.V_A / p.E, dtype=float), shape).ravel()
    w = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    lam, r, va_e = _modal(A, B, va_e)
    W = np.broadcast_to(w, (N, w.size))
    magT = np.abs(_T(lam, r, va_e, W))
    below = magT < _MINUS_3DB
    has = below.any(axis=1)
    k = np.argmax(below, axis=1)
    rows = np.arange(N)
    lo = W[rows, np.maximum(k - 1, 0)]
    hi = W[rows, k]
    bw = _bisect_log(lambda ww: np.abs(_T(lam, r, va_e, ww[:, None])[:, 0]) - _MINUS_3DB, lo, hi)
    bw = np.where(has & (k > 0), bw, np.nan)
    wb = np.logspace(np.log10(immunity_band[0]), np.log10(immunity_band[1]), 301)
    imm = -20.0 * np.log10(np.abs(_T(lam, r, va_e, np.broadcast_to(wb, (N, wb.size)))).max(axis=1))
    out = {"bandwidth": np.ravel(margins.bandwidth(p, model=model, op=op)),
           "immunity": np.ravel(margins.immunity(p, model=model, op=op)),
           "flow_bandwidth": bw, "flow_immunity": imm}
    suffix = "original" if model == "original" else "contrast"
    for stage in ("main", "pilot"):
        mg = loop_margins(p, loop=f"{stage}-{suffix}", op=op, omega=w)
        out[f"gain_margin_{stage}"] = np.ravel(mg["gain_margin"])
        out[f"phase_margin_{stage}"] = np.ravel(mg["phase_margin"])
    return {k: v.reshape(shape) for k, v in out.items()}


def evaluate_design(params=None, flow=RATED_FLOW, model: str = "original") -> dict:
    """All linear metrics (:data:`LINEAR_METRICS`) of many designs; NaN where the main poppet
    is seated.  Returns a dict of arrays of the broadcast shape, plus ``main_open``."""
    p = ValveParameters() if params is None else params
    lin = evaluate_linear(p, flow, model)
    shape = lin["main_open"].shape
    out = dict(lin)
    for k in LINEAR_METRICS:
        out.setdefault(k, np.full(shape, np.nan))
    open_ = lin["main_open"]
    if open_.any():
        op = operating_point(p, flow, warn=False)
        idx = np.nonzero(open_.ravel())[0]
        sub_p, sub_op = _subset(p, op, shape, idx)
        fm = frequency_metrics(sub_p, model=model, op=sub_op)
        for k, v in fm.items():
            out[k].ravel()[idx] = np.ravel(v)
    return out


# -- nonlinear metrics (batch simulation) ---------------------------------------------------
_SIM_LOCK = threading.Lock()
"""Serialises the compiled batch simulator within one process: it already runs on every
core (``numba.prange``), so concurrent calls from worker threads would only oversubscribe."""

SIM_T_STEP = 0.05
"""Time of the 0 -> Q flow step of the nonlinear scenario [s] (Sec. 5.4)."""

SIM_MIN_DURATION = 0.2
"""Shortest simulated time after the step [s] (the paper's runs end 0.1 s after the step;
twice that lets slowly decaying transients die out before the final window)."""

SIM_SETTLE_FACTOR = 4.0
"""The simulated time after the step is at least this many times the charging-time bound
of chamber A (:func:`reliefvalve_lti.simulation.charging_time_bound`) plus the window,
so that the final window measures what is sustained, not the end of the pressure rise."""

SIM_DURATION_STEP = 0.05
"""Durations are rounded up to a multiple of this [s], so that designs share runs of equal
length (one batch call each) while each design's duration depends on that design only."""


def simulation_end_time(params, flow):
    """End time of the nonlinear step scenario of each design [s]:
    ``t_step + max(SIM_MIN_DURATION, SIM_SETTLE_FACTOR * bound + window)``, the duration
    rounded up to a multiple of :data:`SIM_DURATION_STEP`; ``bound`` is the charging-time
    bound of chamber A at ``flow``.  Vectorised."""
    from .simulation import charging_time_bound, WINDOW
    bound = np.asarray(charging_time_bound(params, flow), dtype=float)
    need = SIM_SETTLE_FACTOR * bound + WINDOW
    dur = np.maximum(SIM_MIN_DURATION, np.ceil(need / SIM_DURATION_STEP - 1e-9) * SIM_DURATION_STEP)
    out = SIM_T_STEP + dur
    return float(out) if np.ndim(out) == 0 else out


def nonlinear_metrics(params=None, flow=RATED_FLOW, model: str = "original", *, t_end: float | None = None,
                      **sim_options) -> dict:
    """Step-response metrics of many designs from the nonlinear batch simulator.

    Each design is simulated for the paper's scenario (Sec. 5.4): the flow steps from
    0 to ``flow`` at ``t = 50 ms`` (valve at rest before), with
    :func:`reliefvalve_lti.simulation.simulate_batch` (compiled RODAS4, every core).
    Unless ``t_end`` is given, each design runs to its :func:`simulation_end_time`, long
    enough for chamber A to charge, so the final 20 ms window measures what is
    sustained; designs with equal flow and end time share one batch call (a design's
    result does not depend on the other designs of the call).
    See :mod:`reliefvalve_lti.simulation` for the metric definitions.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
    flow : float or array_like
        Final flow of the step [m^3/s], broadcast against the batch.
    model : {"original", "contrast"}
    t_end : float, optional
        End time of every run [s].
    **sim_options
        Passed to ``simulate_batch`` (``rtol``, ``atol``, ``dt_out``, ...).

    Returns
    -------
    dict of ndarray, broadcast shape of ``params`` and ``flow``
        ``reach_time``, ``settling_time`` [s], ``ripple`` [Pa], ``oscillation_frequency``
        [rad/s] (NaN unless the oscillation is sustained), ``final_p_s`` [Pa] and
        ``sim_ok`` (1 where the run completed; failed runs hold NaN metrics).
    """
    try:
        from .simulation import simulate_batch
    except ImportError:
        raise ReliefValveError("nonlinear metrics need the batch simulator reliefvalve_lti.simulation."
                               "simulate_batch, which is not available in this installation") from None
    check_model(model)
    p = ValveParameters() if params is None else params
    q = np.asarray(flow, dtype=float)
    shape = np.broadcast_shapes(np.shape(q), p.shape if isinstance(p, ParameterBatch) else ())
    qf = np.broadcast_to(q, shape).ravel()
    if isinstance(p, ParameterBatch):
        arrays = {n: np.broadcast_to(a, shape).ravel() for n, a in p.to_dict().items()}
    else:
        arrays = {n: np.full(qf.size, v) for n, v in p.to_dict().items()}
    names = ("reach_time", "settling_time", "ripple", "oscillation_frequency", "final_p_s")
    out = {k: np.full(qf.size, np.nan) for k in names}
    out["sim_ok"] = np.zeros(qf.size)
    allp = ParameterBatch(arrays)
    tes = (np.broadcast_to(simulation_end_time(allp, qf), qf.shape) if t_end is None
           else np.full(qf.size, float(t_end)))
    groups = {}
    for i, key in enumerate(zip(qf.tolist(), np.round(tes, 9).tolist())):
        groups.setdefault(key, []).append(i)
    for (qv, te), idx in groups.items():
        idx = np.asarray(idx)
        sub = ParameterBatch({n: a[idx] for n, a in arrays.items()})
        with _SIM_LOCK:
            res = simulate_batch(sub, model, "step", flow=float(qv), t_step=SIM_T_STEP, t_end=te,
                                 on_failure="nan", **sim_options)
        for k in names:
            out[k][idx] = res.metrics[k]
        out["sim_ok"][idx] = res.ok
    return {k: v.reshape(shape) for k, v in out.items()}


def _sweep_task(payload):
    base, fields, flows, model, nonlinear, sim_options = payload
    p = ParameterBatch.from_base(base, **fields) if fields else base
    out = evaluate_design(p, flows, model)
    if nonlinear:
        nl = nonlinear_metrics(p, flows, model, **sim_options)
        out.update(nl)
    return {k: np.broadcast_to(np.asarray(v, dtype=float), flows.shape).copy() for k, v in out.items()}


def run_design_points(base, fields, flows, model="original", *, nonlinear=False, sim_options=None,
                      executor=None, client=None, results_file=None, study=None, progress=None,
                      desc="design points", chunk_size: int | None = None) -> dict:
    """:func:`evaluate_design` (and, with ``nonlinear``, :func:`nonlinear_metrics`) over
    flattened points in fixed chunks on the chosen executor.  Returns 1-D arrays."""
    sim_options = dict(sim_options or {})
    chunk_size = chunk_size or (64 if nonlinear else 500)
    slices = chunk_slices(flows.size, chunk_size)
    payloads = [(base, {k: v[s] for k, v in fields.items()}, flows[s], model, nonlinear, sim_options)
                for s in slices]
    keys = [f"{s.start}-{s.stop}" for s in slices]
    if study is not None:
        study = dict(study, chunk_size=chunk_size, nonlinear=bool(nonlinear), sim_options=sim_options)
    parts = run_tasks(_sweep_task, payloads, keys=keys, executor=executor, client=client,
                      results_file=results_file, study=study, progress=progress, desc=desc)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


# -- sweeps and the trade-off ------------------------------------------------------------------
def default_flow_range(params: ValveParameters | None = None) -> tuple[float, float]:
    """The operating range used by default: 10 L/min (or 1.5 x the main-stage opening flow,
    if higher) to 120 L/min [m^3/s]."""
    p = ValveParameters() if params is None else params
    lo = max(10.0 / 60e3, 1.5 * float(cracking_pressures(p).main_flow))
    return lo, 120.0 / 60e3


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
        :data:`LINEAR_METRICS` (and :data:`NONLINEAR_METRICS` with the simulator), SI
        units as :data:`METRIC_INFO`; NaN where the main poppet is seated.
    main_open : ndarray of bool, shape (m, n)
    model : str
    params : ValveParameters
        Base parameter set.
    """

    name: str
    values: np.ndarray
    flows: np.ndarray
    metrics: dict
    main_open: np.ndarray
    model: str = "original"
    params: ValveParameters = field(default_factory=ValveParameters, repr=False)

    def worst(self, metric: str) -> np.ndarray:
        """Worst case of ``metric`` over the flows (direction from :data:`METRIC_INFO`), shape (n,)."""
        how = METRIC_INFO[metric][2]
        v = self.metrics[metric]
        with np.errstate(all="ignore"):
            import warnings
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

    def plot(self, axes=None, **kw):
        """Trade-off figure (see :func:`reliefvalve_lti.plotting.design.plot_tradeoff`)."""
        from .plotting.design import plot_tradeoff
        return plot_tradeoff(self, axes=axes, **kw)

    def to_dict(self) -> dict:
        return {"name": self.name, "values": self.values.tolist(), "flows": self.flows.tolist(),
                "model": self.model, "unit": axis_unit(self.name),
                "metrics": {k: v.tolist() for k, v in self.metrics.items()},
                "worst_case": {k: self.worst(k).tolist() for k in self.metrics if METRIC_INFO[k][2]},
                "main_open": self.main_open.tolist(),
                "units": {k: METRIC_INFO[k][0] for k in self.metrics}}

    def to_csv(self, path=None) -> str:
        """Long-format CSV, one row per (value, flow), SI units."""
        F, V = np.meshgrid(self.flows, self.values, indexing="ij")
        cols = {self.name: V, "flow": F, "main_open": self.main_open.astype(int)}
        cols.update(self.metrics)
        return write_csv(path, cols)


def parameter_sweep(params: ValveParameters | None = None, name: str = "d_r2", values=None, flows=None,
                    model: str = "original", *, nonlinear: bool = False, sim_options: dict | None = None,
                    executor=None, client=None, results_file=None, progress: bool | None = None,
                    chunk_size: int | None = None) -> SweepResult:
    """Sweep one parameter over a set of flows: stability, rapidity, immunity (and, with
    ``nonlinear=True``, step-response metrics from the batch simulator).

    Parameters
    ----------
    params : ValveParameters, optional
        Base parameter set, default Table 3.
    name : str
        The swept parameter (a field of :class:`ValveParameters`).
    values : array_like, optional
        Its values (SI numbers or strings with units); default for ``d_r2``: 0.2-2.0 mm,
        37 points.
    flows : array_like, optional
        Flows [m^3/s]; default 12 flows over :func:`default_flow_range`.
    model : {"original", "contrast"}
    nonlinear : bool
        Also simulate every (value, flow) step response (``reach_time``,
        ``settling_time``, ``ripple``).
    sim_options : dict, optional
        Passed to the simulator.
    executor, client, results_file, progress, chunk_size
        See :func:`reliefvalve_lti.parallel.run_tasks`.

    Returns
    -------
    SweepResult
    """
    check_model(model)
    base = ValveParameters() if params is None else params
    if values is None:
        if name != "d_r2":
            raise ParameterError(f"values: give the values of {name!r} to sweep")
        values = np.linspace(0.2e-3, 2.0e-3, 37)
    name, values = axis_values(name, values, "name" if name == AXIS_FLOW else None)
    if name == AXIS_FLOW:
        raise ParameterError("name: sweep a parameter; flows are given with flows=")
    if model == "contrast" and name in ("d_r2", "l_r2"):
        raise ReliefValveError(f"model: the contrast valve has no orifice R2, so sweeping {name} needs "
                               f"model='original'")
    if flows is None:
        flows = np.linspace(*default_flow_range(base), 12)
    _, flows = axis_values(AXIS_FLOW, flows, "flows")
    F, V = np.meshgrid(flows, values, indexing="ij")
    fields = {name: V.ravel().copy()}
    study = _study("parameter_sweep", base, [[AXIS_FLOW, flows], [name, values]], RATED_FLOW, model)
    res = run_design_points(base, fields, F.ravel().copy(), model, nonlinear=nonlinear, sim_options=sim_options,
                            executor=executor, client=client, results_file=results_file, study=study,
                            progress=progress, desc=f"sweep {name}", chunk_size=chunk_size)
    shape = F.shape
    main_open = res.pop("main_open").reshape(shape).astype(bool)
    metrics = {k: v.reshape(shape) for k, v in res.items()}
    return SweepResult(name=name, values=values, flows=flows, metrics=metrics, main_open=main_open,
                       model=model, params=base)


def orifice_tradeoff(params: ValveParameters | None = None, d_r2=None, flows=None, *, nonlinear: bool = False,
                     **kw) -> SweepResult:
    """The orifice trade-off: :func:`parameter_sweep` over ``d_r2`` (default 0.2-2.0 mm) and
    the operating flow range, original valve.  ``.plot()`` draws the trade-off figure."""
    return parameter_sweep(params, "d_r2", d_r2, flows, "original", nonlinear=nonlinear, **kw)


# -- recommendation ---------------------------------------------------------------------------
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

    @property
    def feasible(self) -> bool:
        return self.d_r2 is not None

    def plot(self, ax=None, **kw):
        """Worst-case damping against d_r2 with the requirement and the recommendation marked."""
        from .plotting.design import plot_recommendation
        return plot_recommendation(self, ax=ax, **kw)

    def to_dict(self) -> dict:
        return {"d_r2": self.d_r2, "feasible": self.feasible, "requirement": dict(self.requirement),
                "flow_range": list(self.flow_range), "flows": np.asarray(self.flows).tolist(),
                "d_r2_range": list(self.d_r2_range), "margin": dict(self.margin), "achieved": dict(self.achieved),
                "above": self.above, "d_r2_above": self.d_r2_above, "limited_by": self.limited_by,
                "feasible_intervals": [list(i) for i in self.feasible_intervals],
                "grid": {k: np.asarray(v).tolist() for k, v in self.grid.items()},
                "verified": self.verified, "tol": self.tol,
                "units": {"d_r2": "m", "flow_range": "m^3/s", "min_damping": "1", "max_ripple": "Pa"}}

    def to_csv(self, path=None) -> str:
        """The coarse scan as CSV: ``d_r2`` [m] and the worst case of each required metric (SI)."""
        return write_csv(path, {k: np.asarray(v) for k, v in self.grid.items()})

    def summary(self) -> str:
        """One line: the recommendation and its margin (SI values shown in mm, L/min, MPa)."""
        req = ", ".join(f"min damping >= {v:.4g}" if k == "min_damping" else f"ripple <= {v / 1e6:.4g} MPa"
                        for k, v in self.requirement.items())
        fr = f"{self.flow_range[0] * 60e3:.4g}-{self.flow_range[1] * 60e3:.4g} L/min"
        if not self.feasible:
            best = self.grid.get("min_damping")
            extra = (f"; the best worst-case damping found is {np.nanmax(best):.4g}" if best is not None else "")
            return f"no d_r2 in {self.d_r2_range[0] * 1e3:.4g}-{self.d_r2_range[1] * 1e3:.4g} mm meets {req} over {fr}{extra}"
        parts = []
        for k, m in self.margin.items():
            parts.append(f"damping margin {m:+.4g}" if k == "min_damping" else f"ripple margin {m / 1e6:+.4g} MPa")
        lim = ("the requirement fails just above, at "
               f"{self.d_r2_above * 1e3:.5g} mm" if self.limited_by == "requirement"
               else "the requirement holds up to the top of the searched range")
        return (f"d_r2 = {self.d_r2 * 1e3:.5g} mm meets {req} over {fr} ({', '.join(parts)}); {lim}")


def _worst_linear(params, d, flows, model="original"):
    """Worst-case (over flows) min damping for each diameter in ``d`` (1-D) [-]."""
    D, F = np.meshgrid(d, flows, indexing="ij")
    res = evaluate_linear(ParameterBatch.from_base(params, d_r2=D), F, model)
    z = res["min_damping"]
    if not res["main_open"].all():
        bad = F[~res["main_open"]].min()
        raise OperatingPointError(
            f"flow range: at {bad * 60e3:.4g} L/min the main poppet is seated; the damping requirement needs "
            f"the main stage open (this valve opens its main stage at {cracking_pressures(params).main_flow * 60e3:.4g} L/min)")
    k = np.argmin(z, axis=1)
    return z.min(axis=1), flows[k]


def _worst_ripple(params, d, flows, model, sim_options):
    D, F = np.meshgrid(d, flows, indexing="ij")
    res = nonlinear_metrics(ParameterBatch.from_base(params, d_r2=D), F, model, **sim_options)
    r = np.asarray(res["ripple"])
    k = np.argmax(r, axis=1)
    return r.max(axis=1), flows[k]


def recommend(params: ValveParameters | None = None, min_damping: float | None = None,
              max_ripple: float | None = None, flow_range=None, *, n_flows: int = 12,
              d_r2_range=(0.2e-3, 2.0e-3), n_grid: int = 37, tol: float = 1e-6,
              ripple_flows: int = 3, ripple_tol: float = 1e-5, sim_options: dict | None = None) -> Recommendation:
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
        [m^3/s]; default :func:`default_flow_range`.
    n_flows : int
        Flows sampled evenly over the range, ends included.
    d_r2_range : (float, float)
        Searched diameters [m].
    n_grid : int
        Diameters of the coarse scan.
    tol : float
        Bisection tolerance on d_r2 [m].

    Returns
    -------
    Recommendation

    Examples
    --------
    >>> r = recommend(min_damping=0.1, flow_range=(10 / 60e3, 120 / 60e3))
    >>> r.limited_by, round(r.d_r2 * 1e3, 3)
    ('search range', 2.0)
    """
    base = ValveParameters() if params is None else params
    if min_damping is None and max_ripple is None:
        raise ReliefValveError("requirement: give min_damping and/or max_ripple")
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

    def evaluate(d):
        d = np.atleast_1d(np.asarray(d, dtype=float))
        out, slack = {}, []
        if "min_damping" in req:
            z, wf = _worst_linear(base, d, flows)
            out["min_damping"], out["worst_flow_damping"] = z, wf
            slack.append(z - req["min_damping"])
        if "max_ripple" in req:
            r, wf = _worst_ripple(base, d, rflows, "original", sim_options)
            out["ripple"], out["worst_flow_ripple"] = r, wf
            slack.append((req["max_ripple"] - r) / req["max_ripple"])
        return out, np.min(slack, axis=0)

    grid = np.linspace(d_lo, d_hi, int(n_grid))
    g_out, g_slack = evaluate(grid)
    ok = g_slack >= 0
    step_tol = ripple_tol if "max_ripple" in req else tol

    def refine(a, b):
        """Edge between a (meets) and b (fails), returns (meets, fails)."""
        while abs(b - a) > step_tol:
            m = 0.5 * (a + b)
            if evaluate(m)[1][0] >= 0:
                a = m
            else:
                b = m
        return a, b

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
    if not intervals:
        return Recommendation(d_r2=None, requirement=req, flow_range=(q_lo, q_hi), flows=flows,
                              d_r2_range=(d_lo, d_hi), margin={}, achieved={}, above=None, d_r2_above=None,
                              limited_by="infeasible", feasible_intervals=[], grid=grid_out, verified=False,
                              tol=step_tol)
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
    verified = _verify(base, d_rec, d_above, flows, req, achieved, above)
    return Recommendation(d_r2=d_rec, requirement=req, flow_range=(q_lo, q_hi), flows=flows,
                          d_r2_range=(d_lo, d_hi), margin=margin, achieved=achieved, above=above,
                          d_r2_above=d_above, limited_by=limited, feasible_intervals=intervals, grid=grid_out,
                          verified=verified, tol=step_tol)


def _direct_min_damping(params, d, flows):
    """Worst-case damping by the core's per-design route (one ``poles()`` call per flow)."""
    from .linear_model import poles
    p = params.replace(d_r2=d, allow_implausible=True)
    z = []
    for q in flows:
        pl = poles(p, flow=float(q))
        z.append(float(np.min(-pl.real / np.abs(pl))))
    return min(z)


def _verify(params, d_rec, d_above, flows, req, achieved, above) -> bool:
    """Re-check the damping requirement per design; the ripple figure is re-used (it is a
    direct evaluation already)."""
    ok = True
    if "min_damping" in req:
        z = _direct_min_damping(params, d_rec, flows)
        ok &= z >= req["min_damping"] and abs(z - achieved["min_damping"]) <= 1e-9
        if d_above is not None and above is not None and "min_damping" in above:
            za = _direct_min_damping(params, d_above, flows)
            # above fails on the combined requirement; with damping alone it must fail on damping
            if "max_ripple" not in req:
                ok &= za < req["min_damping"]
    if "max_ripple" in req:
        ok &= achieved["ripple"] <= req["max_ripple"]
        if above is not None and "min_damping" not in req:
            ok &= above["ripple"] > req["max_ripple"]
    return bool(ok)
