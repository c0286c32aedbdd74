"""Static pressure-flow characteristic."""
from __future__ import annotations

from ..units import to_lpm, to_mpa
from ._util import axes


def plot_static_characteristic(char, ax=None, label="static, Eqs. (1)-(7)", mark_cracking=True, **kw):
    """p_s [MPa] against flow [L/min] of a :class:`~reliefvalve_lti.steady_state.StaticCharacteristic`.

    Returns the line drawn."""
    fig, ax = axes(ax)
    (line,) = ax.plot(to_lpm(char.flow), to_mpa(char.p_s), label=label, **kw)
    if mark_cracking:
        c = char.cracking
        ax.axhline(to_mpa(c.pilot), color="0.6", lw=0.8, ls=":")
        ax.annotate(f"pilot cracking {to_mpa(c.pilot):.2f} MPa", (ax.get_xlim()[1], to_mpa(c.pilot)),
                    xytext=(-4, 3), textcoords="offset points", ha="right", va="bottom", fontsize=8,
                    color="0.35")      # above its line, inside the axes
        ax.plot([to_lpm(c.main_flow)], [to_mpa(c.main)], "o", color=line.get_color(), ms=4)
        ax.annotate(f"main opens: {to_lpm(c.main_flow):.2f} L/min, {to_mpa(c.main):.2f} MPa",
                    (to_lpm(c.main_flow), to_mpa(c.main)), xytext=(8, 6), textcoords="offset points",
                    fontsize=8)
    ax.set_xlabel("flow $Q_p - Q_L$ [L/min]")
    ax.set_ylabel("inlet pressure $p_s$ [MPa]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)     # p_s rises with the flow: the upper left stays free
    return line
