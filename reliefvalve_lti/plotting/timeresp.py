"""Time responses of the nonlinear simulation: step responses (Figs. 17-21) and the
ramp p-Q characteristic (Fig. 15).

The quantities' labels and display units come from the result objects drawn
(``SimulationResult.LABELS`` and ``DISPLAY_UNITS``); the conversions from SI are
those of :mod:`reliefvalve_lti.units`.  No analysis module is imported here.
"""
from __future__ import annotations

import numpy as np
import matplotlib.pyplot as plt

from ._util import axes
from .titles import case_title
from ..units import to_lpm, to_mm, to_mpa

_FROM_SI = {"MPa": to_mpa, "mm": to_mm, "L/min": to_lpm, "ms": lambda t: t * 1e3, "m/s": lambda v: v}
"""SI -> display unit of the plotted quantities (time in ms: the paper's axes)."""


def _display(result, q):
    """``(values in the display unit, axis label)`` of quantity ``q`` of ``result``."""
    data = result.t if q == "t" else result.flow if q == "flow" else getattr(result, q)
    unit = result.DISPLAY_UNITS[q]
    return _FROM_SI[unit](data), f"{result.LABELS[q]} [{unit}]"


def _axes_list(ax, n, figsize):
    if ax is None:
        fig, axs = plt.subplots(n, 1, figsize=figsize, sharex=True, layout="constrained")
        return fig, list(np.atleast_1d(axs))
    if isinstance(ax, (list, tuple, np.ndarray)):
        axs = list(np.ravel(ax))
        if len(axs) < n:
            raise ValueError(f"ax: {len(axs)} axes given for {n} quantities")
        return axs[0].figure, axs[:n]
    return ax.figure, [ax]


def response_title(result) -> str:
    """``"step 0 -> 90 L/min: original valve, d_r2 = 0.6 mm"``: the scenario and the valve of a
    :class:`~reliefvalve_lti.simulation.SimulationResult` (:func:`~reliefvalve_lti.plotting.titles.case_title`)."""
    flows = np.asarray(result.profile.flows, dtype=float)
    kind = {"step": "step", "ramp": "ramp"}.get(result.scenario, "response")
    q0, q1 = to_lpm(float(flows[0])), to_lpm(float(flows[-1]))
    head = f"{kind} {q0:.4g} -> {q1:.4g} L/min" if kind != "response" else "response"
    return f"{head}: {case_title(result.params, model=result.model)}"


def _wrapped(text: str, width: int = 80) -> str:
    """``text`` broken into lines of at most ``width`` characters at its ``", "`` (a valve with many
    changes gets its title on two lines instead of cut at the figure's edge)."""
    lines = [""]
    for piece in text.split(", "):
        joined = f"{lines[-1]}, {piece}" if lines[-1] else piece
        if len(joined) <= width or not lines[-1]:
            lines[-1] = joined
        else:
            lines[-1] += ","
            lines.append(piece)
    return "\n".join(lines)


def plot_time_response(result, ax=None, quantities=("p_s", "x", "y"), label=None, t_range=None,
                       mark_metrics=True, paper_reach_time=None, figsize=(7.0, 7.0), title=None, **kw):
    """Stacked traces of a :class:`~reliefvalve_lti.simulation.SimulationResult` against time.

    Parameters
    ----------
    result : SimulationResult
    ax : Axes or sequence of Axes, optional
        One axes per quantity (a single Axes draws only the first quantity); default
        a new figure with one panel per quantity, sharing the time axis.
    quantities : sequence of str
        From ``p_s, p_b, p_c, x, y, v_x, v_y, flow`` (and ``p_pump``); plotted in the result's
        display units (MPa, mm, m/s, L/min).  For a run with a circuit the ``p_s`` panel also
        draws the pump pressure ``p_pump`` (dashed, returned under ``"p_pump"``).
    label : str, optional
        Legend label of the traces.
    t_range : (float, float), optional
        Time range shown [s]; default the whole run.
    mark_metrics : bool
        Mark the step time, the 98 % threshold and the reach time on the ``p_s`` panel.
    paper_reach_time : float, optional
        The paper's response time [s], marked on the ``p_s`` panel for comparison.
    title : str, optional
        Title of the top panel; default :func:`response_title` (scenario, variant, flows and the
        parameters changed from Table 3); ``""`` for none.

    Returns
    -------
    dict
        ``{quantity: Line2D}`` of the traces drawn (time in ms, values in the units above).
    """
    fig, axs = _axes_list(ax, len(quantities), figsize)
    quantities = list(quantities)[:len(axs)]
    t_ms, t_label = _display(result, "t")
    lines = {}
    for a, q in zip(axs, quantities):
        data, ylabel = _display(result, q)
        (lines[q],) = a.plot(t_ms, data, label=label, **kw)
        a.set_ylabel(ylabel)
        a.grid(True, alpha=0.3)
    axs[-1].set_xlabel(t_label)
    if t_range is not None:
        axs[-1].set_xlim(t_range[0] * 1e3, t_range[1] * 1e3)
    if "p_s" in quantities and getattr(result, "circuit", None) is not None and "p_pump" not in quantities:
        a = axs[quantities.index("p_s")]                  # the valve in its circuit: both ends of the line
        data, _ = _display(result, "p_pump")
        (lines["p_pump"],) = a.plot(t_ms, data, color="0.45", lw=0.9, ls="--", label="pump pressure $p_1$")
        lines["p_s"].set_label(label or "valve inlet $p_s$")
        a.legend(fontsize=8, loc="lower right")
    if "p_s" in quantities:
        a = axs[quantities.index("p_s")]
        m = result.metrics
        color = lines["p_s"].get_color()
        event = "ramp starts" if result.scenario == "ramp" else "flow step"
        if mark_metrics:
            a.axvline(result.t_step * 1e3, color="0.5", lw=0.8, ls=":")
            a.annotate(event, (result.t_step * 1e3, 0.5), xycoords=("data", "axes fraction"),
                       xytext=(-3, 0), textcoords="offset points", ha="right", fontsize=8, color="0.4",
                       rotation=90, va="center")
            if np.isfinite(m.get("reach_time", np.nan)):
                tr = (result.t_step + m["reach_time"]) * 1e3
                p98 = to_mpa(0.98 * m["final_p_s"])
                a.axhline(p98, color="0.6", lw=0.7, ls="--")
                a.plot([tr], [p98], "o", color=color, ms=5, mfc="none")
                a.annotate(f"98 % reached {m['reach_time'] * 1e3:.1f} ms after the "
                           f"{'ramp start' if result.scenario == 'ramp' else 'step'}",
                           (tr, p98), xytext=(8, -16) if tr < 0.6 * t_ms[-1] else (-8, -16),
                           textcoords="offset points", ha="left" if tr < 0.6 * t_ms[-1] else "right",
                           fontsize=8, color=color)
        if paper_reach_time is not None:
            tp = (result.t_step + paper_reach_time) * 1e3
            a.axvline(tp, color="C3", lw=0.9, ls="-.")
            a.annotate(f"paper: {paper_reach_time * 1e3:.1f} ms", (tp, a.get_ylim()[0]), xytext=(3, 6),
                       textcoords="offset points", fontsize=8, color="C3", rotation=90, va="bottom")
    if label is not None:
        axs[0].legend(fontsize=8, loc="best")
    text = _wrapped(response_title(result)) if title is None else title
    if text:
        axs[0].set_title(text, fontsize=10)
    return lines


def plot_pq_ramp(results, static=None, ax=None, labels=None, flow_range=None, p_range=None, figsize=(6.4, 4.4),
                 **kw):
    """p-Q characteristic from flow ramps (Fig. 15): ``p_s`` [MPa] against ``Q(t)`` [L/min].

    Parameters
    ----------
    results : sequence of SimulationResult
        Ramp simulations (at least one; its labels and units label the axes).
    static : StaticCharacteristic, optional
        Overlaid as a dashed line (the static Eqs. 1-7), ``flow`` [m^3/s] and ``p_s`` [Pa].
    ax : Axes, optional
    labels : sequence of str, optional
        Legend labels (default the model names).
    flow_range, p_range : (float, float), optional
        Axis limits [L/min], [MPa].
    figsize : (float, float)
        Size of the new figure when ``ax`` is None [in].

    Returns
    -------
    list of Line2D
        The ramp traces, then the static curve if drawn.
    """
    fig, ax = axes(ax, figsize=figsize)
    labels = labels or [f"{r.model} valve, ramp (nonlinear)" for r in results]
    drawn = []
    for r, lab in zip(results, labels):
        (line,) = ax.plot(_display(r, "flow")[0], _display(r, "p_s")[0], label=lab, **kw)
        drawn.append(line)
    first = results[0]
    to_flow, to_p = _FROM_SI[first.DISPLAY_UNITS["flow"]], _FROM_SI[first.DISPLAY_UNITS["p_s"]]
    if static is not None:
        (line,) = ax.plot(to_flow(static.flow), to_p(static.p_s), "k--", lw=1.0,
                          label="static, Eqs. (1)-(7)")
        drawn.append(line)
    ax.set_xlabel(_display(first, "flow")[1])
    ax.set_ylabel(_display(first, "p_s")[1])
    if flow_range is not None:
        ax.set_xlim(*flow_range)
    if p_range is not None:
        ax.set_ylim(*p_range)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return drawn


def plot_responses(results, labels, ax=None, quantities=("p_s",), t_range=None, figsize=(7.0, 6.4), **kw):
    """Overlay quantities of several responses against time (e.g. several ``d_r2``).

    Parameters
    ----------
    results : sequence of SimulationResult
    labels : sequence of str
    ax : Axes or sequence of Axes, optional
        One per quantity; default a new figure with stacked panels.
    quantities : sequence of str
        From ``p_s, p_b, p_c, x, y, v_x, v_y, flow``.
    t_range : (float, float), optional
        Time range [s]; the value axes are scaled to the data inside it.

    Returns
    -------
    dict
        ``{quantity: [Line2D, ...]}`` (time in ms; pressures in MPa, openings in mm).
    """
    fig, axs = _axes_list(ax, len(quantities), figsize)
    quantities = list(quantities)[:len(axs)]
    drawn = {}
    for a, q in zip(axs, quantities):
        drawn[q] = []
        lo, hi = np.inf, -np.inf
        for r, lab in zip(results, labels):
            data, ylabel = _display(r, q)
            (line,) = a.plot(_display(r, "t")[0], data, label=lab, **kw)
            drawn[q].append(line)
            sel = np.ones(len(r.t), bool) if t_range is None else (r.t >= t_range[0]) & (r.t <= t_range[1])
            if np.any(sel):
                lo, hi = min(lo, float(np.min(data[sel]))), max(hi, float(np.max(data[sel])))
        if t_range is not None and np.isfinite(lo) and hi > lo:
            pad = 0.05 * (hi - lo)
            a.set_ylim(lo - pad, hi + pad)
        a.set_ylabel(ylabel)
        a.grid(True, alpha=0.3)
    axs[-1].set_xlabel(_display(results[0], "t")[1])
    if t_range is not None:
        axs[-1].set_xlim(t_range[0] * 1e3, t_range[1] * 1e3)
    axs[0].legend(fontsize=8)
    return drawn
