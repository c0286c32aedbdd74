"""Plots of measured traces and of calibration fits.

Labels and display units come from the objects drawn (``Trace.display``); this module
imports no analysis module.
"""
from __future__ import annotations

import numpy as np
import matplotlib.pyplot as plt

from ._util import axes


def _panels(ax, n, figsize):
    if ax is None:
        fig, axs = plt.subplots(n, 1, figsize=figsize, sharex=True, layout="constrained", squeeze=False)
        return fig, list(axs[:, 0])
    if isinstance(ax, (list, tuple, np.ndarray)):
        axs = list(np.ravel(ax))
        if len(axs) < n:
            raise ValueError(f"ax: {len(axs)} axes given for {n} panels")
        return axs[0].figure, axs[:n]
    return ax.figure, [ax]


def plot_trace(trace, ax=None, label=None, figsize=(6.8, 5.0), **kw):
    """The measured channels of a :class:`~reliefvalve_lti.traces.Trace` against time.

    Parameters
    ----------
    trace : Trace
    ax : Axes or sequence of Axes, optional
        One axes per channel (a single Axes draws only the first); default a new figure.
    label : str, optional
        Legend label.

    Returns
    -------
    dict
        ``{channel: Line2D}`` (time in ms, values in the channel's display unit).
    """
    names = list(trace.names)
    fig, axs = _panels(ax, len(names), figsize)
    lines = {}
    for a, c in zip(axs, names):
        lab, unit, conv = trace.display(c)
        (lines[c],) = a.plot(trace.t * 1e3, conv(trace[c]), label=label, **kw)
        a.set_ylabel(f"{lab} [{unit}]")
        a.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time $t$ [ms]")
    if trace.source:
        axs[0].set_title(str(trace.source), fontsize=9)
    return lines


def plot_calibration(result, ax=None, figsize=(7.2, 6.4), title=None):
    """Measurement, initial and fitted responses, and the fitted residuals, per channel.

    Parameters
    ----------
    result : CalibrationResult
    ax : sequence of Axes, optional
        Two axes per channel (response, residual), in that order; default a new figure.
    title : str, optional
        Default: the fitted estimates with their 95 % intervals.

    Returns
    -------
    list of Axes
        The axes drawn, ``[response_1, residual_1, response_2, ...]``.
    """
    tr = result.trace
    names = list(result.fitted)
    n = len(names)
    if ax is None:
        ratios = [3, 1] * n
        fig, axs = plt.subplots(2 * n, 1, figsize=figsize, sharex=True, layout="constrained",
                                gridspec_kw={"height_ratios": ratios}, squeeze=False)
        axs = list(axs[:, 0])
    else:
        fig, axs = _panels(ax, 2 * n, figsize)
    t_ms = tr.t * 1e3
    for k, c in enumerate(names):
        a, r = axs[2 * k], axs[2 * k + 1]
        lab, unit, conv = tr.display(c)
        a.plot(t_ms, conv(tr[c]), ".", ms=2, color="0.55", label="measured")
        a.plot(t_ms, conv(result.initial[c]), "--", color="tab:orange", lw=1.0, label="initial")
        a.plot(t_ms, conv(result.fitted[c]), color="tab:blue", lw=1.4, label="fitted")
        a.set_ylabel(f"{lab} [{unit}]")
        a.grid(True, alpha=0.3)
        res = conv(tr[c] - result.fitted[c])
        r.plot(t_ms, res, ".", ms=1.5, color="tab:blue")
        r.axhline(0.0, color="0.3", lw=0.8)
        r.set_ylabel(f"residual [{unit}]", fontsize=8)
        r.grid(True, alpha=0.3)
        if k == 0:
            a.legend(fontsize=8, loc="lower right")
    axs[-1].set_xlabel("time $t$ [ms]")
    if title is None:
        title = "; ".join(e.format(4) for e in result.estimates.values())
    axs[0].set_title(title, fontsize=9)
    return axs


def plot_target_contours(x, y, maps, ax=None, shade=None, band=None, points=None, xlabel="", ylabel="",
                         figsize=(6.6, 4.8)):
    """Target contours of several metric maps over two parameters (log axes).

    Parameters
    ----------
    x, y : array_like
        Axis values in display units (e.g. V_A [mL], E [GPa]).
    maps : dict
        ``{label: (z, level)}``: a map ``z`` of shape ``(len(y), len(x))`` and the level drawn
        as its labelled contour (e.g. a reach-time map and the paper's reach time).
    shade : (z, level, label), optional
        Region ``z > level`` shaded (e.g. where a valve oscillates).
    band : (lo, hi, label), optional
        A horizontal band of plausible ``y`` values.
    points : dict, optional
        ``{label: (x, y)}`` marked and annotated.

    Returns
    -------
    Axes
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    fig, ax = axes(ax, figsize=figsize)
    handles = []
    if band is not None:
        ax.axhspan(band[0], band[1], color="tab:green", alpha=0.12, lw=0)
        handles.append(Patch(color="tab:green", alpha=0.25, label=band[2]))
    if shade is not None:
        z, level, label = shade
        zz = np.where(np.isfinite(z), z, 0.0)
        if np.nanmax(zz) > level:
            ax.contourf(x, y, zz, levels=[level, np.inf], colors=["tab:red"], alpha=0.18)
        handles.append(Patch(color="tab:red", alpha=0.3, label=label))
    for i, (label, (z, level)) in enumerate(maps.items()):
        color = f"C{i}"
        z = np.asarray(z, float)
        if np.nanmin(z) < level < np.nanmax(z):
            ax.contour(x, y, z, levels=[level], colors=[color], linewidths=1.8, linestyles=["-", "--", ":"][i % 3])
        handles.append(Line2D([], [], color=color, lw=1.8, ls=["-", "--", ":"][i % 3], label=label))
    for label, (px, py) in (points or {}).items():
        ax.plot(px, py, "o", mfc="w", mec="k", ms=6)
        ax.annotate(label, (px, py), xytext=(5, 4), textcoords="offset points", fontsize=8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(np.min(x), np.max(x))
    ax.set_ylim(np.min(y), np.max(y))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(handles=handles, fontsize=7, loc="lower right")
    return ax


def save_calibration_plot(result, path, dpi: int = 110):
    """Draw :func:`plot_calibration` into an image file (atomic write); returns the path."""
    from ._util import write_image
    return write_image(plot_calibration(result)[0].figure, path, dpi=dpi)
