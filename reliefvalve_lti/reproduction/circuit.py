"""Report section "circuit": the valve in its circuit.

The paper's 1.5 L inlet volume (Table 3, V_A) is taken as a rigid line of equal volume in a
16 mm bore (:data:`BORE`) between an ideal-flow pump and a small inlet chamber of the valve
(:data:`CHAMBER`, which becomes V_A).  The section computes, with both stability routes
(:mod:`reliefvalve_lti.circuit_stability`): the verdict with and without R2, a stability map
line length x d_r2 at the operating flow (original valve) with the contrast valve along the
line length, the Nyquist plot of the minor loop, the convergence of the modal line model, and
the pump-ripple spectra of the two valves next to the paper's measured 0.39 / 1.64 MPa.  Every
statement below is generated from the computed numbers.
"""
from __future__ import annotations

import numpy as np

from . import Section
from ..circuit import Circuit
from ..circuit_stability import circuit_stability
from ..lti import damping_ratio
from ..line import DEFAULT_BAND, DEFAULT_TOL, modal_errors
from ..linear_model import poles
from ..parameters import ValveParameters
from ..ripple import PumpRipple, pressure_ripple
from ..units import to_lpm, to_mm, to_mpa

BORE = 16e-3
"""Bore of the inlet line [m] (7.5 m/s mean velocity at 90 L/min)."""

CHAMBER = 100e-6
"""The valve's own inlet chamber, used as V_A with a circuit [m^3] (the valve's cavity and manifold
bores; stated, not taken from the paper).  The verdict table also gives :data:`SMALL_CHAMBER`."""

SMALL_CHAMBER = 20e-6
"""A smaller inlet chamber shown next to :data:`CHAMBER` in the verdict table [m^3]."""

MAP_LENGTHS = np.geomspace(0.3, 10.0, 30)
"""Line lengths of the map [m]."""

MAP_DR2 = np.linspace(0.3e-3, 2.0e-3, 24)
"""Orifice diameters of the map [m]."""

PAPER_FLUCTUATION = {"original": 0.39e6, "contrast": 1.64e6}
"""Measured pressure fluctuation with and without R2 (Sect. 5) [Pa]."""

_WORD = {True: "stable", False: "unstable", None: "no verdict"}


def _least(pl):
    return np.nanmin(np.where(np.isnan(pl), np.inf, damping_ratio(pl)), axis=-1)


def ranges_text(x, mask, *, unit: str = "m", scale: float = 1.0) -> str:
    """Contiguous ranges of ``x`` where ``mask`` holds, as text: ``x * scale`` in ``unit``
    (``"0.3-1.2 m, 5 m"``; ``"nowhere"`` for none)."""
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if start is not None and (not m or i == len(mask) - 1):
            end = i if m else i - 1
            out.append(f"{x[start] * scale:.3g}-{x[end] * scale:.3g} {unit}" if end > start
                       else f"{x[start] * scale:.3g} {unit}")
            start = None
    return ", ".join(out) if out else "nowhere"


def build(ctx) -> Section:
    from ..plotting.circuit import plot_circuit_map, plot_damping_vs_length, plot_ripple
    from ..plotting.frequency import panel_axes
    p0, flow = ctx.params, ctx.flow
    V_line = p0.V_A
    p = p0.replace(V_A=CHAMBER)
    c = Circuit.equal_volume(V_line, line_diameter=BORE)
    L = float(c.line_length)
    res = {m: circuit_stability(p, circuit=c, flow=flow, model=m) for m in ("original", "contrast")}
    lumped = {m: float(np.min(damping_ratio(poles(p0, flow=flow, model=m)))) for m in ("original", "contrast")}
    Re = float(c.reynolds_number(p, flow=flow))
    body = [f"The paper's inlet volume V_A = {V_line * 1e3:.4g} L (Table 3) is taken as a rigid line of the same "
            f"volume, {L:.3g} m of {to_mm(BORE):.3g} mm bore (wave speed {float(c.wave_speed(p)):.4g} m/s, "
            f"Re = {Re:.3g} at {to_lpm(flow):.4g} L/min: turbulent, so the line model carries the linearised "
            f"Blasius friction on top of the laminar frequency-dependent friction), fed by an ideal-flow pump and "
            f"feeding the valve's own inlet chamber, which becomes V_A: {CHAMBER * 1e6:.3g} mL in the rest of this "
            f"section, {SMALL_CHAMBER * 1e6:.3g} mL for comparison (both this toolkit's choice). With the lumped "
            f"{V_line * 1e3:.4g} L the least damping ratio is {lumped['original']:.4f} (original) and "
            f"{lumped['contrast']:.4f} (contrast).", ""]
    body += ["| valve | V_A | chamber alone (no line) | with the line: eigenvalues | Nyquist | RHP poles (eig / N + P) "
             "| least damping | critical mode | kind | minor-loop GM / PM |", "|---|---|---|---|---|---|---|---|---|---|"]
    for va in (CHAMBER, SMALL_CHAMBER):
        pv = p0.replace(V_A=va)
        rr = res if va == CHAMBER else {m: circuit_stability(pv, circuit=c, flow=flow, model=m)
                                       for m in ("original", "contrast")}
        for m, r in rr.items():
            ch = float(np.min(damping_ratio(poles(pv, flow=flow, model=m))))
            n_eig = int(np.sum(r.poles.real > 0))
            body.append(f"| {m} | {va * 1e6:.3g} mL | {_WORD[ch > 0]} ({ch:.4f}) | {_WORD[r.stable_eigen]} "
                        f"| {_WORD[r.stable_nyquist]} | {n_eig} / {r.nyquist.closed_loop_rhp} | {r.least_damping:.4f} "
                        f"| {r.critical_frequency:.5g} rad/s | {r.critical_kind} ({100 * r.line_share:.0f} % line "
                        f"states) | {r.gain_margin:.3g} / {r.phase_margin:.3g} deg |")
    agree = all(r.agree for r in res.values())
    ro, rc = res["original"], res["contrast"]
    body += ["", f"With the line, the original valve (with R2) is **{_WORD[ro.stable_eigen]}** and the contrast "
             f"valve (without R2) is **{_WORD[rc.stable_eigen]}**; the eigenvalue and Nyquist routes "
             f"{'agree' if agree else 'DISAGREE'} for both. The critical mode of the original valve lies at "
             f"{ro.critical_frequency:.4g} rad/s ({ro.critical_kind}; dominant states "
             + ", ".join(f"{n} {100 * v:.0f} %" for n, v in ro.dominant_states[:3]) + "). "
             f"The coupled model has {ro.line_order} line modes ({7 + 2 * ro.line_order} states in all), chosen so "
             f"that the line's port admittance is within {ro.line_error:.3g} (target {DEFAULT_TOL:g}) of the exact "
             f"one, relative to A/(rho c), up to {DEFAULT_BAND:.3g} rad/s.", ""]
    # Nyquist figure --------------------------------------------------------------------------------------
    fig, axes = panel_axes(2, figsize=(11.0, 5.2))
    ro.plot(ax=axes[0])
    rc.plot(ax=axes[1])
    ctx.save_figure(fig, "circuit_nyquist.png")
    vo = ro.nyquist
    body += [f"Nyquist route (minor-loop gain L = Z_valve Y_line on the exact line): original valve N = "
             f"{vo.encirclements} clockwise encirclements of -1, P = {vo.open_loop_rhp} open-loop right-half-plane "
             f"poles (valve {vo.valve_rhp}, line {vo.line_rhp}), so Z = {vo.closed_loop_rhp}; contrast valve N = "
             f"{rc.nyquist.encirclements}, P = {rc.nyquist.open_loop_rhp}, Z = {rc.nyquist.closed_loop_rhp}.", "",
             "![minor-loop Nyquist plots](circuit_nyquist.png)", ""]
    # map ---------------------------------------------------------------------------------------------------
    b = ValveParameters.batch(p, d_r2=MAP_DR2[:, None])
    cm = Circuit(line_length=MAP_LENGTHS, line_diameter=BORE)
    z_o = _least(poles(b, flow=flow, circuit=cm))
    z_c = _least(poles(p, flow=flow, model="contrast", circuit=cm))
    fig, axes = panel_axes(2, figsize=(11.5, 4.6), width_ratios=(1.25, 1.0))
    plot_circuit_map(MAP_LENGTHS, MAP_DR2, z_o, ax=axes[0], title=f"original valve, V_A = {CHAMBER * 1e6:.3g} mL")
    plot_damping_vs_length(MAP_LENGTHS, z_c, ax=axes[1], label="contrast (no R2)", color="C3")
    i08 = int(np.argmin(np.abs(MAP_DR2 - 0.8e-3)))
    plot_damping_vs_length(MAP_LENGTHS, z_o[i08], ax=axes[1], label=f"original, d_r2 = {to_mm(MAP_DR2[i08]):.2g} mm",
                           color="C0")
    axes[1].set_title(f"least damping against the line length, {to_lpm(flow):.4g} L/min", fontsize=10)
    fig.get_layout_engine().set(wspace=0.08)     # the map's colour-bar label clear of the right panel's axis label
    ctx.save_figure(fig, "circuit_stability_map.png")
    stable_o = z_o > 0
    helps = np.any(stable_o, axis=0) & ~(z_c > 0)
    body += [f"Stability map, line length {MAP_LENGTHS[0]:.2g}-{MAP_LENGTHS[-1]:.3g} m x d_r2 "
             f"{to_mm(MAP_DR2[0]):.2g}-{to_mm(MAP_DR2[-1]):.2g} mm at {to_lpm(flow):.4g} L/min (eigenvalue route): "
             f"the original valve is stable at {int(stable_o.sum())} of {stable_o.size} points; the contrast valve "
             f"is stable for line lengths {ranges_text(MAP_LENGTHS, z_c > 0)}; some d_r2 makes the original valve stable "
             f"where the contrast valve is not at {int(helps.sum())} of {len(MAP_LENGTHS)} line lengths "
             f"({ranges_text(MAP_LENGTHS, helps)}). Least damping ratio over the map: "
             f"{np.min(z_o):.4f} to {np.max(z_o):.4f}"
             + (f"; where the valve is stable it is {np.min(z_o[stable_o]):.4f} to {np.max(z_o[stable_o]):.4f}"
                if np.any(stable_o) else "") + ".", "",
             "![circuit stability map](circuit_stability_map.png)", ""]
    # modal convergence -------------------------------------------------------------------------------------
    orders, err = modal_errors(p, circuit=c, flow=flow, max_order=120)
    show = [n for n in (10, 20, 30, 40, 60, 80, 120) if n <= len(err)]
    body += [f"Modal line model of the {L:.3g} m line: error of the port admittance up to {DEFAULT_BAND:.3g} rad/s "
             "(relative to A/(rho c)) against the number of modes:", "",
             "| modes | " + " | ".join(str(n) for n in show) + " |", "|---|" + "---|" * len(show),
             "| error | " + " | ".join(f"{err[n - 1]:.3g}" for n in show) + " |", "",
             f"It falls with the order and levels off at {err[-1]:.2g}: the low-frequency viscous part of the "
             "dissipative line, which no wave mode carries.", ""]
    # ripple ------------------------------------------------------------------------------------------------
    pump = PumpRipple(mean_flow=flow)
    sp = {m: pressure_ripple(p, pump=pump, circuit=c, flow=flow, model=m) for m in ("original", "contrast")}
    sp_l = {m: pressure_ripple(p0, pump=pump, flow=flow, model=m) for m in ("original", "contrast")}
    fig, ax = panel_axes(1, figsize=(7.0, 4.4))
    ax = ax if not hasattr(ax, "__len__") else ax[0]
    plot_ripple([sp["original"], sp["contrast"], sp_l["original"]], ax=ax,
                labels=["original, line", "contrast, line", "original, lumped 1.5 L"])
    ctx.save_figure(ax.figure, "circuit_ripple.png")
    unstable = [m for m, r in res.items() if not r.stable_eigen]
    body += [f"Pump ripple: a {pump.pistons}-piston axial piston pump at {pump.speed * 60:.0f} rpm "
             f"({pump.displacement * 1e6:.3g} cm^3/rev, kinematic flow ripple {100 * pump.peak_to_peak() / pump.mean_flow:.2f} % "
             f"peak to peak, fundamental {pump.fundamental_hz:.4g} Hz). Inlet pressure ripple through the line, "
             f"peak to peak: original {to_mpa(sp['original'].peak_to_peak):.3g} MPa, contrast "
             f"{to_mpa(sp['contrast'].peak_to_peak):.3g} MPa (lumped 1.5 L, no line: "
             f"{to_mpa(sp_l['original'].peak_to_peak):.3g} / {to_mpa(sp_l['contrast'].peak_to_peak):.3g} MPa); the paper "
             f"measured {to_mpa(PAPER_FLUCTUATION['original']):.3g} MPa with R2 and "
             f"{to_mpa(PAPER_FLUCTUATION['contrast']):.3g} MPa without."
             + ("" if not unstable else
                f" The forced response is not what a test rig would show for the {' and '.join(unstable)} valve: "
                f"{'it is' if len(unstable) == 1 else 'they are'} unstable in this circuit, so "
                f"{'its' if len(unstable) == 1 else 'their'} fluctuation is a self-excited limit cycle whose size "
                "the linear model cannot give."), "", "![pump ripple spectra](circuit_ripple.png)", ""]
    return Section("circuit", "The valve in its circuit", "\n".join(body),
                   figures=["circuit_nyquist.png", "circuit_stability_map.png", "circuit_ripple.png"])
