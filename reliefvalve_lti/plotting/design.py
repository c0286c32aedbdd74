"""Plots of the design exploration: stability maps, the orifice trade-off, the
recommendation and the uncertainty study.

Each function takes ``ax=None`` (a sequence of axes for multi-panel figures), draws
and returns what it drew; none calls ``show()``.  Axis values are converted from SI
to display units (``mm``, ``mL``, ``L/min``, ``MPa``) with pint, here at the edge.
The SI unit of every axis comes from the result object drawn (``x_unit``/``y_unit`` of
a map, ``unit`` of a sweep) or, for a parameter, from :mod:`reliefvalve_lti.parameters`;
this module imports no analysis module.
"""
from __future__ import annotations

import numpy as np
import matplotlib.pyplot as plt
from matplotlib.colors import TwoSlopeNorm, LogNorm
from matplotlib.patches import Patch

from ._util import axes as _axes, cell_edges as _edges, is_geometric as _geometric
from .titles import case_title
from ..errors import ParameterError
from ..parameters import parameter_info
from ..units import to_display, to_lpm, to_mm, to_mpa

__all__ = ["plot_linear_map", "plot_nonlinear_map", "plot_stability_maps", "plot_tradeoff", "save_stability_maps",
           "plot_recommendation", "plot_uncertainty", "plot_hysteresis", "save_hysteresis", "display"]

_DISPLAY = {"m": "mm", "m**3": "mL", "m**3/s": "L/min", "Pa": "MPa", "s": "ms", "m**2": "mm**2",
            "kg": "g", "N/m": "N/mm"}
_PRETTY = {"mm**2": "mm$^2$", "m**3/s": "m$^3$/s"}

_NAMES = {"flow": "flow $Q_p - Q_L$", "line_length": "line length", "line_diameter": "line diameter"}
"""Axis labels of the swept quantities that are not valve parameters (the flow, the circuit's fields)."""


def display(name: str, values, unit: str | None = None):
    """``(values in display units, axis label)`` for a parameter or ``flow``.

    ``unit`` is the SI unit of ``values`` (default: the parameter's unit; give it for the flow)."""
    if unit is None:
        unit = parameter_info(name)["unit"]
    du = _DISPLAY.get(unit, unit)
    try:
        shown = to_display(np.asarray(values, dtype=float), unit, du)   # exact factors: no pint for these
    except Exception:
        shown, du = np.asarray(values, dtype=float), unit
    label = _NAMES.get(name) or f"${_tex(name)}$"
    du_txt = _PRETTY.get(du, du)
    return shown, (f"{label} [{du_txt}]" if du not in ("dimensionless", "1", "")
                                                       else f"{label} [-]")


def _tex(name):
    if "_" in name:
        a, b = name.split("_", 1)
        return f"{a}_{{{b}}}"
    return name


def _map_axes(ax, m):
    xv, xl = display(m.x_name, m.x_values, m.x_unit)
    yv, yl = display(m.y_name, m.y_values, m.y_unit)
    xlog, ylog = _geometric(m.x_values), _geometric(m.y_values)
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    if xlog:
        ax.set_xscale("log")
    if ylog:
        ax.set_yscale("log")
    return xv, yv, xlog, ylog


_PANEL_TITLE_WIDTH = 70
"""Characters per line of a map panel's title: a longer case (a valve far from Table 3, a line)
is wrapped so that it stays within its panel."""


def _panel_title(head: str, m) -> str:
    """``head: <the map's case>``, wrapped between its comma-separated items at
    :data:`_PANEL_TITLE_WIDTH` characters a line."""
    lines = [""]
    for item in f"{head}: {_map_case(m)}".split(", "):
        if lines[-1] and len(lines[-1]) + 2 + len(item) > _PANEL_TITLE_WIDTH:
            lines[-1] += ","
            lines.append(item)
        else:
            lines[-1] += (", " if lines[-1] else "") + item
    return "\n".join(lines)


def _map_case(m) -> str:
    """The case line of a map: variant, flow (unless an axis is the flow), what else differs from Table 3."""
    axes_names = (m.x_name, m.y_name)
    title = case_title(getattr(m, "params", None), model=m.model,
                       flow=None if "flow" in axes_names else getattr(m, "flow", None), exclude=axes_names)
    circuit = getattr(m, "circuit", None)
    if circuit is not None:
        title += f", behind a {_line_words(circuit, axes_names)}"
    return title


def _line_words(circuit, axes_names) -> str:
    """The map's inlet line in words (m, mm); a length or bore on an axis reads "varied"."""
    length = "varied length" if "line_length" in axes_names else f"{float(circuit.line_length):.4g} m"
    bore = "varied bore" if "line_diameter" in axes_names else f"{to_mm(float(circuit.line_diameter)):.3g} mm bore"
    return f"line of {length} x {bore}"


def _seated(ax, m, xv, yv, xlog, ylog):
    closed = ~np.asarray(m.main_open, dtype=bool)
    if closed.any():
        ax.pcolormesh(_edges(xv, xlog), _edges(yv, ylog), np.where(closed, 1.0, np.nan), cmap="Greys",
                      vmin=0, vmax=2.5, shading="flat")
        return Patch(facecolor="0.75", label="main poppet seated (no linear model)")
    return None


def plot_linear_map(m, ax=None, quantity: str = "min_damping", boundary: bool = True, colorbar: bool = True):
    """Colour map of a :class:`~reliefvalve_lti.stability_map.LinearStabilityMap`.

    Parameters
    ----------
    quantity : {"min_damping", "max_real_part"}
        Smallest damping ratio [-] (diverging colours centred on 0: red unstable,
        blue stable) or largest real part of the poles [rad/s].
    boundary : bool
        Draw the stability boundary (zero contour of the largest real part).

    Returns
    -------
    dict
        ``{"mesh": QuadMesh, "boundary": ContourSet or None, "colorbar": Colorbar or None}``.
    """
    fig, ax = _axes(ax, figsize=(6.4, 4.8))
    xv, yv, xlog, ylog = _map_axes(ax, m)
    data = np.asarray(getattr(m, quantity), dtype=float)
    finite = data[np.isfinite(data)]
    if quantity == "min_damping":
        lo = min(float(finite.min()) if finite.size else -0.1, -1e-3)
        hi = max(float(finite.max()) if finite.size else 0.1, 1e-3)
        norm, cmap, clabel = TwoSlopeNorm(0.0, lo, hi), "RdBu", "smallest damping ratio $\\zeta_{min}$ [-]"
    elif quantity == "max_real_part":
        lo = min(float(finite.min()) if finite.size else -1.0, -1e-3)
        hi = max(float(finite.max()) if finite.size else 1.0, 1e-3)
        norm, cmap, clabel = TwoSlopeNorm(0.0, lo, hi), "RdBu_r", "largest real part of the poles [rad/s]"
    else:
        raise ValueError(f"quantity: {quantity!r} is not 'min_damping' or 'max_real_part'")
    mesh = ax.pcolormesh(_edges(xv, xlog), _edges(yv, ylog), data, cmap=cmap, norm=norm, shading="flat")
    handles = []
    cs = None
    if boundary:
        mr = np.asarray(m.max_real_part, dtype=float)
        if np.nanmin(mr) < 0 < np.nanmax(mr) and len(xv) > 1 and len(yv) > 1:
            cs = ax.contour(xv, yv, mr, levels=[0.0], colors="k", linewidths=1.6)
            handles.append(plt.Line2D([], [], color="k", lw=1.6, label="stability boundary (max Re p = 0)"))
    patch = _seated(ax, m, xv, yv, xlog, ylog)
    if patch is not None:
        handles.append(patch)
    cb = fig.colorbar(mesh, ax=ax, label=clabel) if colorbar else None
    if handles:
        ax.legend(handles=handles, loc="lower right", fontsize=7, framealpha=0.85)
    ax.set_title(_panel_title("linear view", m), fontsize=10)
    return {"mesh": mesh, "boundary": cs, "colorbar": cb}


def plot_nonlinear_map(m, ax=None, colorbar: bool = True, floor: float = 1e3):
    """Colour map of the sustained ripple of a
    :class:`~reliefvalve_lti.stability_map.NonlinearStabilityMap` [MPa], log colours
    (values below ``floor`` [Pa] are shown at the floor); the points where a poppet chatters
    (the map's ``chatter`` flags: repeated seat impacts while ``p_s`` oscillates) are crossed.

    Returns ``{"mesh": QuadMesh, "colorbar": Colorbar or None, "chatter": Line2D or None (the
    crosses), "handles": the legend entries}``."""
    fig, ax = _axes(ax, figsize=(6.4, 4.8))
    xv, yv, xlog, ylog = _map_axes(ax, m)
    r = np.asarray(m.ripple, dtype=float) / 1e6
    f = floor / 1e6
    rr = np.where(np.isfinite(r), np.maximum(r, f), np.nan)
    vmax = max(float(np.nanmax(rr)) if np.isfinite(rr).any() else 10 * f, 10 * f)
    mesh = ax.pcolormesh(_edges(xv, xlog), _edges(yv, ylog), rr, cmap="magma_r",
                         norm=LogNorm(vmin=f, vmax=vmax), shading="flat")
    cb = fig.colorbar(mesh, ax=ax, label="ripple of $p_s$, last 20 ms [MPa]") if colorbar else None
    handles = []
    failed = ~np.isfinite(r)
    if failed.any():
        ax.pcolormesh(_edges(xv, xlog), _edges(yv, ylog), np.where(failed, 1.0, np.nan), cmap="Greys",
                      vmin=0, vmax=2.5, shading="flat")
        handles.append(Patch(facecolor="0.75", label="no result"))
    crosses = None
    chatter = None if m.chatter is None else np.asarray(m.chatter, dtype=bool) & ~failed
    if chatter is not None and chatter.any():
        from matplotlib import patheffects
        jj, ii = np.nonzero(chatter)
        limits = ax.get_xlim(), ax.get_ylim()
        crosses, = ax.plot(np.asarray(xv)[ii], np.asarray(yv)[jj], ls="none", marker="x", ms=5, mew=1.3,
                           color="w", path_effects=[patheffects.withStroke(linewidth=2.6, foreground="k")],
                           label="a poppet chatters")
        ax.set_xlim(limits[0])
        ax.set_ylim(limits[1])
        handles.append(crosses)
    if handles:
        ax.legend(handles=handles, loc="best", fontsize=7)      # placed clear of the crosses
    ax.set_title(_panel_title("nonlinear view", m) + f"\n(ripple < {floor / 1e3:g} kPa drawn at {floor / 1e3:g} kPa)",
                 fontsize=10)
    return {"mesh": mesh, "colorbar": cb, "chatter": crosses, "handles": handles}


def plot_stability_maps(linear, nonlinear=None, ax=None, overlay_boundary: bool = True):
    """Linear (smallest damping) and nonlinear (ripple) maps side by side; the linear
    stability boundary is overlaid on the nonlinear map.  ``ax``: one or two axes.
    Returns ``(axes, drawn)``."""
    n = 1 if nonlinear is None else 2
    axes = ax
    if axes is None:
        fig, axes = plt.subplots(1, n, figsize=(6.0 * n, 4.8), layout="constrained", squeeze=False)
        axes = axes[0]
    drawn = [plot_linear_map(linear, ax=axes[0])]
    if nonlinear is not None:
        drawn.append(plot_nonlinear_map(nonlinear, ax=axes[1]))
        if overlay_boundary:
            mr = np.asarray(linear.max_real_part, dtype=float)
            if np.nanmin(mr) < 0 < np.nanmax(mr):
                xv, _ = display(linear.x_name, linear.x_values, linear.x_unit)
                yv, _ = display(linear.y_name, linear.y_values, linear.y_unit)
                axes[1].contour(xv, yv, mr, levels=[0.0], colors="c", linewidths=1.4, linestyles="--")
                axes[1].legend(handles=drawn[1]["handles"]      # the nonlinear panel's entries stay
                               + [plt.Line2D([], [], color="c", ls="--", label="linear stability boundary")],
                               loc="best", fontsize=7)
    return axes, drawn


def plot_tradeoff(sweep, ax=None, recommendation=None, rated_flow: float | str | None = "rated",
                  recommendation_label: str | None = None):
    """The orifice trade-off against the swept parameter: stability, rapidity, immunity
    and (with the simulator) ripple; worst case over the sampled flows (solid) and at the
    flow ``rated_flow`` [m^3/s] (dashed; default ``"rated"``: the rated flow of the swept valve,
    ``sweep.params.rated_flow``; None: no dashed curves).  ``ax``: four axes or None.

    Returns ``(axes, lines)`` with ``lines`` a dict ``{metric or metric@rated: Line2D}``."""
    has_nl = "reach_time" in sweep.metrics
    if isinstance(rated_flow, str):
        if rated_flow != "rated":
            raise ParameterError(f"rated_flow: {rated_flow!r} must be a flow in m^3/s, 'rated' or None")
        rated_flow = float(np.max(sweep.params.rated_flow))
    axes = ax
    if axes is None:
        fig, axes = plt.subplots(2, 2, figsize=(11.0, 7.6), layout="constrained", sharex=True)
        axes = axes.ravel()
    xv, xl = display(sweep.name, sweep.values, sweep.unit)
    lines = {}
    fr = f"{to_lpm(sweep.flows.min()):.3g}-{to_lpm(sweep.flows.max()):.3g} L/min"
    rated = (rated_flow is not None and sweep.flows.min() <= rated_flow <= sweep.flows.max())
    rl = f"{to_lpm(rated_flow):.3g} L/min" if rated_flow else ""

    def both(ax, key, label, scale=1.0, color=None, rated_only=False):
        if not rated_only:
            (l1,) = ax.plot(xv, sweep.worst(key) * scale, color=color, lw=1.8, label=f"{label}, worst over {fr}")
            lines[key] = l1
            color = l1.get_color()
        if rated:
            (l2,) = ax.plot(xv, sweep.at_flow(key, rated_flow) * scale, color=color, ls="--", lw=1.2,
                            label=f"{label}, at {rl}")
            lines[key + "@rated"] = l2

    def legend(ax, *extra):
        h, l = ax.get_legend_handles_labels()
        for e in extra:
            h2, l2 = e.get_legend_handles_labels()
            h, l = h + h2, l + l2
        ax.legend(h, l, fontsize=7, loc="lower right", framealpha=0.85)

    ax = axes[0]
    both(ax, "min_damping", "$\\zeta_{min}$ of the coupled poles", color="C0")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("smallest damping ratio $\\zeta_{min}$ [-]")
    ax.set_title("stability", fontsize=10)
    ax2 = ax.twinx()
    (lpm,) = ax2.plot(xv, sweep.worst("phase_margin_main"), color="C2", lw=1.2, ls="-.",
                      label="main-loop phase margin (Eq. 32), worst")
    lines["phase_margin_main"] = lpm
    ax2.set_ylabel("main-loop phase margin [deg]", color="C2")
    ax2.tick_params(axis="y", colors="C2")
    legend(ax, ax2)

    ax = axes[1]
    both(ax, "flow_bandwidth", "bandwidth of T (valve takes over the flow)", color="C1")
    both(ax, "bandwidth", "bandwidth of $p_s/Q$ (margins.bandwidth)", color="C6")
    ax.set_ylabel("closed-loop bandwidth [rad/s]")
    ax.set_ylim(0, 1.2 * max(np.nanmax(sweep.worst("bandwidth")), np.nanmax(sweep.worst("flow_bandwidth"))))
    ax.set_title("rapidity", fontsize=10)
    extra = []
    if has_nl and rated:
        ax3 = ax.twinx()
        (lr,) = ax3.plot(xv, sweep.at_flow("reach_time", rated_flow) * 1e3, color="C4", lw=1.4, ls=":",
                         marker=".", ms=3, label=f"reach time of the 0 -> {rl} step (nonlinear)")
        lines["reach_time@rated"] = lr
        ax3.set_ylabel("reach time [ms]", color="C4")
        ax3.tick_params(axis="y", colors="C4")
        extra.append(ax3)
    legend(ax, *extra)

    ax = axes[2]
    both(ax, "flow_immunity", "attenuation of T over %.0e-%.0e rad/s" % tuple(sweep.flow_immunity_band), color="C3")
    both(ax, "immunity", "immunity of $p_s/Q$ (margins.immunity)", color="C8")
    ax.set_ylabel("high-frequency attenuation [dB]")
    ax.set_title("immunity (larger is better)", fontsize=10)
    legend(ax)
    ax.set_xlabel(xl)

    ax = axes[3]
    if has_nl:
        both(ax, "ripple", "ripple of $p_s$ (nonlinear)", scale=1e-6, color="C5")
        ax.set_ylabel("peak-to-peak $p_s$ over the last 20 ms [MPa]")
        ax.set_title("sustained fluctuation after the 0 -> Q step", fontsize=10)
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7, loc="upper right")
    else:
        both(ax, "gain_margin_main", "main-loop gain margin (Eq. 32)", color="C2")
        ax.set_ylabel("gain margin [dB]")
        ax.set_title("main-loop gain margin", fontsize=10)
        ax.legend(fontsize=7, loc="upper right")
    ax.set_xlabel(xl)
    for a in axes:
        a.grid(True, alpha=0.3)
    if recommendation is not None and recommendation.d_r2 is not None and sweep.name == "d_r2":
        xr, _ = display("d_r2", [recommendation.d_r2])
        for a in axes:
            a.axvline(xr[0], color="0.3", ls=":", lw=1.2)
        text = recommendation_label or f"recommended\n{xr[0]:.3g} mm"
        axes[0].annotate(text, (xr[0], 0.0), xytext=(6, 12), textcoords="offset points",
                         ha="left", fontsize=7, color="0.2")
    return axes, lines


def plot_recommendation(rec, ax=None):
    """Worst-case smallest damping ratio against d_r2 (the coarse scan), the required
    value, the feasible intervals, the exact boundary and the size to drill with its
    tolerance band.  Returns the artists drawn."""
    fig, ax = _axes(ax)
    d, _ = display("d_r2", rec.grid["d_r2"])
    drawn = []
    if "min_damping" in rec.grid:
        drawn += ax.plot(d, rec.grid["min_damping"], "o-", ms=3, label="worst-case $\\zeta_{min}$ over the flow range")
        drawn.append(ax.axhline(rec.requirement["min_damping"], color="C3", ls="--",
                                label=f"required $\\zeta_{{min}}$ = {rec.requirement['min_damping']:.3g}"))
        ax.set_ylabel("smallest damping ratio [-]")
    for lo, hi in rec.feasible_intervals:
        ax.axvspan(to_mm(lo), to_mm(hi), color="C2", alpha=0.12)
    if rec.d_r2 is not None:
        drawn.append(ax.axvline(to_mm(rec.d_r2), color="C2", lw=1.5,
                                label=f"exact boundary d_r2 = {to_mm(rec.d_r2):.3f} mm"))
    choice = getattr(rec, "choice", None)
    if choice is not None and choice.d_r2 is not None:
        lo, hi = choice.band
        drawn.append(ax.axvspan(to_mm(lo), to_mm(hi), color="C1", alpha=0.6,
                                label=f"size to drill {to_mm(choice.d_r2):.2f} +/- {to_mm(choice.tolerance):.2g} mm"))
    ax.set_xlabel("orifice diameter $d_{r2}$ [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return drawn


def plot_uncertainty(res, ax=None, damping_threshold: float | None = 0.1, ripple_floor: float = 1.0):
    """Uncertainty study: probability of stability (and of meeting a damping threshold)
    per candidate d_r2, distributions of the smallest damping ratio, of the reach time and
    of the ripple (with the simulator), and the sensitivity rankings.

    ``ripple_floor`` [Pa]: ripples below it are drawn at the floor (log axis); ``ax``: a
    sequence of axes (four, six with the simulator) or None.  Returns ``(axes, drawn)``."""
    has_nl = "ripple" in res.metrics
    axes = ax
    if axes is None:
        if has_nl:     # probability, damping, reach, ripple, two rankings
            fig, axes = plt.subplots(2, 3, figsize=(13.5, 7.6), layout="constrained")
        else:          # probability, damping, the ranking: one row, no empty panel
            fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.4), layout="constrained")
        axes = axes.ravel()
    d_mm = to_mm(res.d_r2)
    pos = np.arange(len(d_mm))
    ticks = [f"{v:.3g}" for v in d_mm]
    drawn = {}
    ax = axes[0]
    p, lo, hi = res.probability_stable()
    drawn["probability"] = ax.errorbar(d_mm, p, yerr=[np.maximum(p - lo, 0), np.maximum(hi - p, 0)], fmt="o-",
                                       capsize=3, label="P(linearly stable), 95 % Wilson interval")
    if damping_threshold is not None:
        pz = res.probability("min_damping", damping_threshold)
        (drawn["probability_damping"],) = ax.plot(d_mm, pz, "s--", color="C1",
                                                  label=f"P($\\zeta_{{min}}$ >= {damping_threshold:g})")
    ax.set_ylim(-0.03, 1.05)
    ax.set_xlabel("orifice diameter $d_{r2}$ [mm]")
    ax.set_ylabel("probability [-]")
    ax.set_title(f"{res.n_samples} samples (Latin hypercube, seed {res.seed})", fontsize=10)
    ax.legend(fontsize=7, loc="center right")

    def box(ax, data, ylabel, title, color):
        b = ax.boxplot([v[np.isfinite(v)] for v in data], positions=pos, widths=0.6, patch_artist=True,
                       boxprops=dict(facecolor=color, alpha=0.45), medianprops=dict(color="k"),
                       flierprops=dict(ms=2))
        ax.set_xticks(pos, ticks)
        ax.set_xlabel("orifice diameter $d_{r2}$ [mm]")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        return b

    ax = axes[1]
    drawn["damping"] = box(ax, res.metrics["min_damping"], "smallest damping ratio $\\zeta_{min}$ [-]",
                           "distribution of $\\zeta_{min}$ (worst over the flows)", "C0")
    ax.axhline(0, color="k", lw=0.8)
    if damping_threshold is not None:
        ax.axhline(damping_threshold, color="C1", ls="--", lw=0.9)
    k = 2
    if has_nl:
        drawn["reach_time"] = box(axes[2], res.metrics["reach_time"] * 1e3, "reach time of the step [ms]",
                                  "response time (nonlinear step to the rated flow)", "C4")
        r = np.maximum(res.metrics["ripple"], ripple_floor) / 1e6
        drawn["ripple"] = box(axes[3], r, "ripple of $p_s$ [MPa] (log)",
                              f"ripple after the step (values < {ripple_floor:g} Pa at the floor)", "C5")
        axes[3].set_yscale("log")
        k = 4

    def sens(ax, metric, label):
        ranking = res.sensitivity(metric)
        names = [r[0] for r in ranking][::-1]
        vals = [r[1] for r in ranking][::-1]
        bars = ax.barh(names, vals, color=["C3" if v < 0 else "C0" for v in vals])
        ax.axvline(0, color="k", lw=0.8)
        ax.set_xlim(-1, 1)
        ax.set_xlabel(f"Spearman rank correlation with {label} [-]")
        ax.set_title(f"sensitivity of {label} at d_r2 = {to_mm(res.sensitivity_d_r2()):.3g} mm", fontsize=10)
        return bars

    drawn["sensitivity"] = sens(axes[k], "min_damping", "$\\zeta_{min}$")
    if has_nl:
        drawn["sensitivity_reach"] = sens(axes[k + 1], "reach_time", "reach time")
    for a in axes:
        a.grid(True, alpha=0.3)
    return axes, drawn


def save_stability_maps(linear, nonlinear, path, dpi: int = 110):
    """Draw :func:`plot_stability_maps` into an image file (atomic write); returns the path."""
    from ._util import write_image
    axes, _ = plot_stability_maps(linear, nonlinear)
    return write_image(axes[0].figure, path, dpi=dpi)


def plot_hysteresis(res, ax=None, title: bool = True):
    """The bifurcation diagram of a hysteresis sweep: peak-to-peak of ``p_s`` against the swept
    parameter, forward branch (triangles pointing the way of the sweep) and backward branch, the
    oscillation threshold and the linear boundary (``zeta_min = 0``) as a vertical line.

    ``res`` is a :class:`reliefvalve_lti.HysteresisResult` (its ``parameter``,
    ``unit``, ``values`` [SI], ``amplitude_up``/``amplitude_down`` [Pa], ``mean_up``,
    ``threshold`` [-], ``linear_boundaries`` [SI], ``verdict``, ``summary()``).

    Returns ``{"ax": Axes, "up": Line2D, "down": Line2D, "threshold": Line2D, "boundary": Line2D or None}``.
    """
    fig, ax = _axes(ax)
    xv, xl = display(res.parameter, res.values, res.unit)
    forward_up = bool(xv[-1] >= xv[0])
    (up,) = ax.plot(xv, to_mpa(res.amplitude_up), color="C3", lw=1.5, marker=">" if forward_up else "<",
                    ms=6, label="forward branch (values in order)")
    (dn,) = ax.plot(xv, to_mpa(res.amplitude_down), color="C0", lw=1.2, ls="--",
                    marker="<" if forward_up else ">", ms=6, mfc="none", label="backward branch (values reversed)")
    (thr,) = ax.plot(xv, to_mpa(res.threshold * np.asarray(res.mean_up)), color="0.5", lw=0.8, ls=":",
                     label=f"oscillation threshold ({res.threshold:g} of $p_s$)")
    bl = None
    for k, b in enumerate(res.linear_boundaries):
        bv, _ = display(res.parameter, [b], res.unit)
        bl_k = ax.axvline(float(bv[0]), color="k", lw=1.0, ls="-.",
                          label="linear boundary $\\zeta_{min} = 0$" if k == 0 else None)
        bl = bl if bl is not None else bl_k
    ax.set_xlabel(xl)
    ax.set_ylabel("peak-to-peak of $p_s$ [MPa]")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if title:
        ax.set_title(f"onset of the oscillation: {res.verdict}", fontsize=10)
    return {"ax": ax, "up": up, "down": dn, "threshold": thr, "boundary": bl}


def save_hysteresis(res, path, dpi: int = 110):
    """Draw :func:`plot_hysteresis` into an image file (atomic write); returns the path."""
    from ._util import write_image
    return write_image(plot_hysteresis(res)["ax"].figure, path, dpi=dpi)
