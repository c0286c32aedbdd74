"""Schematic of the pilot-operated relief valve: chambers, orifices, poppets, springs, states.

A section drawn to explain the model, not to scale: chamber A (pressure controlled,
``p_s``, volume ``V_A``), chamber B (main spring chamber, ``p_b``, ``V_B``), chamber C
(pilot chamber, ``p_c``, ``V_C``), the sharp-edged orifice R1 from A to C, the dynamic
pressure feedback orifice R2 between C and B, the main poppet (opening ``y``) and the pilot
poppet (opening ``x``) with their springs, and the flows of Eqs. (1)-(18).  The symbols are
the fields of :class:`~reliefvalve_lti.parameters.ValveParameters`.

:func:`plot_valve_schematic` draws it on an axes; :func:`write_valve_schematic` writes the PNG
shown in the README (``figures/valve_schematic.png``).
"""
from __future__ import annotations

import numpy as np

__all__ = ["plot_valve_schematic", "write_valve_schematic", "SCHEMATIC_FILE"]

SCHEMATIC_FILE = "valve_schematic.png"
"""File name of the schematic in the figures folder."""

_BODY = "#b8bcc2"
_OIL = "#d6ecfa"
_OIL_EDGE = "#5b9bd5"
_STEEL = "#6d7480"
_TANK = "#eef5ea"
_TEXT = "#1a1a1a"
_STATE = "#b03a2e"


def _spring(ax, p0, p1, n=7, width=0.35, **kw):
    """A zigzag spring from ``p0`` to ``p1`` (data coordinates)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    L = np.hypot(*d)
    v = np.array([-d[1], d[0]]) / L
    t = np.linspace(0, 1, 2 * n + 1)
    off = np.zeros_like(t)
    off[1:-1:2], off[2:-1:2] = width / 2, -width / 2
    pts = p0[None, :] + t[:, None] * d[None, :] + off[:, None] * v[None, :]
    (line,) = ax.plot(pts[:, 0], pts[:, 1], color=_TEXT, lw=1.4, solid_joinstyle="miter", **kw)
    return line


def _orifice(ax, centre, vertical, size=0.22):
    """The orifice symbol: two facing wedges pinching a passage at ``centre``."""
    from matplotlib.patches import Polygon
    cx, cy = centre
    s = size
    if vertical:
        left = [(cx - 2 * s, cy - s), (cx - 2 * s, cy + s), (cx - 0.45 * s, cy)]
        right = [(cx + 2 * s, cy - s), (cx + 2 * s, cy + s), (cx + 0.45 * s, cy)]
    else:
        left = [(cx - s, cy - 2 * s), (cx + s, cy - 2 * s), (cx, cy - 0.45 * s)]
        right = [(cx - s, cy + 2 * s), (cx + s, cy + 2 * s), (cx, cy + 0.45 * s)]
    return [ax.add_patch(Polygon(w, closed=True, fc=_STEEL, ec=_TEXT, lw=0.8, zorder=4)) for w in (left, right)]


def _arrow(ax, p0, p1, color=_OIL_EDGE, lw=1.8, both=False, **kw):
    style = "<|-|>" if both else "-|>"
    return ax.annotate("", xy=p1, xytext=p0, zorder=6,
                       arrowprops=dict(arrowstyle=style, color=color, lw=lw, shrinkA=0, shrinkB=0,
                                       mutation_scale=12), **kw)


def plot_valve_schematic(ax=None, *, title=True):
    """Draw the schematic section of the valve.

    Parameters
    ----------
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; a new figure (10 x 7.2 in) is made when omitted.
    title : bool
        Write the title above the drawing.

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on (limits -1.5 to 12.6 by 0 to 9, aspect equal, no ticks).
    """
    from matplotlib.patches import Rectangle, Polygon
    from ._util import axes
    fig, ax = axes(ax, figsize=(10.0, 7.2))
    R = lambda x0, y0, x1, y1, **kw: ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, **kw))  # noqa: E731
    oil = dict(fc=_OIL, ec="none", zorder=1)

    # valve body (background) and the tank passages
    R(0.2, 0.4, 12.2, 8.2, fc=_BODY, ec=_TEXT, lw=1.2, zorder=0)
    R(3.9, 2.4, 5.6, 3.5, fc=_TANK, ec="none", zorder=1)          # main outlet to tank
    R(9.95, 7.6, 10.55, 8.2, fc=_TANK, ec="none", zorder=1)      # pilot drain to tank
    R(8.3, 7.25, 10.55, 7.6, fc=_TANK, ec="none", zorder=1)
    R(8.3, 6.9, 8.7, 7.3, fc=_TANK, ec="none", zorder=1)         # from the pilot bore to the drain

    # chamber A: inlet line and the chamber under the main seat
    R(-0.6, 0.9, 4.6, 2.05, **oil)
    # main bore (above the seat): oil around the poppet and chamber B above it
    R(1.5, 2.4, 3.9, 6.4, **oil)
    # chamber C and the pilot seat bore
    R(6.4, 5.6, 8.0, 7.4, **oil)
    R(8.0, 6.25, 11.4, 6.95, fc=_TANK, ec="none", zorder=1)       # pilot spring bore (drained)
    # passages: R1 from A to C, R2 from B to C
    R(4.6, 1.35, 7.4, 1.75, **oil)
    R(7.0, 1.35, 7.4, 5.6, **oil)
    R(3.9, 5.85, 6.4, 6.15, **oil)

    # main seat: a gap of width d_1 in the wall between chamber A and the bore
    R(1.5, 2.05, 2.05, 2.4, fc=_BODY, ec=_TEXT, lw=0.8, zorder=2)
    R(2.95, 2.05, 4.6, 2.4, fc=_BODY, ec=_TEXT, lw=0.8, zorder=2)
    R(0.2, 2.05, 1.5, 2.4, fc=_BODY, ec="none", zorder=2)
    # main poppet (lifted by y): body with a conical tip of half-angle alpha
    lift = 0.28
    ax.add_patch(Polygon([(1.6, 3.35 + lift), (3.4, 3.35 + lift), (3.4, 4.9), (1.6, 4.9),
                          (1.6, 3.35 + lift), (1.6, 3.3 + lift), (2.5, 2.25 + lift), (3.4, 3.3 + lift)],
                         closed=True, fc=_STEEL, ec=_TEXT, lw=1.0, zorder=3))
    R(1.5, 4.9, 1.6, 6.4, fc=_BODY, ec="none", zorder=2)
    R(3.4, 3.5, 3.9, 5.85, fc=_BODY, ec="none", zorder=2)           # sleeve wall to the right
    R(3.4, 6.15, 3.9, 6.4, fc=_BODY, ec="none", zorder=2)
    R(1.5, 3.5, 1.6, 4.9, fc=_BODY, ec="none", zorder=2)
    _spring(ax, (2.15, 4.9), (2.15, 6.4), n=6, width=0.6)
    # pilot seat (a gap of width d_2 in the wall between chamber C and the pilot bore)
    R(8.0, 5.6, 8.3, 6.38, fc=_BODY, ec="none", zorder=2)
    R(8.0, 6.82, 8.3, 7.25, fc=_BODY, ec="none", zorder=2)
    # pilot poppet (opened by x): cone of half-angle beta pointing into the seat
    ax.add_patch(Polygon([(8.42, 6.6), (9.0, 6.3), (9.9, 6.3), (9.9, 6.9), (9.0, 6.9)],
                         closed=True, fc=_STEEL, ec=_TEXT, lw=1.0, zorder=3))
    _spring(ax, (9.9, 6.6), (11.4, 6.6), n=6, width=0.45)
    R(11.4, 6.1, 11.6, 7.1, fc=_STEEL, ec=_TEXT, lw=0.8, zorder=3)  # spring seat / adjustment
    # orifices
    _orifice(ax, (7.2, 3.6), vertical=True)
    _orifice(ax, (5.15, 6.0), vertical=False, size=0.2)

    # flows
    _arrow(ax, (-1.3, 1.45), (0.3, 1.45))
    _arrow(ax, (3.5, 2.75), (5.1, 2.75))
    _arrow(ax, (5.8, 1.55), (6.9, 1.55))
    _arrow(ax, (7.2, 4.3), (7.2, 5.2))
    _arrow(ax, (8.5, 6.95), (8.5, 7.42))
    _arrow(ax, (8.5, 7.42), (10.1, 7.42))
    _arrow(ax, (10.25, 7.6), (10.25, 8.5))
    _arrow(ax, (6.1, 6.0), (4.3, 6.0), both=True)

    # openings (state variables x, y)
    _arrow(ax, (1.05, 2.4), (1.05, 2.4 + lift + 0.35), color=_STATE, lw=1.4, both=True)
    _arrow(ax, (8.3, 5.35), (8.9, 5.35), color=_STATE, lw=1.4, both=True)

    t = dict(color=_TEXT, fontsize=9.5, zorder=7)
    st = dict(color=_STATE, fontsize=11, fontweight="bold", zorder=7)
    ax.text(0.4, 0.55, "chamber A (V_A: valve inlet + the line from the pump)", **t)
    ax.text(1.2, 1.5, "p_s", va="center", **st)
    ax.text(-1.4, 1.0, "Q = Q_p - Q_L\nfrom the pump", ha="left", va="top", fontsize=8.5, color=_TEXT, zorder=7)
    ax.text(1.4, 5.6, "chamber B\n(V_B)", fontsize=8.5, color=_TEXT, zorder=7, ha="right", va="center")
    ax.text(2.75, 5.95, "p_b", **st)
    ax.text(2.6, 5.2, "k_1, y_0", fontsize=8.5, color=_TEXT, zorder=7)
    ax.text(1.8, 4.1, "main\npoppet\nm_1", fontsize=8.5, color="white", zorder=7)
    ax.text(3.05, 1.95, "seat d_1, alpha", fontsize=8, color=_TEXT, zorder=7, va="top")
    ax.text(0.85, 2.75, "y", ha="right", **st)
    ax.text(4.0, 3.05, "Q_y\nto tank T", fontsize=8.5, color=_TEXT, zorder=7, va="bottom")
    ax.text(5.3, 1.9, "R1 (d_r1, C_r1): Q_r1", fontsize=8.5, color=_TEXT, zorder=7, ha="left")
    ax.text(7.55, 3.5, "R1", fontsize=10, color=_TEXT, zorder=7, fontweight="bold")
    ax.text(3.95, 6.75, "R2 (d_r2, l_r2): Q_r2", fontsize=8.5, color=_TEXT, zorder=7)
    ax.text(5.55, 5.35, "R2", fontsize=10, color=_TEXT, zorder=7, fontweight="bold")
    ax.text(6.5, 5.75, "chamber C\n(V_C)", fontsize=8.5, color=_TEXT, zorder=7, va="bottom")
    ax.text(6.55, 6.95, "p_c", **st)
    ax.text(8.35, 5.75, "seat d_2, beta", fontsize=8, color=_TEXT, zorder=7)
    ax.text(9.0, 5.3, "x", va="center", **st)
    ax.annotate("pilot poppet m_2", xy=(9.45, 6.32), xytext=(9.6, 5.2), fontsize=8.5, color=_TEXT, zorder=7,
                arrowprops=dict(arrowstyle="-", color=_TEXT, lw=0.8))
    ax.text(10.3, 6.0, "k_2, x_0", fontsize=8.5, color=_TEXT, zorder=7, va="top")
    ax.text(10.7, 7.75, "Q_x to tank T", fontsize=8.5, color=_TEXT, zorder=7)
    ax.text(8.3, 0.55, "tank T: pressure 0 (gauge)\nshaded blue: oil at system pressure",
            fontsize=8, color=_TEXT, zorder=7)

    ax.set_xlim(-1.5, 12.6)
    ax.set_ylim(0.0, 9.0)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)
    if title:
        ax.set_title("Pilot-operated relief valve: chambers A, B, C, orifices R1, R2 and the states "
                     "p_s, p_b, p_c, y, x (schematic, not to scale)", fontsize=10)
    return ax


def write_valve_schematic(path=SCHEMATIC_FILE, *, dpi=130):
    """Draw the schematic and write it atomically to ``path`` (PNG; permissions from the umask).

    Parameters
    ----------
    path : str or os.PathLike
        Output file, default ``valve_schematic.png`` (the README shows ``figures/valve_schematic.png``).
    dpi : int
        Resolution [dots per inch].

    Returns
    -------
    str
        The path written.
    """
    import os
    from ..export import atomic_path
    from ._util import close
    ax = plot_valve_schematic()
    fig = ax.figure
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        close(fig)
    return os.fspath(path)
