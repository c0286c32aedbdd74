"""The inlet line in the compiled simulator: the modal line model packed as extra states of the
RODAS4 kernel, and :func:`simulate_line`, the same line ended by a fixed orifice.

How the line enters the simulation
----------------------------------
The circuit (:class:`~reliefvalve_lti.circuit.Circuit`) is the pump, an ideal flow source
``q_p`` (the run's flow profile), into the source volume, then the inlet line to the valve's
chamber A.  The line is its modal state-space model (:func:`reliefvalve_lti.line.modal_line`),
inputs ``(q_p, p_2)``, outputs ``(p_1, Q_2)``, appended to the valve's states exactly as the
linear model couples them (:func:`reliefvalve_lti.linear_model.state_space` with ``circuit=``):

* the flow into chamber A (Eq. 8) is ``Q_2 = C_2 x_l + D_21 q_p + D_22 p_s``;
* the line states obey ``x_l' = A x_l + B_1 q_p + B_2 p_s`` (``p_2 = p_s``);
* the line's residual compliance ``C_res`` (the truncated modes) is added to chamber A's
  compliance: ``E / V_A`` becomes ``E / (V_A + E C_res)``;
* the pump-end pressure ``p_1 = C_1 x_l + D_11 q_p + D_12 p_s`` is an output.

The valve stays nonlinear (flows, forces, seats); the line is linear.  Because the coupling is
the linear model's, the Jacobian of the simulator's right-hand side at an equilibrium *is* the
coupled linear model's ``A`` matrix, so the small-signal growth rate of a simulation agrees with
:func:`reliefvalve_lti.linear_model.poles` with ``circuit=`` by construction (tested).  This is
why the line is modal and not solved by the method of characteristics: a characteristics grid
would be a second, different discretisation of the line, whose small-signal behaviour agrees
with the linear analysis only as both converge.

The line's friction (the turbulent correction of :mod:`reliefvalve_lti.line`) is linearised at
one flow, the run's final flow (the flow the valve settles at); the laminar frequency-dependent
friction does not depend on the flow.  The mean pressure drop along the line is therefore the
incremental resistance times the flow: for turbulent flow 1.75 times the Blasius drop
(``Delta p ~ Q^1.75``): at 90 L/min in a 7.5 m x 16 mm line 0.40 MPa (1.7 % of the valve's
pressure) against Blasius' 0.23 MPa, which only ``p_pump`` shows.

Kernel layout: :func:`line_pack` (the arrays of
:func:`reliefvalve_lti.simulation.kernels.integrate_many`), line state scales from the mode's
effect on the port pressures (:func:`port_scales`), so that ``atol`` of a line state means what
it means for a pressure: an error of ``atol * 10 MPa`` in ``p_1`` or ``p_2``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..circuit import Circuit
from ..errors import SimulationError
from ..nonlinear_model import DP_REG
from ..parameters import ValveParameters, resolve_params
from ..steady_state import resolve_flow
from ..units import to_si
from .metrics import WINDOW, step_metrics
from .profile import FlowProfile, check_flow, output_times
from .result import SimulationResult
from .solvers import DEFAULT_RTOL, DEFAULT_ATOL, STATE_SCALE, check_solver_args, warm_up, run_compiled, solver_info

__all__ = ["simulate_line", "circuit_rhs", "LinePack", "line_pack", "line_options", "line_equilibrium", "check_circuit",
           "flat_circuits", "circuit_at", "with_port_compliance", "port_scales",
           "DEFAULT_ORIFICE_VOLUME"]

DEFAULT_ORIFICE_VOLUME = 1e-6
"""Volume of the chamber between the line's end and the orifice of :func:`simulate_line` [m^3] (1 mL)."""


@dataclass
class LinePack:
    """The modal line of each run in the kernel's layout (padded to the largest order with unused entries).

    ``nl`` (m,) line states per run; ``A``, ``B`` (m, nl_max, 2); ``C`` (m, 2, nl_max); ``D`` (m, 2, 2);
    ``scale`` (m, nl_max) state scales; ``C_res`` (m,) residual compliance [m^3/Pa]; ``orders`` (m,)
    modes per run; ``modal`` the :class:`~reliefvalve_lti.line.ModalLine` (flattened batch)."""

    nl: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    scale: np.ndarray
    C_res: np.ndarray
    orders: np.ndarray
    modal: Any

    @property
    def nl_max(self) -> int:
        return int(self.A.shape[1])

    def rows(self, a, b) -> "LinePack":
        """The runs ``a:b`` (same padding)."""
        return LinePack(nl=self.nl[a:b], A=self.A[a:b], B=self.B[a:b], C=self.C[a:b], D=self.D[a:b],
                        scale=self.scale[a:b], C_res=self.C_res[a:b], orders=self.orders[a:b], modal=None)


def flat_circuits(circuit: Circuit, shape) -> Circuit:
    """``circuit`` broadcast to the batch ``shape`` and flattened (a 1-D batch of circuits)."""
    def f(v):
        return None if v is None else np.broadcast_to(np.asarray(v, float), shape).ravel().copy()
    return Circuit(line_length=f(circuit.line_length), line_diameter=f(circuit.line_diameter),
                   source_volume=f(circuit.source_volume), wall_thickness=f(circuit.wall_thickness),
                   wall_modulus=f(circuit.wall_modulus), line_model=circuit.line_model)


def circuit_at(circuit: Circuit, i: int) -> Circuit:
    """Design ``i`` of a flat batch of circuits (one circuit)."""
    def f(v):
        return None if v is None else float(np.ravel(v)[i] if np.ndim(v) else v)
    return Circuit(line_length=f(circuit.line_length), line_diameter=f(circuit.line_diameter),
                   source_volume=f(circuit.source_volume), wall_thickness=f(circuit.wall_thickness),
                   wall_modulus=f(circuit.wall_modulus), line_model=circuit.line_model)


def line_options(line_order=None, line_band=None, line_tol=None) -> dict:
    """The options of :func:`reliefvalve_lti.line.modal_line` given (None: its defaults)."""
    out = {}
    for key, v in (("order", line_order), ("band", line_band), ("tol", line_tol)):
        if v is not None:
            out[key] = v
    return out


def check_circuit(circuit, method="rodas4", single=True):
    """Raise :class:`SimulationError` unless ``circuit`` is a :class:`Circuit` the method can simulate."""
    if not isinstance(circuit, Circuit):
        raise SimulationError(f"circuit: expected a Circuit, got {type(circuit).__name__}")
    if method not in ("rodas4", "LSODA", "Radau", "BDF"):
        raise SimulationError(f"method: {method!r} does not simulate an inlet line; use method='rodas4' "
                              "(or a scipy method) with circuit=")
    if not single and method != "rodas4":
        raise SimulationError(f"method: {method!r} does not simulate batches; simulate_batch runs rodas4")
    if single and circuit.shape != ():
        raise SimulationError(f"circuit: simulate takes one circuit, got a batch of shape {circuit.shape}; "
                              "use simulate_batch")


def line_pack(params, *, circuit: Circuit, flow, line_order=None, line_band=None, line_tol=None,
              port_volume=None) -> LinePack:
    """Modal line models of the runs (``params`` one set or a flat batch; ``circuit`` one or
    broadcast against it), linearised at ``flow`` [m^3/s], packed for the kernel.

    ``port_volume``: the volume of the chamber at the line's end [m^3] (default ``params.V_A``,
    the valve's chamber A), which sets the state scales (:func:`port_scales`)."""
    from ..line import modal_line
    from ..errors import ParameterError
    try:
        ml = modal_line(params, circuit=circuit, flow=flow, **line_options(line_order, line_band, line_tol))
    except ParameterError as exc:
        raise SimulationError(f"circuit: {exc}") from None
    m = int(np.prod(ml.orders.shape)) if ml.orders.shape else 1
    flat = ml.take(np.arange(m))
    nlmax = 2 * flat.order
    V = np.asarray(params.V_A if port_volume is None else port_volume, float)
    C_port = np.broadcast_to(V / np.asarray(params.E, float), ml.orders.shape).reshape(m)
    A = np.zeros((m, nlmax, 2))
    B = np.zeros((m, nlmax, 2))
    C = np.zeros((m, 2, nlmax))
    D = np.zeros((m, 2, 2))
    scale = np.ones((m, nlmax))
    C_res = np.zeros(m)
    orders = np.asarray(flat.orders).reshape(m)
    i = np.arange(nlmax)
    blk = 2 * (i // 2)
    for n in np.unique(orders):
        idx = np.nonzero(orders == n)[0]
        mlg = flat.take(idx).uniform(int(n))
        Ag, Bg, Cg, Dg = mlg.matrices()
        k = 2 * int(n)
        A[idx[:, None], i[None, :k], 0] = Ag[:, i[:k], blk[:k]]
        A[idx[:, None], i[None, :k], 1] = Ag[:, i[:k], blk[:k] + 1]
        B[idx, :k, :] = Bg
        C[idx, :, :k] = Cg
        D[idx] = Dg
        C_res[idx] = mlg.residual_compliance
        scale[idx, :k] = port_scales(mlg, C_port[idx] + mlg.residual_compliance)
    return LinePack(nl=2 * orders.astype(np.int64), A=A, B=B, C=C, D=D, scale=scale, C_res=C_res,
                    orders=orders, modal=flat)


def port_scales(ml, C_end) -> np.ndarray:
    """Scales of the modal states: what makes an error of one state scale ``STATE_SCALE["p"]``
    (10 MPa) in one of the port pressures, shape ``(..., 2 order)`` [Pa s].

    Mode ``k`` (:meth:`reliefvalve_lti.line.ModalLine.matrices`: ``z' = lambda_k z + B_k q_p + p_2``)
    contributes ``2 Re(g B_k z)`` to the pump-end pressure ``p_1`` and ``2 Re(g z)`` to the flow
    ``Q_2`` into the end chamber, whose compliance ``C_end`` [m^3/Pa] (``V_A / E + C_res``) turns
    it into ``|2 g z| / (C_end |lambda_k|)`` of ``p_2`` at the mode's frequency.  The scale of both
    states of the mode is ``10 MPa / max(|2 g B_k|, |2 g| / (C_end |lambda_k|))``, so that ``atol``
    of a line state means what it means for a pressure: the port pressure error it causes.
    (An earlier choice, ``10 MPa / |lambda_k|``, the mode's response to a 10 MPa ``p_2``, weighted
    the highest modes of a 37-mode 7.5 m line 57 times more than their effect on ``p_1``: the
    error control resolved them far beyond their contribution to either port.)"""
    g = 1.0 / (ml.B_mode * ml.dD1)
    C_end = np.asarray(C_end, float)[..., None]
    w = np.maximum(np.abs(2.0 * g * ml.B_mode), np.abs(2.0 * g) / (C_end * np.abs(ml.poles)))
    return np.repeat(STATE_SCALE["p"] / w, 2, axis=-1)


def line_equilibrium(pack: LinePack, q, p2) -> np.ndarray:
    """Line states at steady state for the pump flow ``q`` [m^3/s] and end pressure ``p2`` [Pa]
    (per run, broadcast): ``x_l = -A^-1 (B_1 q + B_2 p_2)`` block by block, shape (m, nl_max)."""
    m = pack.A.shape[0]
    q = np.broadcast_to(np.asarray(q, float), (m,))
    p2 = np.broadcast_to(np.asarray(p2, float), (m,))
    rhs = -(pack.B[:, :, 0] * q[:, None] + pack.B[:, :, 1] * p2[:, None])
    x = np.zeros((m, pack.nl_max))
    a, b = pack.A[:, 0::2, 0], pack.A[:, 0::2, 1]
    c, d = pack.A[:, 1::2, 0], pack.A[:, 1::2, 1]
    det = a * d - b * c
    ok = det != 0
    det = np.where(ok, det, 1.0)
    r0, r1 = rhs[:, 0::2], rhs[:, 1::2]
    x[:, 0::2] = np.where(ok, (d * r0 - b * r1) / det, 0.0)
    x[:, 1::2] = np.where(ok, (-c * r0 + a * r1) / det, 0.0)
    return x


def with_port_compliance(C, params, C_res):
    """Kernel constants with the line's residual compliance lumped into chamber A:
    ``E / V_A -> E / (V_A + E C_res)`` (as :mod:`reliefvalve_lti.linear_model`)."""
    from . import kernels as K
    C = np.array(C, dtype=float)
    E = np.asarray(params.E, float)
    V_A = np.asarray(params.V_A, float)
    C[..., K.I_EVA] = 1.0 / (V_A / E + np.asarray(C_res, float))
    return C


# -------------------------------------------------------------------------------------------
# the line ended by a fixed orifice
# -------------------------------------------------------------------------------------------
def _with_knot(profile: FlowProfile, t_k: float) -> FlowProfile:
    tk = list(map(float, profile.times))
    qk = list(map(float, profile.flows))
    if tk[0] < t_k < tk[-1] and t_k not in tk:
        j = int(np.searchsorted(tk, t_k))
        tk.insert(j, t_k)
        qk.insert(j, float(profile(t_k)))
    return FlowProfile(tuple(tk), tuple(qk))


def simulate_line(params=None, *, circuit: Circuit, orifice, profile: FlowProfile | None = None,
                  close_at: float | None = None, t_end: float = 0.1, volume: float = DEFAULT_ORIFICE_VOLUME,
                  line_flow: float | None = None, line_order: int | None = None, line_band: float | None = None,
                  line_tol: float | None = None, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                  dt_out: float = 1e-5, window: float = WINDOW, max_steps: int = 2_000_000,
                  h_max: float = 1e-2) -> SimulationResult:
    """The inlet line (modal model, as in the valve's simulation) ended by a fixed sharp-edged orifice.

    The validation case of the line in the simulator: pump (ideal flow source, the profile) ->
    source volume -> line -> a chamber -> an orifice to tank, which can be shut instantaneously
    (water hammer, Joukowsky).  The chamber's compliance is the line's residual compliance
    ``C_res`` (lumped at the port, as for the valve) plus ``volume / E``; its pressure ``p_2``
    obeys ``(C_res + volume/E) dp_2/dt = Q_2 - C_d A_o sqrt(2 p_2 / rho)`` with
    ``A_o = pi orifice^2 / 4`` and the discharge coefficient ``C_d`` = ``params.C_r1`` (the
    sharp-edged orifice R1 of the valve, 0.61 at Table 3).  The kernel's model code 2.

    Parameters
    ----------
    params : ValveParameters, optional
        The fluid (``E``, ``rho``, ``mu``) and the discharge coefficient ``C_r1``; default Table 3.
    circuit : Circuit
        The line (one circuit).
    orifice : float or str
        Orifice diameter [m] (or a string with units, ``"4 mm"``).
    profile : FlowProfile, optional
        Pump flow ``q_p(t)`` [m^3/s]; default the valve's rated flow held constant over ``t_end``.
    close_at : float, optional
        Time at which the orifice shuts instantaneously [s] (a knot of the profile); None: never.
    t_end : float
        End of the default profile [s]; default 0.1 s (ignored with ``profile``).
    volume : float
        Chamber volume between the line's end and the orifice [m^3]; default 1 mL.
    line_flow : float, optional
        Flow at which the line's turbulent friction is linearised [m^3/s]; default the
        profile's final flow (as in :func:`~reliefvalve_lti.simulation.simulate`).
    line_order, line_band, line_tol : int, float, float, optional
        ``order``, ``band`` [rad/s], ``tol`` [-] of :func:`reliefvalve_lti.line.modal_line`.
    rtol, atol : float
        Tolerances [-] (``atol`` relative to the state scales).
    dt_out : float
        Output sampling interval [s].
    window : float
        Metrics window [s] (at most half the run).
    max_steps : int
        Limit on attempted steps [-].
    h_max : float
        Largest step [s].

    Returns
    -------
    SimulationResult
        ``model="orifice"``; ``p_s`` = ``p_inlet`` is the pressure at the line's end (the
        chamber) [Pa], ``p_pump`` the pump-end pressure ``p_1`` [Pa]; ``final_state`` holds
        ``[p_2, line states]``.  The run starts at steady state for the profile's initial flow
        (rest for zero flow).  Metrics are those of ``p_s`` from ``close_at`` (or the first flow
        change).

    Raises
    ------
    SimulationError
        For an invalid orifice, volume or circuit, or when the solver fails.

    Examples
    --------
    >>> from reliefvalve_lti.circuit import Circuit
    >>> r = simulate_line(circuit=Circuit(line_length=5.0), orifice=4e-3, t_end=0.05)
    >>> round(float(r.p_inlet[-1]) / 1e6, 2)       # (Q / (C_d A_o sqrt(2/rho)))^2 at 90 L/min [MPa]
    15.95
    """
    p = resolve_params(params)
    if not isinstance(p, ValveParameters):
        raise SimulationError("params: simulate_line takes one parameter set")
    check_circuit(circuit)
    try:
        d_o = float(to_si("orifice", orifice, "m")) if isinstance(orifice, str) else float(orifice)
    except (TypeError, ValueError):
        raise SimulationError(f"orifice: {orifice!r} is not a diameter in m") from None
    if not (math.isfinite(d_o) and d_o > 0):
        raise SimulationError(f"orifice: diameter {orifice!r} must be a positive length in m")
    if not (isinstance(volume, (int, float)) and math.isfinite(volume) and volume > 0):
        raise SimulationError(f"volume: {volume!r} must be a positive volume in m^3")
    check_solver_args("rodas4", rtol, atol, dt_out)
    if profile is None:
        q = resolve_flow(p, None)
        if not (math.isfinite(t_end) and t_end > 0):
            raise SimulationError(f"t_end: {t_end!r} must be a positive time in s")
        profile = FlowProfile((0.0, float(t_end)), (q, q))
    if not isinstance(profile, FlowProfile):
        raise SimulationError(f"profile: expected a FlowProfile, got {type(profile).__name__}")
    t_close = math.inf
    if close_at is not None:
        t_close = float(close_at)
        if not math.isfinite(t_close):
            raise SimulationError(f"close_at: {close_at!r} must be a finite time in s")
        profile = _with_knot(profile, t_close)
    t_out = output_times(profile, dt_out)
    q_line = float(profile.flows[-1]) if line_flow is None else float(line_flow)
    check_flow(q_line, "line_flow", allow_zero=True)
    pack = line_pack(p, circuit=circuit, flow=q_line, line_order=line_order, line_band=line_band,
                     line_tol=line_tol, port_volume=volume)
    from . import kernels as K
    co = p.C_r1 * math.pi * d_o ** 2 / 4.0 * math.sqrt(2.0 / p.rho)
    c = np.zeros(K.NC)
    c[K.O_EV] = 1.0 / (float(pack.C_res[0]) + volume / p.E)
    c[K.O_CO] = co
    c[K.O_TCLOSE] = t_close
    c[K.I_REG] = DP_REG
    q0 = float(profile.flows[0])
    closed0 = float(profile.times[0]) >= t_close
    p20 = 0.0 if (q0 == 0.0 or closed0) else (q0 / co) ** 2
    nl = int(pack.nl[0])
    z0 = np.zeros(1 + nl)
    z0[0] = p20
    if q0 > 0 and not closed0:
        z0[1:] = line_equilibrium(pack, q0, p20)[0, :nl]
    warm_up("rodas4")
    start = time.perf_counter()
    OUT, STATS, ZF = run_compiled(c[None, :], "orifice", z0[None, :], np.zeros((1, 2), dtype=np.int64), profile,
                                  t_out, rtol, atol, 1, max_steps, h_max, 1e-9, line=pack, pump_pressure=True)
    wall = time.perf_counter() - start
    stats = STATS[0]
    if stats[K.S_STATUS] != 0:
        raise SimulationError(f"simulate_line failed at t = {stats[K.S_TLAST]:.6g} s for "
                              f"{circuit.describe()}, orifice {d_o:g} m: "
                              f"{K.STATUS_TEXT.get(int(stats[K.S_STATUS]), 'solver failure')} after "
                              f"{int(stats[K.S_STEPS])} steps")
    if close_at is not None:
        t_metrics = t_close
    else:
        qk, tk = np.asarray(profile.flows), np.asarray(profile.times)
        ch = np.nonzero(qk != qk[0])[0]
        t_metrics = float(tk[ch[0] - 1]) if len(ch) else float(tk[0])
    span = float(t_out[-1] - t_out[0])
    metrics = step_metrics(t_out, OUT[0, :, 0], t_step=t_metrics, window=min(window, 0.5 * span))
    metrics["min_pressure"] = float(stats[K.S_PMIN])
    solver = solver_info("rodas4", rtol, atol, None, stats, wall)
    solver.update(line_order=int(pack.orders[0]), line_states=nl)
    return SimulationResult(t=t_out, states=OUT[0, :, :1], model="orifice", scenario="line", t_step=t_metrics,
                            metrics=metrics, solver=solver, params=p, profile=profile,
                            pump_pressure=OUT[0, :, 1], circuit=circuit, final_state=ZF[0, :1 + nl].copy(),
                            final_seated=None,
                            line={"order": int(pack.orders[0]), "states": nl, "closed": bool(stats[K.S_SEATY]),
                                  "residual_compliance": float(pack.C_res[0]), "flow": q_line,
                                  "orifice_diameter": d_o, "close_at": close_at, "volume": float(volume)})



def circuit_rhs(params=None, *, z, flow=None, model: str = "original", circuit: Circuit, line_flow=None,
                seated=(False, False), line_order=None, line_band=None, line_tol=None, pack: LinePack | None = None):
    """The compiled right-hand side of valve and line (the kernel's) and its analytic Jacobian.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    z : array_like
        Full state [SI]: the valve's states, then the line's modal states.
    flow : float, optional
        Pump flow ``q_p`` [m^3/s]; default the valve's rated flow.
    model : {"original", "contrast"}
    circuit : Circuit
    line_flow : float, optional
        Flow at which the line is linearised [m^3/s]; default ``flow``.
    seated : (bool, bool)
        Seat modes of (main, pilot).
    line_order, line_band, line_tol : int, float, float, optional
        Options of :func:`reliefvalve_lti.line.modal_line` [-, rad/s, -].
    pack : LinePack, optional
        The packed line (:func:`line_pack`) if already built (the line options are then ignored).

    Returns
    -------
    f : ndarray (n,)
        ``dz/dt`` [SI].
    J : ndarray (n, n)
        ``df/dz``, assembled densely from the kernel's structured parts.
    """
    from . import kernels as K
    from ..linear_model import check_model, STATE_NAMES
    from .solvers import MODEL_CODES, kernel_constants
    check_model(model)
    p = resolve_params(params)
    q = float(resolve_flow(p, flow))
    if pack is None:
        pack = line_pack(p, circuit=circuit, flow=q if line_flow is None else line_flow, line_order=line_order,
                         line_band=line_band, line_tol=line_tol)
    nv = len(STATE_NAMES[model])
    nl = int(pack.nl[0])
    n = nv + nl
    z = np.asarray(z, float)
    if z.shape != (n,):
        raise SimulationError(f"z: expected {n} values ({nv} valve and {nl} line states)")
    c = with_port_compliance(kernel_constants(p), p, pack.C_res[0])
    sc = np.ones(n)
    f = np.zeros(n)
    Ju = np.zeros((nv, nv))
    jr, jb, jl, b1, c2 = np.zeros(nl), np.zeros(nl), np.zeros((nl, 2)), np.zeros(nl), np.zeros(nl)
    K._line_scaled(c, sc, nv, nl, np.ascontiguousarray(pack.A[0]), np.ascontiguousarray(pack.B[0]),
                   np.ascontiguousarray(pack.C[0]), jl, jb, jr, b1, c2)
    K._fu(c, MODEL_CODES[model], z.copy(), sc, q, bool(seated[0]), bool(seated[1]), f, Ju, np.zeros(n), np.zeros(n),
          np.zeros((nv, nv)), True, n, nl, np.ascontiguousarray(pack.D[0]), jl, jb, b1, c2)
    J = np.zeros((n, n))
    J[:nv, :nv] = Ju
    J[0, nv:] = jr
    J[nv:, 0] = jb
    for i in range(nl):
        b0 = nv + 2 * (i // 2)
        J[nv + i, b0:b0 + 2] = jl[i]
    return f, J
