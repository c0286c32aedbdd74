"""Full coupled linear models of the original and contrast valves, Eqs. (19)-(27), alone or in a circuit.

Original valve (with R2), states ``p_s, p_b, p_c, y, dy/dt, x, dx/dt``; contrast
valve (no R2), chambers B and C merged into one of volume ``V_B + V_C`` (a toolkit
assumption: without R2 the main spring chamber opens straight into the pilot
chamber), states ``p_s, p_c, y, dy/dt, x, dx/dt``.  Input ``Q = Q_p - Q_L``
[m^3/s]; outputs ``p_s, p_b, p_c, y, x`` (contrast: ``p_s, p_c, y, x``) [Pa, m].
All signals are deviations from the operating point.

The matrices come from :func:`reliefvalve_lti.symbolic.state_matrices` through the
one lambdify place (written out as :mod:`reliefvalve_lti.generated_expressions`, so no
sympy at run time), vectorised over batches; the independent route is the numeric
Jacobian of the nonlinear model, :func:`reliefvalve_lti.nonlinear_model.jacobian`.

With ``circuit=`` (:class:`reliefvalve_lti.circuit.Circuit`) the valve is fed through an inlet
line: ``V_A`` is then the valve's own inlet chamber, the pump (flow ``q_p``) feeds the line's
upstream end through the source volume, and the line's modal model
(:func:`reliefvalve_lti.line.modal_line`) is connected to chamber A.  ``circuit=None`` is the
isolated valve, with results unchanged.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import generated_expressions
from .circuit import Circuit
from .errors import ParameterError
from .parameters import ValveParameters, resolve_params
from .steady_state import operating_point, OperatingPoint, resolve_flow

__all__ = ["MODELS", "STATE_NAMES", "OUTPUT_NAMES", "state_matrices", "state_space", "poles",
           "LinearMatrices", "check_model", "clear_line_cache"]

MODELS = ("original", "contrast")
"""The two valves: ``"original"`` (with the dynamic pressure feedback orifice R2, Fig. 5) and
``"contrast"`` (without it, chambers B and C merged, Fig. 6)."""
STATE_NAMES = {
    "original": ["p_s", "p_b", "p_c", "y", "dy/dt", "x", "dx/dt"],
    "contrast": ["p_s", "p_c", "y", "dy/dt", "x", "dx/dt"],
}
OUTPUT_NAMES = {"original": ["p_s", "p_b", "p_c", "y", "x"], "contrast": ["p_s", "p_c", "y", "x"]}
INPUT_NAMES = ["Q"]


def check_model(model: str) -> str:
    """Validate a model name (``"original"`` or ``"contrast"``)."""
    from .errors import ReliefValveError
    if model not in MODELS:
        raise ReliefValveError(f"model: {model!r} is not one of 'original', 'contrast'")
    return model


@functools.lru_cache(maxsize=None)
def _flat_A(model):
    from . import symbolic  # sympy: only for callers that want the expressions (bench/)
    A, B, C, D = symbolic.state_matrices(model)
    n = A.shape[0]
    entries = [(i, j) for i in range(n) for j in range(n) if A[i, j] != 0]
    Bentries = [(i, 0) for i in range(n) if B[i, 0] != 0]
    exprs = tuple(A[i, j] for i, j in entries) + tuple(B[i, 0] for i, _ in Bentries)
    return n, entries, Bentries, exprs, np.array(C.tolist(), dtype=float)


@dataclass(frozen=True)
class LinearMatrices:
    """State matrices over a batch: ``A`` of shape ``(..., n, n)``, ``B`` ``(..., n, 1)``,
    ``C`` ``(n_out, n)``, ``D`` ``(n_out, 1)``; SI units (states in Pa, m, m/s)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    model: str
    op: OperatingPoint


def state_matrices(params=None, *, flow=None, model: str = "original",
                   op: OperatingPoint | None = None) -> LinearMatrices:
    """Linear state matrices of the full coupled model, vectorised.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Flow ``Q_p - Q_L`` [m^3/s]; default the valve's rated flow.
    model : {"original", "contrast"}
    op : OperatingPoint, optional
        Precomputed operating point (``flow`` is then ignored).

    Returns
    -------
    LinearMatrices
    """
    check_model(model)
    p = resolve_params(params)
    if op is None:
        op = operating_point(p, flow=resolve_flow(p, flow))
    op.require_main_open("the linear model")
    n, entries, Bentries, C = generated_expressions.STATE_MATRIX_LAYOUT[model]
    C = np.array(C, dtype=float)
    vals = generated_expressions.evaluate(f"state_matrix:{model}", p, op)
    shape = np.broadcast(np.asarray(op.p_s), np.asarray(p.d_r2)).shape
    A = np.zeros(shape + (n, n))
    B = np.zeros(shape + (n, 1))
    for (i, j), v in zip(entries, vals[:len(entries)]):
        A[..., i, j] = v
    for (i, _), v in zip(Bentries, vals[len(entries):]):
        B[..., i, 0] = v
    D = np.zeros((C.shape[0], 1))
    return LinearMatrices(A=A, B=B, C=C, D=D, model=model, op=op)


def _valve_with_port_compliance(m: LinearMatrices, p, C_res):
    """Valve matrices with the extra compliance ``C_res`` [m^3/Pa] at chamber A (row ``p_s`` scaled).

    The ``p_s`` row of Eq. (19) is ``(V_A/E) dp_s/dt = Q - ...``: adding a compliance scales the
    whole row (and ``B``) by ``(V_A/E) / (V_A/E + C_res)``."""
    cap = np.asarray(p.V_A) / np.asarray(p.E)
    f = cap / (cap + np.asarray(C_res))
    A = np.array(m.A * np.ones(np.shape(f) + (1, 1)))
    B = np.array(m.B * np.ones(np.shape(f) + (1, 1)))
    A[..., 0, :] *= np.asarray(f)[..., None]
    B[..., 0, :] *= np.asarray(f)[..., None]
    return A, B


def _coupled(Av, Bv, Cv, Al, Bl, Cl, Dl):
    """Valve (input Q, state 0 = p_s) and modal line (inputs q_p, p_2; outputs p_1, Q_2) coupled by
    ``Q = Q_2``, ``p_2 = p_s``; input ``q_p``; outputs the valve's, ``p_1`` and ``Q_2``.  Batched."""
    nv, nl = Av.shape[-1], Al.shape[-1]
    batch = np.broadcast_shapes(Av.shape[:-2], Al.shape[:-2])
    n = nv + nl
    A = np.zeros(batch + (n, n))
    A[..., :nv, :nv] = Av
    A[..., :nv, 0] += Bv[..., :, 0] * Dl[..., None, 1, 1]
    A[..., :nv, nv:] = Bv[..., :, 0:1] * Cl[..., None, 1, :]
    A[..., nv:, 0] = Bl[..., :, 1]
    A[..., nv:, nv:] = Al
    B = np.zeros(batch + (n, 1))
    B[..., :nv, 0] = Bv[..., :, 0] * Dl[..., None, 1, 0]
    B[..., nv:, 0] = Bl[..., :, 0]
    no = Cv.shape[0]
    C = np.zeros(batch + (no + 2, n))
    C[..., :no, :nv] = Cv
    C[..., no, 0] = Dl[..., 0, 1]
    C[..., no, nv:] = Cl[..., 0, :]
    C[..., no + 1, 0] = Dl[..., 1, 1]
    C[..., no + 1, nv:] = Cl[..., 1, :]
    D = np.zeros(batch + (no + 2, 1))
    D[..., no, 0] = Dl[..., 0, 0]
    D[..., no + 1, 0] = Dl[..., 1, 0]
    return A, B, C, D


def state_space(params=None, *, flow=None, model: str = "original", op: OperatingPoint | None = None,
                circuit=None, **line_options):
    """The full coupled linear model as a ``control.StateSpace`` with named signals.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow [m^3/s]; default the valve's rated flow.
    model : {"original", "contrast"}
    op : OperatingPoint, optional
        Precomputed operating point.
    circuit : Circuit, optional
        Pump, source volume and inlet line (:mod:`reliefvalve_lti.circuit`); None (default) for
        the isolated valve of the paper.  With a circuit, ``params.V_A`` is the valve's own inlet
        chamber and the model is the valve and the modal line model
        (:func:`reliefvalve_lti.line.modal_line`) connected with ``control.interconnect``:
        ``valve.Q = line.Q_2``, ``line.p_2 = valve.p_s``.  The line's residual compliance is
        lumped into chamber A.
    **line_options
        ``order``, ``band``, ``tol`` of :func:`reliefvalve_lti.line.modal_line`.

    Returns
    -------
    control.StateSpace
        Isolated valve: input ``Q`` [m^3/s]; outputs ``p_s p_b p_c y x`` [Pa, m] (contrast
        without ``p_b``); states as :data:`STATE_NAMES`.  With a circuit: input ``q_p`` (pump
        flow) [m^3/s]; outputs the valve's, ``p_1`` (pump pressure) [Pa] and ``Q_2`` (flow
        into the valve port) [m^3/s]; states ``valve_<state>`` and ``line_mode<k>_re/_im``.

    Examples
    --------
    >>> sys = state_space()
    >>> sys.nstates, sys.output_labels[0]
    (7, 'p_s')
    >>> from reliefvalve_lti.circuit import Circuit
    >>> cs = state_space(circuit=Circuit(line_length=2.0))
    >>> cs.input_labels, cs.state_labels[0], cs.nstates
    (['q_p'], 'valve_p_s', 27)
    """
    import control
    p = resolve_params(params)
    m = state_matrices(p, flow=flow, model=model, op=op)
    if m.A.ndim != 2:
        raise ParameterError("state_space() takes one parameter set and one flow; use state_matrices() for batches")
    if circuit is None:
        return control.ss(m.A, m.B, m.C, m.D, inputs=INPUT_NAMES, outputs=OUTPUT_NAMES[model],
                          states=STATE_NAMES[model], name=f"valve-{model}")
    from .line import modal_line
    _check_circuit(circuit)
    if circuit.shape != ():
        raise ParameterError("state_space() takes one circuit; use poles() for batches")
    ml = modal_line(p, circuit=circuit, flow=m.op.flow, **line_options)
    Av, Bv = _valve_with_port_compliance(m, p, ml.residual_compliance)
    valve = control.ss(Av, Bv, m.C, m.D, inputs=INPUT_NAMES, outputs=OUTPUT_NAMES[model],
                       states=STATE_NAMES[model], name="valve")
    line = ml.uniform().state_space()
    outputs = OUTPUT_NAMES[model]
    sys = control.interconnect(
        [valve, line], connections=[["valve.Q", "line.Q_2"], ["line.p_2", "valve.p_s"]],
        inplist=["line.q_p"], inputs=["q_p"],
        outlist=[f"valve.{o}" for o in outputs] + ["line.p_1", "line.Q_2"],
        outputs=list(outputs) + ["p_1", "Q_2"], name=f"valve-{model}-in-circuit")
    return sys


def _sorted(ev):
    order = np.argsort(np.abs(ev) + 1e-9 * ev.imag, axis=-1)
    return np.take_along_axis(ev, order, axis=-1)


def poles(params=None, *, flow=None, model: str = "original", op: OperatingPoint | None = None,
          circuit=None, **line_options) -> np.ndarray:
    """Poles of the full coupled linear model [rad/s], sorted by frequency; batched.

    Returns an array of shape ``(..., n)`` of complex poles.  With a ``circuit`` (see
    :func:`state_space`; its array fields broadcast against the parameter batch) each design
    carries its own line order; designs with fewer states than the batch's largest are padded
    with NaN (sorted last).
    """
    p = resolve_params(params)
    m = state_matrices(p, flow=flow, model=model, op=op)
    if circuit is None:
        return _sorted(np.linalg.eigvals(m.A))
    _check_circuit(circuit)
    return _circuit_poles(p, m, circuit, line_options)


def _check_circuit(circuit):
    """A ``circuit`` argument is a :class:`~reliefvalve_lti.circuit.Circuit` (or None): else a
    ParameterError saying how to make one."""
    if not isinstance(circuit, Circuit):
        raise ParameterError(f"circuit: expected a Circuit, got {type(circuit).__name__} {circuit!r:.40}; "
                             "make one with Circuit(line_length=..., line_diameter=...)")


class _ModalLineCache:
    """The modal line models of the last few distinct sets of lines (thread-safe).

    The chunks of a design study over the valve in its circuit often hold the same lines (a map
    line length x d_r2 whose chunks are rows of d_r2 holds every length in every chunk): the line's
    modal model depends on the fluid, the flow and the circuit only, so it is computed once per
    distinct set of lines and reused.  A set being computed by one thread is waited for by the
    others.  The cached models are not modified by their users (:meth:`ModalLine.take` and
    :meth:`ModalLine.uniform` build new ones), so results are those of a fresh computation."""

    def __init__(self, size: int = 8):
        import threading
        from collections import OrderedDict
        self.size = size
        self._lock = threading.Lock()
        self._data = OrderedDict()
        self._busy = {}

    def get(self, key, build):
        import threading
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key]
            event = self._busy.get(key)
            owner = event is None
            if owner:
                event = self._busy[key] = threading.Event()
        if not owner:
            event.wait()
            with self._lock:
                if key in self._data:
                    return self._data[key]
            return build()                                    # the owner failed: compute (and raise) here
        try:
            value = build()
            with self._lock:
                self._data[key] = value
                while len(self._data) > self.size:
                    self._data.popitem(last=False)
            return value
        finally:
            with self._lock:
                self._busy.pop(key, None)
            event.set()

    def clear(self):
        with self._lock:
            self._data.clear()


_LINE_CACHE = _ModalLineCache()


def clear_line_cache() -> None:
    """Forget the cached modal line models of :func:`poles` with ``circuit=`` (for timing a cold run)."""
    _LINE_CACHE.clear()


def _circuit_poles(p, m: LinearMatrices, circuit, line_options):
    from .line import modal_line
    from .parameters import ParameterBatch
    valve_shape = m.A.shape[:-2]
    shape = np.broadcast_shapes(valve_shape, circuit.shape)
    # the line depends on the fluid (E, rho, mu), the flow and the circuit only: one model per distinct line
    cols = [p.E, p.rho, p.mu, m.op.flow, circuit.line_length, circuit.line_diameter, circuit.source_volume,
            circuit.wall_thickness if circuit.is_hose else 0.0, circuit.wall_modulus if circuit.is_hose else 0.0]
    keys = np.stack([np.broadcast_to(np.asarray(a, float), shape).ravel() for a in cols], -1)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    u = uniq.T
    sub = Circuit(line_length=u[4], line_diameter=u[5], source_volume=u[6],
                  wall_thickness=u[7] if circuit.is_hose else None, wall_modulus=u[8] if circuit.is_hose else None,
                  line_model=circuit.line_model)
    key = (uniq.tobytes(), uniq.shape, circuit.line_model, circuit.is_hose, tuple(sorted(line_options.items())))
    ml = _LINE_CACHE.get(key, lambda: modal_line(ParameterBatch.from_base(ValveParameters(), E=u[0], rho=u[1],
                                                                          mu=u[2]),
                                                 circuit=sub, flow=u[3], **line_options))
    nv = m.A.shape[-1]
    A_all = np.broadcast_to(m.A, shape + (nv, nv)).reshape(-1, nv, nv)
    B_all = np.broadcast_to(m.B, shape + (nv, 1)).reshape(-1, nv, 1)
    cap = np.broadcast_to(np.asarray(p.V_A, float) / np.asarray(p.E, float), shape).ravel()
    orders = ml.orders[inverse]
    out = np.full((A_all.shape[0], nv + 2 * ml.order), np.nan + 1j * np.nan)
    for n in np.unique(orders):
        idx = np.nonzero(orders == n)[0]
        line_idx = inverse[idx]
        mlg = ml.take(line_idx).uniform(int(n))
        Al, Bl, Cl, Dl = mlg.matrices()
        f = cap[idx] / (cap[idx] + mlg.residual_compliance)
        Av = A_all[idx].copy()
        Bv = B_all[idx].copy()
        Av[:, 0, :] *= f[:, None]
        Bv[:, 0, :] *= f[:, None]
        A, _, _, _ = _coupled(Av, Bv, m.C, Al, Bl, Cl, Dl)
        out[idx, :nv + 2 * n] = _eigvals_single_thread(A)
    return _sorted(out).reshape(shape + (out.shape[-1],))


def _eigvals_single_thread(A):
    """Stacked ``eigvals`` with one BLAS thread: for the ~100-state coupled models a threaded
    OpenBLAS is many times slower (measured 8 ms single-threaded against 170 ms with 2 threads for
    a 107 x 107 matrix on the 2-core development machine)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                                     # optional: without it, BLAS decides
        return np.linalg.eigvals(A)
    with threadpool_limits(1, user_api="blas"):
        return np.linalg.eigvals(A)
