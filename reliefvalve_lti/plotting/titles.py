"""Titles that say which valve a plot shows: the variant, the flow and what differs from Table 3.

:func:`case_title` builds e.g. ``"original valve, 90 L/min, d_r2 = 0.6 mm"`` from what a result
object carries (its ``params``, ``model`` and ``flow``); the Bode, pole-zero, locus, time-response
and stability-map plots use it for their default titles.  Values are shown in the unit Table 3
prints them in (``parameters.parameter_info(name)["table_unit"]``: mm, mL, N/mm, MPa, ...),
converted by :func:`reliefvalve_lti.units.to_display`.  Imports only ``parameters`` and ``units``.
"""
from __future__ import annotations

import numpy as np

from ..parameters import parameter_info
from ..units import to_display, to_lpm

__all__ = ["case_title", "changed_parameters", "VARIANTS"]

VARIANTS = {"original": "original valve", "contrast": "contrast valve (no R2)"}
"""How a plot names each model of :data:`reliefvalve_lti.linear_model.MODELS`."""

_NO_R2 = ("d_r2", "l_r2")
"""Parameters the contrast valve does not have (it has no orifice R2)."""


def _value(name: str, value) -> str:
    info = parameter_info(name)
    du = info["table_unit"] or info["unit"]
    shown = to_display(float(value), info["unit"], du)
    unit = "" if du in ("", "dimensionless", "1") else " " + du.replace("**", "^")
    return f"{name} = {shown:.4g}{unit}"


def changed_parameters(params, *, model: str | None = None, exclude=()) -> list:
    """``["d_r2 = 0.6 mm", ...]``: the parameters of ``params`` that differ from Table 3, in display units.

    Parameters
    ----------
    params : ValveParameters or None
        None means Table 3 (nothing changed).
    model : str, optional
        ``"contrast"`` leaves out ``d_r2`` and ``l_r2`` (that valve has no R2).
    exclude : iterable of str
        Names not to list (e.g. the swept parameter of a locus or the axes of a map).

    Returns
    -------
    list of str
        In the order of the fields; ``rated_flow`` is left out (the title states the flow).
    """
    if params is None:
        return []
    skip = set(exclude) | {"rated_flow"} | (set(_NO_R2) if model == "contrast" else set())
    out = []
    for name, (value, _table3) in params.differences().items():
        if name in skip or np.ndim(value):
            continue
        out.append(_value(name, value))
    return out


def case_title(params=None, *, model: str | None = None, flow=None, exclude=(), max_changes: int = 3) -> str:
    """A plot title naming the valve variant, the flow and the parameters changed from Table 3.

    Parameters
    ----------
    params : ValveParameters, optional
        The parameter set drawn; None or Table 3 gives ``"Table 3"``.
    model : str, optional
        ``"original"`` or ``"contrast"``; omitted when None (e.g. a plot of both).
    flow : float, optional
        Flow [m^3/s]; omitted when None (e.g. when the flow is an axis).
    exclude : iterable of str
        Parameters not to list (swept or on an axis); the rest of the set is then
        ``"Table 3 otherwise"`` when nothing else differs.
    max_changes : int
        At most this many changed parameters are named; the rest are counted.

    Returns
    -------
    str

    Examples
    --------
    >>> from reliefvalve_lti.parameters import ValveParameters
    >>> case_title(ValveParameters(d_r2=0.6e-3), model="original", flow=1.5e-3)
    'original valve, 90 L/min, d_r2 = 0.6 mm'
    >>> case_title(None, model="contrast", flow=1.5e-3)
    'contrast valve (no R2), 90 L/min, Table 3'
    """
    parts = []
    if model is not None:
        parts.append(VARIANTS.get(model, f"{model} valve"))
    if flow is not None and np.ndim(flow) == 0 and np.isfinite(flow):
        parts.append(f"{to_lpm(float(flow)):.4g} L/min")
    changed = changed_parameters(params, model=model, exclude=exclude)
    if not changed:
        parts.append("Table 3 otherwise" if exclude else "Table 3")
    else:
        shown = changed[:max_changes]
        if len(changed) > max_changes:
            shown.append(f"{len(changed) - max_changes} more changed")
        parts.extend(shown)
    return ", ".join(parts)
