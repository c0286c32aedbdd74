"""Full coupled linear models of the original and contrast valves, Eqs. (19)-(27).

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
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import generated_expressions
from .parameters import ValveParameters
from .steady_state import operating_point, OperatingPoint

__all__ = ["MODELS", "STATE_NAMES", "OUTPUT_NAMES", "state_matrices", "state_space", "poles",
           "LinearMatrices", "check_model"]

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


def state_matrices(params=None, flow=None, model: str = "original",
                   op: OperatingPoint | None = None) -> LinearMatrices:
    """Linear state matrices of the full coupled model, vectorised.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like
        Flow ``Q_p - Q_L`` [m^3/s]; default the valve's rated flow.
    model : {"original", "contrast"}
    op : OperatingPoint, optional
        Precomputed operating point (``flow`` is then ignored).

    Returns
    -------
    LinearMatrices
    """
    check_model(model)
    p = ValveParameters() if params is None else params
    if op is None:
        op = operating_point(p, flow)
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


def state_space(params=None, flow=None, model: str = "original", op: OperatingPoint | None = None):
    """The full coupled linear model as a ``control.StateSpace`` with named signals.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float
        Flow [m^3/s], default the valve's rated flow.
    model : {"original", "contrast"}

    Returns
    -------
    control.StateSpace
        Input ``Q`` [m^3/s]; outputs ``p_s p_b p_c y x`` [Pa, m] (contrast without
        ``p_b``); states as :data:`STATE_NAMES`.

    Examples
    --------
    >>> sys = state_space()
    >>> sys.nstates, sys.output_labels[0]
    (7, 'p_s')
    """
    import control
    m = state_matrices(params, flow, model, op)
    if m.A.ndim != 2:
        raise ValueError("state_space() takes one parameter set and one flow; use state_matrices() for batches")
    return control.ss(m.A, m.B, m.C, m.D, inputs=INPUT_NAMES, outputs=OUTPUT_NAMES[model],
                      states=STATE_NAMES[model], name=f"valve-{model}")


def poles(params=None, flow=None, model: str = "original", op: OperatingPoint | None = None) -> np.ndarray:
    """Poles of the full coupled linear model [rad/s], sorted by frequency; batched.

    Returns an array of shape ``(..., n)`` of complex poles.
    """
    m = state_matrices(params, flow, model, op)
    ev = np.linalg.eigvals(m.A)
    order = np.argsort(np.abs(ev) + 1e-9 * ev.imag, axis=-1)
    return np.take_along_axis(ev, order, axis=-1)
