"""Parameter locus: the poles of the full coupled linear model as one physical
parameter varies continuously.

Every point of the locus is computed at its own operating point (Eqs. 1-7 solved
for that parameter value), then the full state matrices of Eqs. (19)-(27) are
evaluated for the whole sweep at once (:func:`reliefvalve_lti.linear_model.state_matrices`
on a :class:`~reliefvalve_lti.parameters.ParameterBatch`) and their eigenvalues
taken with one stacked ``numpy.linalg.eigvals`` call.  The poles are then ordered
into continuous branches by matching each step's poles to the previous step's with
a minimum-cost assignment (``scipy.optimize.linear_sum_assignment`` on the relative
distance ``|p - q| / (|p| + |q|)``), so each branch plots as a curve.

Any field of :class:`~reliefvalve_lti.parameters.ValveParameters` can be swept, and
so can the flow (name ``"flow"``).  With ``circuit=`` (:class:`~reliefvalve_lti.circuit.Circuit`)
the poles are those of the valve in its circuit (coupled valve + modal line model,
:func:`reliefvalve_lti.linear_model.poles`), and the line's length or bore can be swept too
(``"line_length"``, ``"line_diameter"`` [m]); every point then carries the same number of line
modes (the largest order the accuracy target needs over the sweep), so the branches can be
tracked.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from . import lti
from .errors import ReliefValveError
from .linear_model import check_model, poles, state_matrices
from .parameters import ValveParameters, resolve_name, parameter_info, resolve_params
from .steady_state import operating_point, resolve_flow
from .export import json_ready

__all__ = ["ParameterLocus", "parameter_locus", "track_branches", "CIRCUIT_AXES"]

CIRCUIT_AXES = ("line_length", "line_diameter")
"""Fields of the circuit a locus can sweep (with ``circuit=``) [m]."""


def track_branches(poles: np.ndarray) -> np.ndarray:
    """Reorder the poles of each step so that column ``j`` is one continuous branch.

    Parameters
    ----------
    poles : ndarray, shape (N, n)
        Complex poles of N consecutive parameter values [rad/s].

    Returns
    -------
    ndarray, shape (N, n)
        The same poles, columns forming continuous branches (the first step is
        ordered by magnitude, then imaginary part).
    """
    poles = np.asarray(poles, dtype=complex)
    out = np.empty_like(poles)
    first = poles[0]
    out[0] = first[np.lexsort((first.imag, np.abs(first)))]
    for k in range(1, poles.shape[0]):
        prev, cur = out[k - 1], poles[k]
        cost = np.abs(prev[:, None] - cur[None, :]) / (np.abs(prev[:, None]) + np.abs(cur[None, :]) + 1e-300)
        _, col = linear_sum_assignment(cost)
        out[k] = cur[col]
    return out


@dataclass
class ParameterLocus:
    """Poles of the full coupled model along a parameter sweep.

    Attributes
    ----------
    name : str
        The swept parameter (a :class:`ValveParameters` field or ``"flow"``).
    values : ndarray, shape (N,)
        Its values (SI).
    unit : str
        Its SI unit.
    poles : ndarray, shape (N, n)
        Poles [rad/s]; column ``j`` is branch ``j`` (tracked).
    model : str
    params : ValveParameters
        The base parameter set.
    flow : float or ndarray
        Flow [m^3/s] (the swept values when ``name == "flow"``).
    circuit : Circuit or None
        The base circuit of a locus of the valve in its circuit (None: the isolated valve).
    line_order : int or None
        Number of line modes of every point (with a circuit).
    """

    name: str
    values: np.ndarray
    unit: str
    poles: np.ndarray
    model: str
    params: ValveParameters
    flow: object
    circuit: Any = field(default=None, repr=False)
    line_order: Any = None

    @property
    def max_real_part(self) -> np.ndarray:
        """Largest real part of the poles at each value [rad/s]."""
        return np.max(self.poles.real, axis=1)

    @property
    def min_damping(self) -> np.ndarray:
        """Smallest damping ratio at each value [-] (:func:`reliefvalve_lti.lti.damping_ratio`)."""
        return np.min(lti.damping_ratio(self.poles), axis=1)

    @property
    def branches(self) -> list:
        """One complex array per branch."""
        return [self.poles[:, j] for j in range(self.poles.shape[1])]

    def stability_boundaries(self, iterations: int = 50) -> list:
        """Parameter values where the largest real part crosses zero, refined by bisection.

        Returns
        -------
        list of dict
            ``{"value": v, "direction": "stabilising" | "destabilising", "frequency": |Im p| [rad/s]}``
            (direction for increasing values).  Computed once per locus (and per ``iterations``);
            each call returns new dicts.
        """
        known = self.__dict__.setdefault("_boundaries", {})     # a locus is not changed once made
        if iterations not in known:
            known[iterations] = self._boundaries_of(iterations)
        return [dict(b) for b in known[iterations]]

    def _boundaries_of(self, iterations):
        mr = self.max_real_part
        out = []
        for i in np.nonzero(np.sign(mr[:-1]) != np.sign(mr[1:]))[0]:
            a, b = float(self.values[i]), float(self.values[i + 1])
            sa = np.sign(mr[i])
            a, b = lti.bisect(lambda m: np.sign(_max_real(self, m)) != sa, a, b, n=iterations, at_lo=False)
            v = 0.5 * (a + b)
            pl = _poles_at(self, v)
            w = float(abs(pl[np.argmax(pl.real)].imag))
            out.append({"value": v, "direction": "stabilising" if sa > 0 else "destabilising", "frequency": w})
        return out

    def plot(self, ax=None, **kwargs):
        """Draw the locus (see :func:`reliefvalve_lti.plotting.frequency.plot_locus`)."""
        from .plotting.frequency import plot_locus
        return plot_locus(self, ax=ax, **kwargs)

    @json_ready
    def to_dict(self) -> dict:
        d = {"name": self.name, "unit": self.unit, "model": self.model, "values": self.values.tolist(),
             "poles_real": self.poles.real.tolist(), "poles_imag": self.poles.imag.tolist(),
             "max_real_part": self.max_real_part.tolist(), "min_damping": self.min_damping.tolist(),
             "stability_boundaries": self.stability_boundaries()}
        if self.circuit is not None:
            d["circuit"] = self.circuit.to_dict()
            d["line_order"] = self.line_order
        return d

    def to_csv(self, path=None) -> str:
        """One row per value: the value, then Re and Im of each branch, as CSV text (written
        atomically to ``path`` when given)."""
        from .export import write_csv
        cols = {f"{self.name} [{self.unit}]": self.values}
        for j, b in enumerate(self.branches):
            cols[f"branch{j} real [rad/s]"] = b.real
            cols[f"branch{j} imag [rad/s]"] = b.imag
        return write_csv(path, cols)


def _sweep_inputs(name, values, params, flow):
    if name == "flow":
        return params, np.asarray(values, dtype=float)
    if name in CIRCUIT_AXES:
        return params, flow
    batch = ValveParameters.batch(params, **{name: np.asarray(values, dtype=float)})
    return batch, flow


def _sweep_circuit(name, values, circuit):
    return circuit.replace(**{name: np.asarray(values, dtype=float)}) if name in CIRCUIT_AXES else circuit


def _raw_poles(name, values, params, flow, model, circuit=None, order=None):
    p, q = _sweep_inputs(name, values, params, flow)
    op = operating_point(p, flow=q, warn=False)
    op.require_main_open(f"the {name} locus")
    if circuit is None:
        return np.linalg.eigvals(state_matrices(p, model=model, op=op).A)
    c = _sweep_circuit(name, values, circuit)
    pl = poles(p, model=model, op=op, circuit=c, order=order)
    return np.broadcast_to(pl, (np.size(values), pl.shape[-1]))


def _poles_at(locus, value):
    return _raw_poles(locus.name, np.array([value]), locus.params, locus.flow if locus.name != "flow" else None,
                      locus.model, locus.circuit, locus.line_order)[0]


def _max_real(locus, value):
    return float(np.max(_poles_at(locus, value).real))


def parameter_locus(params=None, *, name: str = "d_r2", values=None, flow=None,
                    model: str = "original", circuit=None) -> ParameterLocus:
    """Poles of the full coupled model as one parameter varies, each point at its own operating point.

    Parameters
    ----------
    params : ValveParameters, optional
        Base parameter set, default Table 3.
    name : str
        A :class:`ValveParameters` field (e.g. ``"d_r2"``, ``"V_B"``) or ``"flow"``.
    values : array_like
        The values swept, SI units ([m] for ``d_r2``, [m^3/s] for the flow);
        default for ``d_r2``: 400 points from 0.1 to 2.0 mm.
    flow : float, optional
        Flow [m^3/s] (ignored when ``name == "flow"``), default the operating flow.
    model : {"original", "contrast"}
    circuit : Circuit, optional
        The valve in its circuit (module docstring; ``V_A`` is the valve's own inlet chamber);
        ``name`` may then also be ``"line_length"`` or ``"line_diameter"`` [m].  None (default):
        the isolated valve, results unchanged.

    Returns
    -------
    ParameterLocus

    Raises
    ------
    ParameterError
        For an unknown parameter name or a non-physical value.
    MainStageClosedError
        If some point of the sweep has the main stage seated.

    Examples
    --------
    >>> import numpy as np
    >>> loc = parameter_locus(name="d_r2", values=np.linspace(0.2e-3, 2e-3, 50))
    >>> loc.poles.shape
    (50, 7)
    """
    check_model(model)
    p = resolve_params(params)
    if name in CIRCUIT_AXES:
        if circuit is None:
            raise ReliefValveError(f"name: a locus over {name} needs circuit=Circuit(...) (the isolated valve "
                                   f"has no line)")
        unit = "m"
    elif name != "flow":
        name = resolve_name(name)
        unit = parameter_info(name)["unit"].replace("**", "^")
        if name == "d_r2" and model == "contrast":
            raise ReliefValveError("name: 'd_r2' has no effect on the contrast valve (it has no orifice R2)")
        if name == "rated_flow":
            raise ReliefValveError("name: 'rated_flow' is the valve's rating, not part of its model: at a fixed "
                                   "flow no pole moves with it; sweep 'flow' for the poles over the flow")
    else:
        unit = "m^3/s"
    if values is None:
        if name != "d_r2":
            raise ReliefValveError(f"values: give the values of {name!r} to sweep (SI units)")
        values = np.linspace(0.1e-3, 2.0e-3, 400)
    values = np.asarray(values, dtype=float).ravel()
    if values.size < 2:
        raise ReliefValveError(f"values: a locus needs at least 2 values of {name!r}, got {values.size}")
    if name != "flow":
        flow = resolve_flow(p, flow)
    order = None
    if circuit is not None:
        from .line import modal_line
        if name in CIRCUIT_AXES and np.any(values <= 0):
            raise ReliefValveError(f"values: {name} must be positive [m]")
        sp, sq = _sweep_inputs(name, values, p, flow)
        order = modal_line(sp, circuit=_sweep_circuit(name, values, circuit), flow=resolve_flow(sp, sq)).order
    pl = _raw_poles(name, values, p, flow, model, circuit, order)
    return ParameterLocus(name, values, unit, track_branches(pl), model, p,
                          values if name == "flow" else flow, circuit=circuit, line_order=order)
