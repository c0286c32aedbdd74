"""Checks of the simulation against the linear model and against bounds: the linear-step
comparison, the chamber-A charging-time bound (Eq. 8) and the stiffness report of the
paper's fixed-step solver.

The verdicts that use them (paper vs toolkit) live in :mod:`reliefvalve_lti.reproduction.simulation`.
"""
from __future__ import annotations

import numpy as np

from ..linear_model import poles, state_space
from ..parameters import resolve_params
from ..steady_state import operating_point, resolve_flow
from .dormand_prince import ray_stability_limit, stability_function
from .scenarios import simulate_step
from .solvers import DEFAULT_DT_FIXED

__all__ = ["linear_step_comparison", "charging_time_bound", "stiffness_report"]


def linear_step_comparison(params=None, *, model: str = "original", flow: float | None = None,
                           rel_step: float = 0.01, t_end: float = 0.05, **solver) -> dict:
    """A small flow step about the operating point: nonlinear vs linear response.

    The nonlinear model starts at the equilibrium at ``flow`` and the flow steps to
    ``flow (1 + rel_step)`` at ``t = 0``; the linear model
    (:func:`reliefvalve_lti.linear_model.state_space`) gets the same step through
    ``control.forced_response``.  Returns the deviation traces and the largest
    difference of each output relative to the size of its linear deviation.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    model : {"original", "contrast"}
    flow : float, optional
        Operating flow [m^3/s]; default the operating flow (90 L/min).
    rel_step : float
        Size of the step relative to ``flow`` [-].
    t_end : float
        Length of the run [s].
    **solver
        As :func:`~reliefvalve_lti.simulate`.

    Returns
    -------
    dict
        ``t`` [s]; ``nonlinear``, ``linear``: ``{name: deviation array}`` for ``p_s, y, x``
        [Pa, m]; ``rel_error``: ``{name: max |nl - lin| / max |lin|}`` [-];
        ``final_p_s_nonlinear``, ``final_p_s_static`` [Pa].
    """
    import control
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    dq = rel_step * flow
    res = simulate_step(p, model=model, flow=flow + dq, t_step=0.0, t_end=t_end, flow_initial=flow, **solver)
    sys = state_space(p, flow=flow, model=model)
    resp = control.forced_response(sys, T=res.t, U=np.full(len(res.t), dq))
    op = operating_point(p, flow=flow)
    out = {"t": res.t, "nonlinear": {}, "linear": {}, "rel_error": {}}
    for name in ("p_s", "y", "x"):
        nl = getattr(res, name) - getattr(op, name)
        lin = np.asarray(resp.outputs[sys.output_labels.index(name)])
        out["nonlinear"][name] = nl
        out["linear"][name] = lin
        out["rel_error"][name] = float(np.max(np.abs(nl - lin)) / np.max(np.abs(lin)))
    out["final_p_s_nonlinear"] = float(res.p_s[-1])
    out["final_p_s_static"] = float(operating_point(p, flow=flow + dq).p_s)
    return out


def charging_time_bound(params=None, *, flow=None, p_target=None):
    """Least time for the inlet pressure to rise from 0 to ``p_target`` after a flow step [s].

    Eq. (8) gives ``dp_s/dt = E/V_A (Q - Q_r1 - Q_y - A_1 dy/dt)``.  Until ``p_s`` first
    reaches ``p_target`` (below the operating pressure) the outflows ``Q_r1, Q_y`` are
    non-negative (``p_s`` is the highest pressure) and the main poppet, seated at the
    start, has only moved up, so ``dp_s/dt <= E Q / V_A`` and ``t >= V_A p_target / (E Q)``.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3; a batch gives an array.
    flow : float or array_like, optional
        Flow after the step [m^3/s]; default the operating flow (90 L/min).
    p_target : float, optional
        Pressure to reach [Pa]; default 98 % of the operating pressure at ``flow`` (the
        reach-time threshold).

    Returns
    -------
    float or ndarray
        The bound [s].

    Examples
    --------
    >>> round(charging_time_bound() * 1e3, 2)       # Table 3, 90 L/min: V_A 0.98 p_s / (E Q) [ms]
    28.32
    """
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    if p_target is None:
        p_target = 0.98 * operating_point(p, flow=flow, warn=False).p_s
    return p.V_A * p_target / (p.E * flow)                  # Eq. (8) with Q_r1, Q_y, dy/dt >= 0


def stiffness_report(params=None, *, flow: float | None = None, model: str = "original",
                     dt: float = DEFAULT_DT_FIXED) -> dict:
    """Stiffness of the linear model and the linear stability of the paper's fixed-step RK.

    The fixed-step Dormand-Prince formula is stable on the linear model iff
    ``|R(dt lambda)| <= 1`` for every pole ``lambda``, with ``R`` its stability
    polynomial (:func:`~reliefvalve_lti.simulation.dormand_prince.stability_function`).
    For each pole the largest stable step is found along the ray ``dt lambda``
    (bisection); the smallest over the poles is the step limit.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Operating flow of the linear model [m^3/s]; default the operating flow (90 L/min).
    model : {"original", "contrast"}
    dt : float
        Step of the fixed-step solver [s]; default the paper's 1e-6 s.

    Returns
    -------
    dict
        ``lambda_max``: pole of largest modulus [rad/s]; ``limiting_pole``: the pole that
        sets the limit [rad/s]; ``dt_limit``: largest stable step [s]; ``dt`` [s];
        ``stable``: ``dt <= dt_limit``; ``amplification``: ``max |R(dt lambda)|`` [-].
    """
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    pl = poles(p, flow=flow, model=model)
    limits = np.array([ray_stability_limit(lam) for lam in pl])
    k = int(np.argmin(limits))
    lam_max = pl[np.argmax(np.abs(pl))]
    amp = float(max(abs(stability_function(dt * lam)) for lam in pl))
    return {"lambda_max": complex(lam_max), "limiting_pole": complex(pl[k]), "dt_limit": float(limits[k]),
            "dt": dt, "stable": bool(dt <= limits[k]), "amplification": amp}
