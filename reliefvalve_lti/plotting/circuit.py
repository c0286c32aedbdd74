"""Plots of the valve in its circuit: the minor-loop Nyquist plot, pressure-ripple spectra, the
line-length x d_r2 stability map, step responses with the line.

The functions read plain attributes of the result objects they draw (no analysis module is
imported); frequencies in rad/s, pressures converted for display by :mod:`reliefvalve_lti.units`.
"""
from __future__ import annotations

import numpy as np

from ..units import to_mm, to_mpa
from ._util import axes, cell_edges, is_geometric

__all__ = ["plot_minor_loop", "plot_ripple", "plot_circuit_map", "plot_damping_vs_length", "plot_circuit_steps"]


def plot_minor_loop(result, ax=None, *, zoom: float = 3.0, **kwargs):
    """Nyquist plot of the minor-loop gain ``L(j omega)`` of a circuit stability result.

    Parameters
    ----------
    result : CircuitStability
        With a Nyquist verdict (``result.nyquist``).
    ax : Axes, optional
    zoom : float
        Half-width of the shown region around the origin [-].
    **kwargs
        Passed to ``ax.plot`` for the curve.

    Returns
    -------
    Axes
    """
    fig, ax = axes(ax, figsize=(5.6, 5.2))
    v = result.nyquist
    if v is None:
        ax.text(0.5, 0.5, "no Nyquist verdict (lossless line)", ha="center", transform=ax.transAxes)
        return ax
    L = np.asarray(v.loop)
    style = dict(color="C0", lw=1.2)
    style.update(kwargs)
    ax.plot(L.real, L.imag, label=r"$L(j\omega)$, $\omega \geq 0$", **style)
    ax.plot(L.real, -L.imag, color=style["color"], lw=0.7, ls="--", alpha=0.6, label=r"$\omega < 0$")
    ax.plot([-1], [0], "r+", ms=12, mew=2, label="-1")
    ax.set_xlim(-zoom, zoom)
    ax.set_ylim(-zoom, zoom)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.7", lw=0.6)
    ax.axvline(0, color="0.7", lw=0.6)
    ax.set_xlabel(r"Re $L$ [-]")
    ax.set_ylabel(r"Im $L$ [-]")
    verdict = "stable" if v.stable else "unstable"
    ax.set_title(f"{result.model}: N = {v.encirclements}, P = {v.open_loop_rhp} -> {verdict}", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    return ax


def plot_ripple(spectra, ax=None, *, labels=None, **kwargs):
    """Bar chart of inlet pressure harmonics [MPa] of one or more ripple spectra.

    Parameters
    ----------
    spectra : sequence of RippleSpectrum
    ax : Axes, optional
    labels : sequence of str, optional
        Default the spectra's ``model``.

    Returns
    -------
    Axes
    """
    fig, ax = axes(ax)
    spectra = list(spectra)
    n = len(spectra)
    width = 0.8 / max(n, 1)
    for i, sp in enumerate(spectra):
        k = np.arange(1, len(sp.omega) + 1)
        lab = labels[i] if labels is not None else sp.model
        ax.bar(k + (i - (n - 1) / 2) * width, to_mpa(np.abs(sp.pressure)), width=width,
               label=f"{lab} (p-p {to_mpa(sp.peak_to_peak):.3g} MPa)", **kwargs)
    if spectra:
        f0 = spectra[0].omega[0]
        ax.set_xticks(np.arange(1, len(spectra[0].omega) + 1))
        ax.set_xlabel(f"harmonic of the pump ripple (fundamental {f0:.4g} rad/s)")
    ax.set_ylabel("inlet pressure amplitude [MPa]")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    return ax


def plot_circuit_map(line_length, d_r2, least_damping, ax=None, *, title=None, levels=None):
    """Least damping ratio over line length x d_r2 with the stability boundary (zeta = 0).

    Parameters
    ----------
    line_length : ndarray, shape (n_L,)
        [m].
    d_r2 : ndarray, shape (n_d,)
        [m].
    least_damping : ndarray, shape (n_d, n_L)
        [-].
    ax : Axes, optional
        Draw here (default: a new figure).
    title : str, optional
        Title of the axes.
    levels : sequence of float, optional
        Damping ratios [-] drawn as contour lines (default ``(0.0,)``: the stability boundary);
        a level outside the map's range is not drawn.

    Returns
    -------
    Axes
    """
    fig, ax = axes(ax)
    z = np.asarray(least_damping, dtype=float)
    levels = sorted(float(v) for v in ((0.0,) if levels is None else levels))
    lim = max(float(np.nanmax(np.abs(z))), 1e-3)
    d_mm = to_mm(np.asarray(d_r2, dtype=float))
    # cells centred on the values: geometric edges along the log length axis, none below zero
    cs = ax.pcolormesh(cell_edges(line_length, True), cell_edges(d_mm, is_geometric(d_mm)), z, cmap="RdBu",
                       vmin=-lim, vmax=lim, shading="flat")
    inside = [v for v in levels if np.nanmin(z) < v < np.nanmax(z)]
    if min(z.shape) >= 2 and inside:      # a contour needs a 2 x 2 grid
        ax.contour(line_length, d_mm, z, levels=inside, colors="k", linewidths=1.2)
    ax.set_xscale("log")
    ax.set_xlabel("line length [m]")
    ax.set_ylabel("d_r2 [mm]")
    fig.colorbar(cs, ax=ax, label="least damping ratio [-]")
    if title:
        ax.set_title(title, fontsize=10)
    return ax


def plot_damping_vs_length(line_length, least_damping, ax=None, *, label=None, **kwargs):
    """Least damping ratio [-] against line length [m] (log axis), with the zero line.

    Returns
    -------
    Axes
    """
    fig, ax = axes(ax)
    style = dict(lw=1.4)
    style.update(kwargs)
    ax.plot(line_length, least_damping, label=label, **style)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("line length [m]")
    ax.set_ylabel("least damping ratio [-]")
    if label:
        ax.legend(fontsize=8)
    return ax


def plot_circuit_steps(results, labels, *, reference=None, reference_label=None, zoom: float = 0.01,
                       title=None, figsize=(12.0, 7.0)):
    """Step responses of the valve in its circuit: ``p_s`` (top) and the pump pressure ``p_pump``
    (bottom) over the whole run (left) and over its last ``zoom`` seconds (right).

    Parameters
    ----------
    results : sequence of SimulationResult
        Runs with a circuit (their ``p_pump`` is the line's pump-end pressure).
    labels : sequence of str
    reference : SimulationResult, optional
        Another run drawn dotted on the full ``p_s`` panel (e.g. the isolated valve).
    reference_label : str, optional
    zoom : float
        Length of the zoomed window at the end of the runs [s].
    title : str, optional
        Title of the left column.
    figsize : (float, float)
        Figure size [in].

    Returns
    -------
    dict
        ``{"axes": 2x2 ndarray of Axes, "full": {quantity: [Line2D]}, "zoom": {...}, "reference": Line2D or None}``.
    """
    import matplotlib.pyplot as plt
    from .timeresp import plot_responses
    fig, ax = plt.subplots(2, 2, figsize=figsize, layout="constrained", sharex="col")
    full = plot_responses(results, labels, ax=[ax[0, 0], ax[1, 0]], quantities=("p_s", "p_pump"), lw=0.8)
    t_end = float(results[0].t[-1])
    window = (t_end - zoom, t_end)
    zoomed = plot_responses(results, labels, ax=[ax[0, 1], ax[1, 1]], quantities=("p_s", "p_pump"), t_range=window,
                            lw=1.0)
    ref = None
    if reference is not None:
        ref = plot_responses([reference], [reference_label or "reference"], ax=[ax[0, 0]], quantities=("p_s",),
                             color="0.2", ls=":", lw=1.4)["p_s"][0]
    if title:
        ax[0, 0].set_title(title, fontsize=10)
    ax[0, 1].set_title(f"the last {zoom * 1e3:.3g} ms", fontsize=10)
    ax[0, 1].get_legend().remove()
    return {"axes": ax, "full": full, "zoom": zoomed, "reference": ref}
