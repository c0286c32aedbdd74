"""Frequency-domain plots: Bode diagrams, normalisation curves, pole-zero maps, parameter loci.

Every function takes ``ax=None`` (new axes when omitted), draws, and returns what
it drew.  Frequencies are in rad/s unless ``hz=True`` (then in Hz).
"""
from __future__ import annotations

import numpy as np
import matplotlib.pyplot as plt

from ..lti import damping_ratio
from ..units import LPM_PER_M3S, MM_PER_M
from ._util import axes
from .titles import case_title

__all__ = ["plot_bode", "plot_normalisation", "plot_pole_zero_map", "plot_locus", "plot_locus_damping",
           "bode_axes", "panel_axes", "single_axes"]

_TWO_PI = 2 * np.pi


def panel_axes(n: int = 2, figsize=(11.0, 4.8), width_ratios=None):
    """A new figure with ``n`` side-by-side axes (constrained layout); returns ``(fig, axes)``."""
    fig, ax = plt.subplots(1, n, figsize=figsize, layout="constrained",
                           gridspec_kw={"width_ratios": list(width_ratios)} if width_ratios else None)
    return fig, ax


def single_axes(figsize=(6.4, 4.4)):
    """A new figure with one axes (constrained layout); returns ``(fig, ax)``."""
    return axes(None, figsize=figsize)


def bode_axes(figsize=(7.0, 6.0)):
    """A new figure with magnitude and phase axes sharing the frequency axis."""
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=figsize, layout="constrained")
    return fig, (a1, a2)


def plot_bode(data, ax=None, hz: bool = False, styles: dict | None = None, title: str | None = None,
              magnitude_label: str | None = None, legend_loc: str = "lower left", *, params=None,
              model: str | None = None, flow=None):
    """Bode diagram of a :class:`~reliefvalve_lti.loops.BodeData`.

    Parameters
    ----------
    data : BodeData
        Responses on one frequency grid [rad/s].
    ax : (Axes, Axes), optional
        Magnitude and phase axes; new ones when omitted.
    hz : bool
        Frequency axis in Hz instead of rad/s.
    styles : dict, optional
        ``{label: keyword dict}`` overriding ``data.styles``.
    title, magnitude_label : str, optional
        Title (default ``data.title``); ``""`` for none.
    params, model, flow : optional
        The valve the responses belong to (``ValveParameters``, ``"original"``/``"contrast"``,
        flow [m^3/s]); when given (or carried by ``data``) a line naming the variant, the flow
        and the parameters changed from Table 3 (:func:`~reliefvalve_lti.plotting.titles.case_title`)
        is added under the title.

    Returns
    -------
    dict
        ``{label: (magnitude line, phase line)}``; the lines hold the frequency (rad/s
        or Hz), ``20 log10 |G|`` [dB] and the unwrapped phase [deg].
    """
    if ax is None:
        _, ax = bode_axes()
    a_mag, a_ph = ax
    st = dict(data.styles)
    st.update(styles or {})
    f = data.omega / _TWO_PI if hz else data.omega
    mag, ph = data.magnitude_db, data.phase_deg
    drawn = {}
    for label in data.response:
        kw = dict(lw=1.6)
        kw.update(st.get(label, {}))
        (l1,) = a_mag.semilogx(f, mag[label], label=label, **kw)
        kw2 = dict(kw)
        kw2.setdefault("color", l1.get_color())
        (l2,) = a_ph.semilogx(f, ph[label], label=label, **kw2)
        drawn[label] = (l1, l2)
    a_mag.axhline(0.0, color="0.4", lw=0.7, ls=":")
    unit = "Hz" if hz else "rad/s"
    a_mag.set_ylabel(magnitude_label or (f"magnitude [dB re 1 {data.units}]" if data.units not in ("-", "")
                                         else "magnitude |L| [dB]"))
    a_ph.set_ylabel("phase [deg]")
    a_ph.set_xlabel(f"frequency [{unit}]")
    lo, hi = np.nanmin([np.nanmin(v) for v in ph.values()]), np.nanmax([np.nanmax(v) for v in ph.values()])
    for k in range(int(np.floor((lo + 180) / 360)), int(np.ceil((hi + 180) / 360)) + 1):
        y = -180 + 360 * k
        if lo - 30 <= y <= hi + 30:
            a_ph.axhline(y, color="0.4", lw=0.7, ls=":")
    a_ph.yaxis.set_major_locator(plt.MultipleLocator(90))
    for a in ax:
        a.grid(True, which="both", alpha=0.25)
        a.set_xlim(f[0], f[-1])
    a_mag.legend(fontsize=8, loc=legend_loc)
    params = getattr(data, "params", None) if params is None else params
    model = getattr(data, "model", None) if model is None else model
    flow = getattr(data, "flow", None) if flow is None else flow
    head = data.title if title is None else title
    case = case_title(params, model=model, flow=flow) if (params is not None or flow is not None) else ""
    text = "\n".join(t for t in (head, case) if t)
    if text:
        a_mag.set_title(text, fontsize=10)
    return drawn


def plot_normalisation(curves, which: str = "alpha", ax=None):
    """Fig. 9 (``which="alpha"``, Eq. 40) or Fig. 10 (``which="beta"``, Eq. 41) with the exact roots overlaid.

    Parameters
    ----------
    curves : NormalisationCurves
    which : {"alpha", "beta"}

    Returns
    -------
    dict
        ``{"curve": Line2D, "exact": Line2D, "design": list of Line2D, "thresholds": list}``;
        the curve's data are (``omega_alpha/omega_10`` or ``omega_beta/omega_h1``, ``omega_c/omega_1``).
    """
    fig, ax = axes(ax, figsize=(6.6, 4.8))
    th = curves.thresholds
    if which == "alpha":
        x, y = curves.r, curves.eq40_ratio
        ex = curves.exact_r
        xlabel = r"$\omega_\alpha/\omega_{10}$ ($\omega_{10} = \omega_c$) [-]"
        eq = "Eq. (40)"
        di = 1
    elif which == "beta":
        x, y = curves.q, curves.eq41_ratio
        ex = curves.exact_q
        xlabel = r"$\omega_\beta/\omega_{h1}$ [-]"
        eq = "Eq. (41)"
        di = 2
    else:
        raise ValueError(f"which: {which!r} is not 'alpha' or 'beta'")
    (curve,) = ax.loglog(x, y, color="C0", lw=1.8, label=f"{eq}, $K_{{h1}}/K_{{m1}}$ = {curves.K:.3g}")
    R = np.repeat(curves.exact_ratio[:, None], ex.shape[1], axis=1)
    ok = np.isfinite(ex)
    (exact,) = ax.loglog(ex[ok], R[ok], "o", ms=4, mfc="none", color="C1",
                         label="exact roots of the cubic Eq. (35)")
    design = []
    for k, (label, pt) in enumerate(curves.design.items()):
        (d,) = ax.loglog([pt[di]], [pt[0]], marker="**sDv^"[k % 6] if k else "*", ms=11 if k == 0 else 7,
                         ls="none", color=f"C{3 + k}", label=f"{label}: $\\omega_c/\\omega_1$ = {pt[0]:.3g}")
        design.append(d)
    lines = []
    spec = [(th.printed_I_min, "0.5", "printed Condition I: $\\geq$", "C2", "--"),
            (th.printed_II_max, "2 sqrt(K)", "printed Condition II: $\\leq$", "C4", "--"),
            (th.condition_I_min, None, f"exact roots, Condition I ({100 * th.tolerance:.0f} %): $\\geq$", "C2", "-"),
            (th.condition_II_max, None, f"exact roots, Condition II ({100 * th.tolerance:.0f} %): $\\leq$", "C4", "-")]
    for val, _txt, lab, col, ls in spec:
        if np.isfinite(val) and val > 0:
            lines.append(ax.axhline(val, color=col, ls=ls, lw=1.0, label=f"{lab} {val:.3g}"))
    if th.three_real_roots:
        lo, hi = th.three_real_roots
        lines.append(ax.axhspan(lo, hi, color="0.55", alpha=0.45, lw=0, zorder=2.5,
                                label=f"three real roots: {lo:.3g} to {hi:.3g}"))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(r"$\omega_c/\omega_1$ [-]")
    ax.set_ylim(np.nanmin(curves.exact_ratio) / 2, np.nanmax(curves.exact_ratio) * 2)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper left" if which == "alpha" else "upper right")
    ax.set_title(f"Real-root normalisation curve of {eq} (Fig. {9 if which == 'alpha' else 10})")
    return {"curve": curve, "exact": exact, "design": design, "thresholds": lines}


def plot_pole_zero_map(systems: dict, ax=None, zoom: float | None = 2.5e4,
                       markers=("x", "+", "1", "2"), *, params=None, model: str | None = None, flow=None):
    """Pole-zero maps of several systems: a zoomed complex plane and a damping-frequency panel.

    Parameters
    ----------
    systems : dict
        ``{label: (poles, zeros)}`` [rad/s].
    ax : (Axes, Axes), optional
        Complex-plane axes and damping-vs-frequency axes; new ones when omitted.
    zoom : float, optional
        Half-width of the complex-plane view [rad/s]; poles and zeros outside it
        appear in the second panel.
    params, model, flow : optional
        The valve drawn (``ValveParameters``, model name, flow [m^3/s]); when given, the
        complex-plane panel's title names the variant, the flow and what differs from Table 3.

    Returns
    -------
    dict
        ``{label: {"poles": PathCollection, "zeros": PathCollection, "modes": PathCollection}}``;
        the scatter offsets are (Re, Im) [rad/s] and, for ``modes``, (|p| [rad/s], damping ratio).
    """
    if ax is None:
        _, ax = panel_axes(2, (11.0, 4.8), (1.25, 1.0))
    a_pz, a_md = ax
    drawn = {}
    for k, (label, (pl, zr)) in enumerate(systems.items()):
        pl, zr = np.asarray(pl, dtype=complex), np.asarray(zr, dtype=complex)
        col = f"C{k}"
        sp = a_pz.scatter(pl.real, pl.imag, marker="x", s=55 if k == 0 else 80, color=col, lw=1.5,
                          label=f"{label}: poles", zorder=3)
        sz = a_pz.scatter(zr.real, zr.imag, marker="o", s=45 + 25 * k, facecolors="none", edgecolors=col,
                          label=f"{label}: zeros of $p_s/Q$", zorder=3)
        wn = np.abs(pl)
        zeta = damping_ratio(pl)
        sm = a_md.scatter(wn, zeta, marker="x" if k == 0 else "+", s=60 + 30 * k, color=col, lw=1.5, label=label)
        drawn[label] = {"poles": sp, "zeros": sz, "modes": sm}
    a_pz.axvline(0, color="k", lw=0.9)
    a_pz.axhline(0, color="0.5", lw=0.5)
    if zoom:
        a_pz.set_xlim(-zoom, 0.15 * zoom)
        a_pz.set_ylim(-zoom, zoom)
        # constant-damping rays
        for z in (0.1, 0.2, 0.5):
            t = np.linspace(0, zoom * 1.5, 2)
            wd = t * np.sqrt(1 - z ** 2) / z
            a_pz.plot(-t, wd, color="0.7", lw=0.6, ls="--")
            a_pz.plot(-t, -wd, color="0.7", lw=0.6, ls="--")
            a_pz.annotate(f"$\\zeta$ = {z}", (-0.95 * zoom * z / np.sqrt(1 - z ** 2) if z < 0.7 else -0.9 * zoom,
                                               0.95 * zoom), fontsize=7, color="0.45", ha="center")
    a_pz.set_xlabel("real part [rad/s]")
    a_pz.set_ylabel("imaginary part [rad/s]")
    a_pz.grid(True, alpha=0.3)
    a_pz.legend(fontsize=7, loc="lower left")
    case = case_title(params, model=model, flow=flow) if (params is not None or flow is not None) else ""
    a_pz.set_title("poles and zeros (zoom)" + (f"\n{case}" if case else ""), fontsize=10)
    a_md.set_xscale("log")
    a_md.axhline(0, color="k", lw=0.9)
    a_md.set_xlabel("natural frequency |p| [rad/s]")
    a_md.set_ylabel("damping ratio $-\\mathrm{Re}\\,p/|p|$ [-]")
    a_md.set_ylim(-0.1, 1.1)
    a_md.grid(True, which="both", alpha=0.3)
    a_md.legend(fontsize=7, loc="center right")
    a_md.set_title("every pole (real poles at damping 1)", fontsize=10)
    return drawn


def _display_scale(locus, scale):
    if scale is None:
        return {"m": (MM_PER_M, "mm"), "m^3/s": (LPM_PER_M3S, "L/min")}.get(locus.unit, (1.0, locus.unit))
    return scale, locus.unit


def plot_locus(locus, ax=None, scale: float | None = None, unit_label: str | None = None, zoom=None,
               marks=None, cmap: str = "viridis", log_color: bool | None = None):
    """Parameter locus: each pole branch as a curve coloured by the parameter value.

    Parameters
    ----------
    locus : ParameterLocus
    ax : Axes, optional
    scale : float, optional
        Display factor of the parameter (default 1e3 for lengths in m -> mm,
        :data:`~reliefvalve_lti.units.LPM_PER_M3S` for flows in m^3/s -> L/min).
    unit_label : str, optional
        Display unit of the parameter.
    zoom : (float, float, float, float), optional
        ``(xmin, xmax, ymin, ymax)`` [rad/s]; default: the branches with
        ``|p| < 3e4`` rad/s.
    marks : iterable of float, optional
        Parameter values (SI) to mark on every branch.
    log_color : bool, optional
        Logarithmic colour scale (default: when the values span more than a decade).

    Returns
    -------
    dict
        ``{"branches": list of Line2D (Re, Im of each branch [rad/s]), "points": PathCollection,
        "marks": list}``.
    """
    from matplotlib.colors import LogNorm
    fig, ax = axes(ax, figsize=(7.2, 5.2))
    scale, default_unit = _display_scale(locus, scale)
    ul = unit_label or default_unit
    vals = locus.values * scale
    lines = []
    for b in locus.branches:
        (ln,) = ax.plot(b.real, b.imag, color="0.55", lw=0.9, zorder=1)
        lines.append(ln)
    allp = locus.poles.ravel()
    V = np.repeat(vals[:, None], locus.poles.shape[1], axis=1).ravel()
    if log_color is None:
        log_color = bool(np.all(vals > 0) and vals.max() / vals.min() > 10)
    norm = LogNorm(vals.min(), vals.max()) if log_color else None
    sc = ax.scatter(allp.real, allp.imag, c=V, s=6, cmap=cmap, norm=norm, zorder=2)
    cb = fig.colorbar(sc, ax=ax)
    cb.set_label(f"{locus.name} [{ul}]")
    mk = []
    for k, v in enumerate(marks or []):
        i = int(np.argmin(np.abs(locus.values - v)))
        pts = locus.poles[i]
        mk.append(ax.scatter(pts.real, pts.imag, marker="osD^v"[k % 5], s=40, facecolors="none",
                             edgecolors=f"C{k + 1}", lw=1.2, zorder=3, label=f"{locus.name} = {v * scale:.3g} {ul}"))
    ax.axvline(0, color="k", lw=0.9)
    ax.axhline(0, color="0.5", lw=0.5)
    if zoom is None:
        slow = allp[(np.abs(allp) < 3e4) & (np.abs(allp.imag) > 1e-9 * np.abs(allp))]
        if slow.size:
            y1 = 1.1 * np.abs(slow.imag).max()
            x0 = min(slow.real.min(), -0.6 * y1)
            x1 = max(slow.real.max(), 0.0) + 0.08 * y1
            zoom = (x0 - 0.05 * y1, x1, -y1, y1)
    if zoom:
        ax.set_xlim(zoom[0], zoom[1])
        ax.set_ylim(zoom[2], zoom[3])
    if zoom:
        far = [b for b in locus.branches if np.any((b.real < zoom[0]) | (b.imag > zoom[3]) | (b.imag < zoom[2]))]
        if far:
            lo_ = min(float(np.abs(b).min()) for b in far)
            hi_ = max(float(np.abs(b).max()) for b in far)
            ax.text(0.01, 0.01, f"{len(far)} branch(es) leave the view: |p| from {lo_:.3g} to {hi_:.3g} rad/s",
                    transform=ax.transAxes, fontsize=7, va="bottom")
    ax.set_xlabel("real part [rad/s]")
    ax.set_ylabel("imaginary part [rad/s]")
    ax.grid(True, alpha=0.3)
    if mk:
        ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"poles of the full model as {locus.name} varies ({vals.min():.3g} to {vals.max():.3g} {ul})\n"
                 f"{_locus_case(locus)}", fontsize=10)
    return {"branches": lines, "points": sc, "marks": mk}


def _locus_case(locus) -> str:
    """Variant, flow (unless the flow is swept) and what else differs from Table 3, for a locus title."""
    flow = None if locus.name == "flow" else getattr(locus, "flow", None)
    return case_title(getattr(locus, "params", None), model=locus.model, flow=flow, exclude=(locus.name,))


def plot_locus_damping(locus, ax=None, scale: float | None = None, unit_label: str | None = None,
                       references: dict | None = None, marks=None):
    """Least damping ratio of the full model against the swept parameter.

    Parameters
    ----------
    locus : ParameterLocus
    references : dict, optional
        ``{label: damping}`` horizontal reference lines (e.g. the contrast valve).
    marks : iterable of float, optional
        Parameter values (SI) to mark.

    Returns
    -------
    dict
        ``{"damping": Line2D (parameter in display units, least damping ratio [-]),
        "boundaries": list, "references": list}``.
    """
    fig, ax = axes(ax, figsize=(6.0, 4.4))
    scale, default_unit = _display_scale(locus, scale)
    ul = unit_label or default_unit
    x = locus.values * scale
    (line,) = ax.plot(x, locus.min_damping, color="C0", lw=1.8, label=f"{locus.model} valve")
    if np.all(x > 0) and x.max() / x.min() > 10:
        ax.set_xscale("log")
    refs = []
    for k, (label, val) in enumerate((references or {}).items()):
        refs.append(ax.axhline(val, color=f"C{k + 3}", ls="--", lw=1.0, label=f"{label}: {val:.4f}"))
    bnd = []
    for b in locus.stability_boundaries():
        bnd.append(ax.axvline(b["value"] * scale, color="C3", lw=0.9, ls=":",
                              label=f"stability boundary {b['value'] * scale:.3g} {ul}"))
    for k, v in enumerate(marks or []):
        i = int(np.argmin(np.abs(locus.values - v)))
        ax.plot([x[i]], [locus.min_damping[i]], "osD^v"[k % 5], mfc="none", color=f"C{k + 1}",
                label=f"{locus.name} = {v * scale:.3g} {ul}")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel(f"{locus.name} [{ul}]")
    ax.set_ylabel("least damping ratio of the poles [-]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(f"least damping as {locus.name} varies\n{_locus_case(locus)}", fontsize=10)
    return {"damping": line, "boundaries": bnd, "references": refs}
