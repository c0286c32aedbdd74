"""Per-design metrics of many designs at once: every design its own operating point.

This module holds every vectorised metric of the design studies (maps, sweeps,
recommendation, Monte Carlo); the studies themselves (axes, chunks, executors) are in
:mod:`reliefvalve_lti.study`.  Each function takes a :class:`ValveParameters` or a
:class:`ParameterBatch` and a flow (scalar or array), broadcasts them, solves the
operating point of every design (Eqs. 1-7) and returns a dict of arrays of the
broadcast shape.

stability (:func:`evaluate_linear`)
    ``max_real_part`` [rad/s] and ``min_damping`` [-] of the poles of the full coupled
    model (Eqs. 19-27), ``least_damped_frequency`` [rad/s].  Damping convention
    ``zeta = -Re(p)/|p|``; a pole at the origin has ``zeta = 0`` (marginally stable).
loop margins (:func:`loop_margins`)
    gain and phase margins of the paper's loops (``main``: Eq. 32 / 34, ``pilot``:
    Eq. 28 / 31), python-control's conventions, tested against
    :func:`control.stability_margins`.
rapidity (:func:`frequency_metrics`)
    ``bandwidth`` [rad/s]: the closed-loop bandwidth of ``p_s/Q``
    (:func:`reliefvalve_lti.margins.bandwidth`) and ``flow_bandwidth`` [rad/s], the
    bandwidth of ``T(jw) = 1 - jw (V_A / E) G_ps(jw)`` with ``G_ps = p_s / Q``
    (:func:`pressure_loop_response`).  By Eq. (8), ``T`` is the part of a flow
    disturbance ``Q`` that the valve carries away (through R1 and the main port) rather
    than storing it in the compressibility of chamber A: ``T(0) = 1`` (a relief valve
    passes all the extra flow in steady state) and ``T -> 0`` at high frequency, so
    ``T`` is the complementary sensitivity of the valve's pressure loop and
    ``flow_bandwidth`` the speed at which the valve takes over a flow change.  Both
    bandwidths use the toolkit's one definition: the first frequency where the gain
    falls to ``|H(0)|/sqrt(2)`` (half power, -3.01 dB).
immunity (:func:`frequency_metrics`)
    ``immunity`` [dB]: the high-frequency rejection of ``p_s/Q``
    (:func:`reliefvalve_lti.margins.immunity`, its own band).  Above 1e4 rad/s ``p_s/Q``
    is set by the compliance of the large chamber A, so this measure hardly depends on
    R2; ``flow_immunity`` [dB] = ``-20 log10 max |T(jw)|`` over
    :data:`FLOW_IMMUNITY_BAND` (2e3-2e5 rad/s, which contains both poppet resonances) is
    how much of a high-frequency flow disturbance makes the poppets move (the paper's
    "immunity", Secs. 4.2.1, 4.3.3).  Larger is better for both.
step response (:func:`nonlinear_metrics`)
    ``reach_time``, ``settling_time`` [s] and ``ripple`` [Pa] (peak-to-peak ``p_s`` at
    the end, the paper's "pressure fluctuation amplitude", Sec. 5.3) of the 0 -> Q step
    (Sec. 5.4) from the nonlinear batch simulator, each design run to its
    :func:`simulation_end_time`.
"""
from __future__ import annotations

import threading

import numpy as np

from . import generated_expressions
from .errors import ReliefValveError
from .linear_model import check_model, poles, state_matrices
from .lti import damping_ratio, log_bisect, modal_form
from .parameters import ParameterBatch, resolve_params
from .steady_state import operating_point, resolve_flow

__all__ = ["evaluate_linear", "evaluate_design", "frequency_metrics", "loop_margins", "pressure_loop_response",
           "nonlinear_metrics", "simulation_end_time", "static_operating_point", "subset",
           "FLOW_IMMUNITY_BAND", "DEFAULT_OMEGA", "HALF_POWER", "STATIC_FIELDS", "LINEAR_METRICS",
           "NONLINEAR_METRICS", "METRIC_INFO", "SIM_T_STEP", "SIM_MIN_DURATION", "SIM_SETTLE_FACTOR",
           "SIM_DURATION_STEP"]

FLOW_IMMUNITY_BAND = (2.0e3, 2.0e5)
"""Band of ``flow_immunity`` [rad/s]: above the pressure-loop bandwidth (a few hundred
rad/s at Table 3), containing both poppet resonances (about 5.5e3 and 1.7e4 rad/s at
Table 3).  (``immunity`` of ``p_s/Q`` uses the band of :func:`reliefvalve_lti.margins.immunity`.)"""

DEFAULT_OMEGA = np.logspace(0.0, 7.0, 701)
"""Frequency grid of the vectorised frequency-domain metrics [rad/s] (100 points per
decade; every crossing found on it is then refined by bisection)."""

HALF_POWER = 1.0 / np.sqrt(2.0)
"""Gain ratio that defines a bandwidth: ``|H(w_b)| = |H(0)|/sqrt(2)`` (half power, -3.01 dB) [-]."""

LINEAR_METRICS = ("max_real_part", "min_damping", "least_damped_frequency", "bandwidth", "immunity",
                  "flow_bandwidth", "flow_immunity", "gain_margin_main", "phase_margin_main", "gain_margin_pilot",
                  "phase_margin_pilot")
NONLINEAR_METRICS = ("reach_time", "settling_time", "ripple", "oscillation_frequency", "dominant_frequency",
                     "main_seat_impacts", "pilot_seat_impacts", "chatter", "final_p_s", "sim_ok")
"""Step-response metrics of :func:`nonlinear_metrics` (definitions in :mod:`reliefvalve_lti.simulation`)."""

METRIC_INFO = {
    "max_real_part": ("rad/s", "largest real part of the poles", "max"),
    "min_damping": ("1", "smallest damping ratio of the poles", "min"),
    "least_damped_frequency": ("rad/s", "|p| of the least damped pole", None),
    "bandwidth": ("rad/s", "closed-loop bandwidth of p_s/Q (margins.bandwidth)", "min"),
    "immunity": ("dB", "high-frequency rejection of p_s/Q (margins.immunity)", "min"),
    "flow_bandwidth": ("rad/s", "half-power bandwidth of T = 1 - jw (V_A/E) p_s/Q", "min"),
    "flow_immunity": ("dB", "attenuation of T over FLOW_IMMUNITY_BAND", "min"),
    "gain_margin_main": ("dB", "gain margin of the main loop (Eq. 32/34)", "min"),
    "phase_margin_main": ("deg", "phase margin of the main loop (Eq. 32/34)", "min"),
    "gain_margin_pilot": ("dB", "gain margin of the pilot loop (Eq. 28/31)", "min"),
    "phase_margin_pilot": ("deg", "phase margin of the pilot loop (Eq. 28/31)", "min"),
    "reach_time": ("s", "step 0 -> Q: first time p_s reaches 98 % of its final value", "max"),
    "settling_time": ("s", "step 0 -> Q: time p_s stays within +-2 %", "max"),
    "ripple": ("Pa", "peak-to-peak p_s at the end of the step response", "max"),
    "oscillation_frequency": ("rad/s", "frequency of a sustained oscillation of p_s (NaN if none)", None),
    "dominant_frequency": ("rad/s", "FFT peak of p_s over the final window (NaN without ripple)", None),
    "main_seat_impacts": ("count", "impacts of the main poppet on its seat over the step response", "max"),
    "pilot_seat_impacts": ("count", "impacts of the pilot poppet on its seat over the step response", "max"),
    "chatter": ("1", "1 where a poppet hits its seat 3 or more times in the final window while p_s oscillates", "max"),
    "final_p_s": ("Pa", "mean p_s over the final window", None),
    "sim_ok": ("1", "1 where the simulation completed", "min"),
}
"""``{metric: (SI unit, meaning, worst case over flows: 'min' or 'max')}``."""

STATIC_FIELDS = ("k_1", "k_2", "x_0", "y_0", "d_1", "d_2", "alpha", "beta", "d_r1", "C_r1", "C_d1", "C_d2",
                 "C_v1", "C_v2", "rho")
"""Fields that enter the static Eqs. (1)-(7).  The others (``d_r2, l_r2``: R2 carries no
flow in steady state; ``V_A, V_B, V_C, E``: compressibility; ``m_1, m_2`` ... damping
fields) act only on the dynamics, so designs that differ only in them share one
operating point.
``tests/test_batch.py`` checks that changing any other field leaves the
operating point unchanged."""

_OP_FIELDS = ("flow", "p_s", "p_b", "p_c", "x", "y", "Q_x", "Q_y", "Q_r1", "Q_r2", "main_open", "pilot_open")


# -- generic numerics from reliefvalve_lti.lti ------------------------------------------------
def _sign_bisect(f, lo, hi, n=48):
    """Vectorised bisection in ``log w`` of a sign change of ``f(w)`` between ``lo`` and ``hi``
    (:func:`reliefvalve_lti.lti.log_bisect`, ``n`` halvings); returns the geometric midpoint of
    the final bracket [unit of w]."""
    s0 = np.sign(f(lo))
    lo, hi = log_bisect(lambda w: np.sign(f(w)) == s0, lo, hi, n=n, at_lo=True)
    return np.sqrt(lo * hi)


def _modal(A, B):
    """Poles and residues of ``G_ps = p_s/Q`` (state 0) for stacked ``A`` (N,n,n), ``B`` (N,n,1)
    (:func:`reliefvalve_lti.lti.modal_form`)."""
    e0 = np.zeros(A.shape[-1])
    e0[0] = 1.0                                               # output p_s = state 0
    mf = modal_form(A, B, e0, method="solve")
    return mf.poles, mf.residues


def _T(lam, r, va_e, w):
    """``T(jw) = 1 - jw (V_A/E) G_ps(jw)`` for frequencies ``w`` of shape (N, k)."""
    s = 1j * w
    G = np.zeros(w.shape, dtype=complex)
    for i in range(lam.shape[1]):
        G += r[:, i, None] / (s - lam[:, i, None])
    return 1.0 - s * va_e[:, None] * G                       # Eq. (8): Q - (V_A/E) s p_s = valve flow


# -- operating points of many designs --------------------------------------------------------
def _batch_shape(p, q):
    return np.broadcast_shapes(np.shape(q), p.shape if isinstance(p, ParameterBatch) else ())


def static_operating_point(params=None, *, flow=None, shape=None):
    """Operating points of many designs, solved once per distinct static design.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Flow ``Q_p - Q_L`` [m^3/s]; default the operating flow.
    shape : tuple, optional
        Broadcast shape of the designs (default: of ``params`` and ``flow``).

    Returns
    -------
    OperatingPoint
        1-D (C order over ``shape``); designs equal in :data:`STATIC_FIELDS` and flow share
        one solution of Eqs. (1)-(7).
    """
    p = resolve_params(params)
    q = np.asarray(resolve_flow(p, flow), dtype=float)
    shape = _batch_shape(p, q) if shape is None else shape
    q = np.broadcast_to(q, shape).ravel()
    if not isinstance(p, ParameterBatch):
        uq, inv = np.unique(q, return_inverse=True)
        op = operating_point(p, flow=uq, warn=False)
    else:
        cols = [np.broadcast_to(getattr(p, n), shape).ravel() for n in STATIC_FIELDS]
        cols = [c for c in cols if c.size and np.ptp(c) > 0] + [q]
        key = np.column_stack(cols)
        ukey, inv = np.unique(key, axis=0, return_inverse=True)
        inv = np.ravel(inv)
        first = np.zeros(ukey.shape[0], dtype=int)
        first[inv[::-1]] = np.arange(inv.size)[::-1]               # first point of every distinct design
        arrays = {n: np.broadcast_to(a, shape).ravel()[first] for n, a in p.to_dict().items()}
        op = operating_point(ParameterBatch(arrays), flow=q[first], warn=False)
    vals = {name: np.atleast_1d(np.asarray(getattr(op, name)))[np.ravel(inv)] for name in _OP_FIELDS}
    return type(op)(params=None, **vals)


def subset(params, op, *, shape, index):
    """The parameter sets and operating points at flat indices ``index`` (1-D) of ``shape``.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch
    op : OperatingPoint
        Broadcastable to ``shape``.
    shape : tuple
        Shape of the designs.
    index : array of int
        Flat (C order) indices.

    Returns
    -------
    (ValveParameters or ParameterBatch, OperatingPoint)
    """
    if isinstance(params, ParameterBatch):
        arrays = {n: np.broadcast_to(a, shape).ravel()[index] for n, a in params.to_dict().items()}
        sub_p = ParameterBatch(arrays)
    else:
        sub_p = params
    vals = {name: np.broadcast_to(np.asarray(getattr(op, name)), shape).ravel()[index] for name in _OP_FIELDS}
    return sub_p, type(op)(params=sub_p, **vals)


# -- linear stability -----------------------------------------------------------------------
def evaluate_linear(params=None, *, flow=None, model: str = "original", circuit=None) -> dict:
    """Linear stability metrics of many designs at once, each at its own operating point.

    The operating point (Eqs. 1-7) is solved once per distinct *static* design
    (:data:`STATIC_FIELDS` and flow), the state matrices (Eqs. 19-27) and the poles for
    every design.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3; a batch evaluates every set.
    flow : float or array_like, optional
        Flow ``Q_p - Q_L`` [m^3/s], broadcast against the batch; default the operating flow.
    model : {"original", "contrast"}
    circuit : Circuit, optional
        The valve in its circuit (:class:`reliefvalve_lti.circuit.Circuit`; its array fields
        broadcast against the batch): the poles are those of the coupled valve + line model,
        :func:`reliefvalve_lti.linear_model.poles` with ``circuit=`` (``V_A`` is then the valve's
        own inlet chamber).  None (default): the isolated valve, results unchanged.

    Returns
    -------
    dict of ndarray, broadcast shape of ``params``, ``flow`` (and ``circuit``)
        ``max_real_part`` [rad/s], ``min_damping`` [-], ``least_damped_frequency``
        (``|p|`` of the least damped pole [rad/s]) and ``main_open`` (bool).  Where the
        main poppet is seated the metrics are NaN.

    Examples
    --------
    >>> r = evaluate_linear(flow=90 / 60e3)
    >>> bool(r["main_open"]), bool(r["max_real_part"] < 0)
    (True, True)
    """
    check_model(model)
    p = resolve_params(params)
    q = np.asarray(resolve_flow(p, flow), dtype=float)
    if not np.all(np.isfinite(q)) or np.any(q <= 0):
        operating_point(p, flow=q, warn=False)                 # raises the toolkit's OperatingPointError
    if circuit is not None:
        return _evaluate_linear_circuit(p, q, model, circuit)
    shape = _batch_shape(p, q)
    op = static_operating_point(p, flow=q, shape=shape)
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
            sub_p, sub_op = subset(flat_p, op, shape=(n,), index=idx)
        A = state_matrices(sub_p, model=model, op=sub_op).A
        ev = np.linalg.eigvals(A.reshape((-1,) + A.shape[-2:]))
        mag = np.abs(ev)
        zeta = damping_ratio(ev)
        k = np.argmin(zeta, axis=-1)
        out["max_real_part"][idx] = ev.real.max(axis=-1)
        out["min_damping"][idx] = zeta.min(axis=-1)
        out["least_damped_frequency"][idx] = np.take_along_axis(mag, k[:, None], -1)[:, 0]
    return {k: v.reshape(shape) for k, v in out.items()}


def _flat_circuit(circuit, shape, index):
    """The circuit with its array fields broadcast to ``shape``, flattened and taken at ``index``."""
    names = ("line_length", "line_diameter", "source_volume") + (("wall_thickness", "wall_modulus")
                                                                if circuit.is_hose else ())
    vals = {n: np.broadcast_to(np.asarray(getattr(circuit, n), dtype=float), shape).ravel()[index] for n in names}
    return circuit.replace(**vals)


def _evaluate_linear_circuit(p, q, model, circuit):
    """:func:`evaluate_linear` of the valve in its circuit (coupled valve + modal line poles)."""
    shape = np.broadcast_shapes(_batch_shape(p, q), circuit.shape)
    op = static_operating_point(p, flow=np.broadcast_to(q, shape), shape=shape)
    open_ = np.asarray(op.main_open, dtype=bool)
    n = open_.size
    out = {k: np.full(n, np.nan) for k in ("max_real_part", "min_damping", "least_damped_frequency")}
    out["main_open"] = open_.copy()
    if open_.any():
        flat_p = (ParameterBatch({k: np.broadcast_to(a, shape).ravel() for k, a in p.to_dict().items()})
                  if isinstance(p, ParameterBatch) else p)
        idx = np.nonzero(open_)[0]
        sub_p, sub_op = subset(flat_p, op, shape=(n,), index=idx)
        ev = poles(sub_p, model=model, op=sub_op, circuit=_flat_circuit(circuit, shape, idx))
        pad = np.isnan(ev)                                     # designs with fewer line modes than the largest
        zeta = np.where(pad, np.inf, damping_ratio(np.where(pad, -1.0, ev)))
        k = np.argmin(zeta, axis=-1)
        out["max_real_part"][idx] = np.where(pad, -np.inf, ev.real).max(axis=-1)
        out["min_damping"][idx] = zeta.min(axis=-1)
        out["least_damped_frequency"][idx] = np.take_along_axis(np.abs(ev), k[:, None], -1)[:, 0]
    return {k: v.reshape(shape) for k, v in out.items()}


# -- loop margins, vectorised ------------------------------------------------------------------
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


def loop_margins(params=None, *, flow=None, loop: str = "main-original", op=None, omega=None) -> dict:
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
        Default Table 3.
    flow : float or array_like, optional
        Flow [m^3/s]; default the operating flow.
    loop : {"main-original", "main-contrast", "pilot-original", "pilot-contrast"}
    op : OperatingPoint, optional
        Operating points of the designs (else solved at ``flow``).
    omega : array_like, optional
        Search grid [rad/s], default :data:`DEFAULT_OMEGA`.

    Returns
    -------
    dict of ndarray (shape of the batch)
        ``gain_margin`` [dB] (``inf`` without a phase crossing), ``phase_margin`` [deg]
        (``inf`` without a gain crossing), ``phase_crossover`` and ``gain_crossover``
        [rad/s] (NaN where absent).
    """
    index = generated_expressions.LOOP_INDEX
    if loop not in index:
        raise ReliefValveError(f"loop: {loop!r} is not one of {', '.join(index)}")
    p = resolve_params(params)
    if op is None:
        op = operating_point(p, flow=resolve_flow(p, flow), warn=False)
    op.require_main_open("the loop margins")
    w = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    _, n_num, _ = index[loop]
    vals = generated_expressions.evaluate(f"loop:{loop}", p, op)
    shape = np.broadcast(np.asarray(op.p_s), np.asarray(p.d_r2)).shape
    vals = [np.broadcast_to(np.asarray(v, dtype=float), shape).ravel() for v in vals]
    num, den = vals[:n_num], vals[n_num:]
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
    wgc = _sign_bisect(lambda ww: np.log(np.abs(at(ww))), lo, hi)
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
    wpc = _sign_bisect(lambda ww: at(ww).imag, lo, hi)
    gm = np.where(has_pc, -20.0 * np.log10(np.abs(at(wpc))), np.inf)
    wpc = np.where(has_pc, wpc, np.nan)
    return {"gain_margin": gm.reshape(shape), "phase_margin": pm.reshape(shape),
            "phase_crossover": wpc.reshape(shape), "gain_crossover": wgc.reshape(shape)}


# -- the valve's pressure loop ----------------------------------------------------------------
def _flat_modal(p, m):
    shape = m.A.shape[:-2]
    A = m.A.reshape((-1,) + m.A.shape[-2:])
    B = m.B.reshape((-1,) + m.B.shape[-2:])
    va_e = np.broadcast_to(np.asarray(p.V_A / p.E, dtype=float), shape).ravel()
    lam, r = _modal(A, B)
    return shape, lam, r, va_e


def pressure_loop_response(params=None, *, flow=None, model: str = "original", omega=None, op=None):
    """``T(jw) = 1 - jw (V_A/E) G_ps(jw)`` of the full coupled model, vectorised.

    ``G_ps = p_s / Q`` is the response of the full coupled linear model (Eqs. 19-27);
    by Eq. (8) ``T`` is the fraction of a flow disturbance that the valve carries
    away, the complementary sensitivity of its pressure loop.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Flow [m^3/s]; default the operating flow.
    model : {"original", "contrast"}
    omega : array_like, optional
        Frequencies [rad/s], default :data:`DEFAULT_OMEGA`.
    op : OperatingPoint, optional
        Operating points of the designs (else solved at ``flow``).

    Returns
    -------
    ndarray, complex, shape ``batch + (len(omega),)``
        ``T`` [-].
    """
    p = resolve_params(params)
    m = state_matrices(p, flow=resolve_flow(p, flow), model=model, op=op)
    shape, lam, r, va_e = _flat_modal(p, m)
    w = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    T = _T(lam, r, va_e, np.broadcast_to(w, (lam.shape[0], w.size)))
    return T.reshape(shape + (w.size,))


def frequency_metrics(params=None, *, flow=None, model: str = "original", op=None, omega=None,
                      immunity_band=FLOW_IMMUNITY_BAND) -> dict:
    """Rapidity, immunity and loop margins of many designs (main stage open everywhere).

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Flow [m^3/s]; default the operating flow.
    model : {"original", "contrast"}
    op : OperatingPoint, optional
        Operating points of the designs (else solved at ``flow``).
    omega : array_like, optional
        Search grid [rad/s], default :data:`DEFAULT_OMEGA`.
    immunity_band : (float, float)
        Band of ``flow_immunity`` [rad/s], default :data:`FLOW_IMMUNITY_BAND`.

    Returns
    -------
    dict of ndarray (shape of the batch)
        ``bandwidth`` [rad/s] and ``immunity`` [dB] of ``p_s/Q``
        (:func:`reliefvalve_lti.margins.bandwidth`, :func:`~reliefvalve_lti.margins.immunity`);
        ``flow_bandwidth`` [rad/s] (first frequency where ``|T|`` falls to
        ``|T(0)|/sqrt(2)`` with ``T(0) = 1``, half power, refined by bisection) and
        ``flow_immunity`` [dB] (``-20 log10 max |T|`` over ``immunity_band``);
        ``gain_margin_main``, ``gain_margin_pilot`` [dB], ``phase_margin_main``,
        ``phase_margin_pilot`` [deg] of the paper's loops (:func:`loop_margins`).
    """
    from . import margins
    check_model(model)
    p = resolve_params(params)
    if op is None:
        op = operating_point(p, flow=resolve_flow(p, flow), warn=False)
    m = state_matrices(p, model=model, op=op)
    shape, lam, r, va_e = _flat_modal(p, m)
    N = lam.shape[0]
    w = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    W = np.broadcast_to(w, (N, w.size))
    magT = np.abs(_T(lam, r, va_e, W))
    below = magT < HALF_POWER                                  # |T(0)| = 1
    has = below.any(axis=1)
    k = np.argmax(below, axis=1)
    rows = np.arange(N)
    lo = W[rows, np.maximum(k - 1, 0)]
    hi = W[rows, k]
    bw = _sign_bisect(lambda ww: np.abs(_T(lam, r, va_e, ww[:, None])[:, 0]) - HALF_POWER, lo, hi)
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


def evaluate_design(params=None, *, flow=None, model: str = "original") -> dict:
    """All linear metrics (:data:`LINEAR_METRICS`) of many designs; NaN where the main poppet
    is seated.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Flow [m^3/s]; default the operating flow.
    model : {"original", "contrast"}

    Returns
    -------
    dict of ndarray
        Broadcast shape of ``params`` and ``flow``: every metric of :data:`LINEAR_METRICS`
        (units in :data:`METRIC_INFO`) and ``main_open`` (bool).
    """
    p = resolve_params(params)
    q = resolve_flow(p, flow)
    lin = evaluate_linear(p, flow=q, model=model)
    shape = lin["main_open"].shape
    out = dict(lin)
    for k in LINEAR_METRICS:
        out.setdefault(k, np.full(shape, np.nan))
    open_ = lin["main_open"]
    if open_.any():
        op = operating_point(p, flow=q, warn=False)
        idx = np.nonzero(open_.ravel())[0]
        sub_p, sub_op = subset(p, op, shape=shape, index=idx)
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


def simulation_end_time(params=None, *, flow=None, circuit=None):
    """End time of the nonlinear step scenario of each design [s].

    ``t_step + max(SIM_MIN_DURATION, SIM_SETTLE_FACTOR * bound + window)``, the duration
    rounded up to a multiple of :data:`SIM_DURATION_STEP`; ``bound`` is the charging-time
    bound of chamber A at ``flow``.  With a circuit the pump charges the line and the
    source volume too: the bound is scaled by ``V_eq / V_A``, ``V_eq = V_A + V_line E / E_eff
    + V_source`` (the volume of fluid at modulus ``E`` with the compliance of chamber A, line
    and source together; quasi-static, the line's waves aside).  Vectorised.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Final flow of the step [m^3/s]; default the operating flow.
    circuit : Circuit, optional
        The valve's circuit (:class:`reliefvalve_lti.circuit.Circuit`, array fields broadcast
        against ``params`` and ``flow``); None: the isolated valve.

    Returns
    -------
    float or ndarray
        End time [s].

    Examples
    --------
    >>> simulation_end_time(flow=90 / 60e3)
    0.25
    """
    from .simulation import charging_time_bound, WINDOW
    p = resolve_params(params)
    bound = np.asarray(charging_time_bound(p, flow=resolve_flow(p, flow)), dtype=float)
    if circuit is not None:
        V_A = np.asarray(p.V_A, dtype=float)
        V_eq = (V_A + circuit.line_volume * np.asarray(p.E) / circuit.effective_bulk_modulus(p)
                + np.asarray(circuit.source_volume, dtype=float))
        bound = bound * V_eq / V_A
    need = SIM_SETTLE_FACTOR * bound + WINDOW
    dur = np.maximum(SIM_MIN_DURATION, np.ceil(need / SIM_DURATION_STEP - 1e-9) * SIM_DURATION_STEP)
    out = SIM_T_STEP + dur
    return float(out) if np.ndim(out) == 0 else out


def nonlinear_metrics(params=None, *, flow=None, model: str = "original", t_end: float | None = None,
                      circuit=None, **sim_options) -> dict:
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
        Default Table 3.
    flow : float or array_like, optional
        Final flow of the step [m^3/s], broadcast against the batch; default the operating flow.
    model : {"original", "contrast"}
    t_end : float, optional
        End time of every run [s].
    circuit : Circuit, optional
        Simulate each design in its circuit (:class:`reliefvalve_lti.circuit.Circuit`; the flow
        is then the pump's, ``V_A`` the valve's own chamber, see ``simulate_batch``); its array
        fields (e.g. ``line_length``) broadcast against ``params`` and ``flow``, and the default
        end time counts the line's volume (:func:`simulation_end_time`).  None: the isolated valve.
    **sim_options
        Passed to ``simulate_batch`` (``rtol``, ``atol``, ``dt_out``, ``line_order``, ...).

    Returns
    -------
    dict of ndarray, broadcast shape of ``params``, ``flow`` (and ``circuit``)
        ``reach_time``, ``settling_time`` [s], ``ripple`` [Pa], ``oscillation_frequency``
        [rad/s] (NaN unless the oscillation is sustained), ``dominant_frequency`` [rad/s]
        (the spectral peak of the final window, NaN without ripple), ``main_seat_impacts``,
        ``pilot_seat_impacts`` [count] (over the whole run), ``chatter`` [1.0 or 0.0] (a poppet
        hits its seat at least ``CHATTER_IMPACTS`` (3, in ``reliefvalve_lti.simulation.metrics``)
        times in the final window while ``p_s`` oscillates), ``final_p_s`` [Pa] and ``sim_ok`` (1 where the
        run completed; failed runs hold NaN metrics): :data:`NONLINEAR_METRICS`.
    """
    try:
        from .simulation import simulate_batch
    except ImportError:
        raise ReliefValveError("nonlinear metrics need the batch simulator reliefvalve_lti.simulation."
                               "simulate_batch, which is not available in this installation") from None
    check_model(model)
    p = resolve_params(params)
    q = np.asarray(resolve_flow(p, flow), dtype=float)
    shape = _batch_shape(p, q)
    if circuit is not None:
        shape = np.broadcast_shapes(shape, circuit.shape)
        circuit = _flat_circuit(circuit, shape, slice(None))
    qf = np.broadcast_to(q, shape).ravel()
    if isinstance(p, ParameterBatch):
        arrays = {n: np.broadcast_to(a, shape).ravel() for n, a in p.to_dict().items()}
    else:
        arrays = {n: np.full(qf.size, v) for n, v in p.to_dict().items()}
    names = tuple(k for k in NONLINEAR_METRICS if k != "sim_ok")
    out = {k: np.full(qf.size, np.nan) for k in names}
    out["sim_ok"] = np.zeros(qf.size)
    allp = ParameterBatch(arrays)
    tes = (np.broadcast_to(simulation_end_time(allp, flow=qf, circuit=circuit), qf.shape) if t_end is None
           else np.full(qf.size, float(t_end)))
    groups = {}
    for i, key in enumerate(zip(qf.tolist(), np.round(tes, 9).tolist())):
        groups.setdefault(key, []).append(i)
    for (qv, te), idx in groups.items():
        idx = np.asarray(idx)
        sub = ParameterBatch({n: a[idx] for n, a in arrays.items()})
        if circuit is not None:
            sim_options["circuit"] = _flat_circuit(circuit, qf.shape, idx)
        with _SIM_LOCK:
            res = simulate_batch(sub, model=model, scenario="step", flow=float(qv), t_step=SIM_T_STEP, t_end=te,
                                 on_failure="nan", **sim_options)
        for k in names:
            out[k][idx] = res.metrics[k]
        out["sim_ok"][idx] = res.ok
    return {k: v.reshape(shape) for k, v in out.items()}
