"""Static pressure-flow characteristic."""
from __future__ import annotations

import numpy as np

from ._util import axes

L_PER_MIN = 60e3


def plot_static_characteristic(char, ax=None, label="static, Eqs. (1)-(7)", mark_cracking=True, **kw):
    """p_s [MPa] against flow [L/min] of a :class:`~reliefvalve_lti.steady_state.StaticCharacteristic`.

    Returns the line drawn."""
    fig, ax = axes(ax)
    (line,) = ax.plot(char.flow * L_PER_MIN, char.p_s / 1e6, label=label, **kw)
    if mark_cracking:
        c = char.cracking
        ax.axhline(c.pilot / 1e6, color="0.6", lw=0.8, ls=":")
        ax.annotate(f"pilot cracking {c.pilot / 1e6:.2f} MPa", (ax.get_xlim()[1], c.pilot / 1e6),
                    xytext=(-4, -12), textcoords="offset points", ha="right", fontsize=8, color="0.35")
        ax.plot([c.main_flow * L_PER_MIN], [c.main / 1e6], "o", color=line.get_color(), ms=4)
        ax.annotate(f"main opens: {c.main_flow * L_PER_MIN:.2f} L/min, {c.main / 1e6:.2f} MPa",
                    (c.main_flow * L_PER_MIN, c.main / 1e6), xytext=(8, 6), textcoords="offset points",
                    fontsize=8)
    ax.set_xlabel("flow $Q_p - Q_L$ [L/min]")
    ax.set_ylabel("inlet pressure $p_s$ [MPa]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return line
