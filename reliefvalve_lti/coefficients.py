"""Numeric linearised coefficients (Tables 1 and 2) at an operating point.

Values come from the symbolic expressions of :mod:`reliefvalve_lti.symbolic`
through its single lambdify place, written out once as
:mod:`reliefvalve_lti.generated_expressions` (no sympy at run time), vectorised over
parameter batches and flows.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from . import generated_expressions
from .parameters import resolve_params
from .steady_state import operating_point, OperatingPoint, resolve_flow

__all__ = ["coefficients", "Coefficients", "COEFFICIENT_UNITS"]

COEFFICIENT_UNITS = {
    "K_A": "m^3/(s Pa)", "K_B": "m^2/s", "K_C": "m^3/(s Pa)", "K_D": "m", "K_E": "m^3/(s Pa)",
    "K_F": "m^2/s", "K_G": "m", "G_r": "m^3/(s Pa)", "f_1": "N s/m", "f_2": "N s/m",
}



class Coefficients(Mapping):
    """Linearised coefficients at an operating point: a read-only mapping name -> value (SI).

    Keys: ``K_A ... K_G, G_r`` (Table 1), ``f_1, f_2`` (Eqs. 10, 16), and the
    reconstructed Table 2: ``K_m1 K_m2 K_h1 omega_1 ... omega_10 omega_4c zeta_1 zeta_2
    omega_a omega_c omega_h1`` [rad/s, except ``omega_9`` in Pa/m^3].
    ``.op`` is the operating point used.
    """

    def __init__(self, values: dict, op: OperatingPoint):
        self._values = values
        self.op = op

    def __getitem__(self, k):
        return self._values[k]

    def __iter__(self):
        return iter(self._values)

    def __len__(self):
        return len(self._values)

    def __getattr__(self, k):
        try:
            return self.__dict__["_values"][k]
        except KeyError:
            raise AttributeError(k) from None

    def unit(self, name: str) -> str:
        """SI unit of a coefficient."""
        if name in COEFFICIENT_UNITS:
            return COEFFICIENT_UNITS[name]
        return generated_expressions.TABLE2_UNITS[name]

    def to_dict(self) -> dict:
        return {k: (float(v) if np.ndim(v) == 0 else np.asarray(v).tolist()) for k, v in self._values.items()}

    def to_csv(self, path=None) -> str:
        """``name, value, unit`` rows (one value column per design over a batch); SI."""
        from .export import write_csv
        vals = np.array([np.ravel(v) for v in self._values.values()])
        cols = {"name": list(self._values), "unit": [self.unit(k) for k in self._values]}
        for j in range(vals.shape[1]):
            cols["value" if vals.shape[1] == 1 else f"value_{j}"] = vals[:, j]
        return write_csv(path, cols)

    def __repr__(self):
        return "Coefficients(" + ", ".join(f"{k}={float(np.ravel(v)[0]):.4g}" for k, v in self._values.items()) + ")"


def coefficients(params=None, *, flow=None, op: OperatingPoint | None = None) -> Coefficients:
    """Linearised coefficients K_A..K_G, G_r, f_1, f_2 and Table 2 at an operating point.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Flow [m^3/s]; default the valve's rated flow.  Ignored when ``op`` is given.
    op : OperatingPoint, optional
        A precomputed operating point.

    Returns
    -------
    Coefficients
        SI values, arrays over a batch.

    Raises
    ------
    MainStageClosedError
        Where the main poppet is seated (the linearisation needs both stages open).
    """
    p = resolve_params(params)
    if op is None:
        op = operating_point(p, flow=resolve_flow(p, flow))
    op.require_main_open("the linearised coefficients")
    vals = generated_expressions.evaluate("coefficients", p, op)
    shape = np.broadcast(np.asarray(op.p_s), np.asarray(p.d_r2)).shape
    out = {k: (np.broadcast_to(v, shape).copy() if shape else float(v))
           for k, v in zip(generated_expressions.COEFFICIENT_NAMES, vals)}
    return Coefficients(out, op)


