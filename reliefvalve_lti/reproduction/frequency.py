"""Report section "frequency": block diagrams, loops, Bode plots (Figs. 7, 8, 11, 12),
margins and the three qualities, normalisation (Figs. 9, 10), Conditions I/II,
pole-zero maps and the d_r2 locus.

The figure makers (``make_fig07`` ...) return ``(figure, data)`` so the tests can
read the plotted lines back and compare them with the computed responses.
"""
from __future__ import annotations

import numpy as np

from . import Section, Verdict
from ..block_diagram import block_diagram
from ..linear_model import MODELS, state_space
from ..locus import parameter_locus
from ..loops import (LOOP_NAMES, APPROXIMATIONS, loop_transfer_functions, approximate_loops,
                     approximation_errors, assumption_checks, bode_data)
from ..margins import stability_analysis, transmission_zeros, NOISE_BAND
from ..normalisation import (classify, dr2_ranges, dr2_for_ratio, normalisation_curves, normalisation_roots,
                             symbolic_check, DR2_BRACKET)
from ..parameters import resolve_params
from ..steady_state import operating_point, resolve_flow
from ..units import to_lpm, to_mm

NEEDS = {"normalisation_symbolic": "core"}
"""Results of other sections this one uses (``ctx.cache`` key: section): the sympy proof of
Eqs. (40)-(41) (:func:`reliefvalve_lti.normalisation.symbolic_check`, computed by this section
when built alone)."""

BODE_OMEGA = np.logspace(0, 6, 1500)
"""Frequency grid of the Bode figures [rad/s]."""

ACCEPT_DB, ACCEPT_DEG = 1.0, 10.0
"""An approximate form is said to reproduce its exact loop when it stays within 1 dB and 10 deg
over the operating band (1 rad/s to ten times the loop's highest gain crossover)."""

PAPER_DR2 = (0.8e-3, 1.0e-3, 1.2e-3, 1.6e-3)
"""Orifice diameters of Figs. 18-21 [m]."""

_STYLES = {"original (with R2), exact": dict(color="C0", lw=1.8),
           "contrast (no R2), exact": dict(color="C3", lw=1.8, ls="--")}


def _mm(d):
    return f"{to_mm(d):.3g} mm"


def condition_dr2(params=None, *, flow=None, ranges=None) -> dict:
    """Orifice diameters used for Figs. 11 and 12 [m], chosen inside the exact Condition ranges.

    Condition I: 1.6 mm (the paper's largest orifice, Fig. 18) when it lies in the
    Condition I range, else 1.5 times the range's lower end; Condition II: 0.75 times
    the upper end of the Condition II range.
    """
    p = resolve_params(params)
    q = resolve_flow(p, flow)
    r = ranges if ranges is not None else dr2_ranges(p, flow=q)
    th = r.thresholds
    if np.isfinite(r.condition_I_min):
        d1 = 1.6e-3 if r.condition_I_min <= 1.6e-3 else 1.5 * r.condition_I_min
    else:  # Condition I holds nowhere at this tolerance: show the large-orifice regime
        d1 = float(dr2_for_ratio(p, ratio=10.0 * th.printed_I_min, flow=q, bracket=DR2_BRACKET)[0])
    if np.isfinite(r.condition_II_max) and r.condition_II_max > 0:
        d2 = 0.75 * r.condition_II_max
    else:  # Condition II holds nowhere at this tolerance: show the small-orifice regime
        d2 = float(dr2_for_ratio(p, ratio=0.05, flow=q, bracket=DR2_BRACKET)[0])
    return {"I": float(d1), "II": float(d2)}


def _range_I(th, r):
    if np.isfinite(th.condition_I_min) and np.isfinite(r.condition_I_min):
        return f">= {th.condition_I_min:.3g} (d_r2 >= {_mm(r.condition_I_min)})"
    if np.isfinite(th.condition_I_min):
        return f">= {th.condition_I_min:.3g} (outside 0.01 to 20 mm)"
    return f"nowhere (within {100 * th.tolerance:.0f} %)"


def _range_II(th, r):
    if th.condition_II_max > 0 and np.isfinite(r.condition_II_max):
        return f"<= {th.condition_II_max:.3g} (d_r2 <= {_mm(r.condition_II_max)})"
    if th.condition_II_max > 0:
        return f"<= {th.condition_II_max:.3g} (outside 0.01 to 20 mm)"
    return f"nowhere (within {100 * th.tolerance:.0f} %)"


def _bode_main(p, op, title, approx_key=None):
    L = loop_transfer_functions(p, op=op)
    systems = {"original (with R2), exact": L["main-original"], "contrast (no R2), exact": L["main-contrast"]}
    styles = dict(_STYLES)
    if approx_key:
        lab = f"original, {APPROXIMATIONS[approx_key][1]}"
        systems[lab] = approximate_loops(p, op=op)[approx_key]
        styles[lab] = dict(color="k", lw=1.0, ls=":")
    return bode_data(systems, BODE_OMEGA, title=title, styles=styles)


def make_fig07(params=None, *, flow=None):
    """Fig. 7: G_pilot-o vs G_pilot-c (exact Eqs. 28, 31) and Eq. (29); ``flow`` [m^3/s]."""
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    from ..plotting.frequency import plot_bode, bode_axes
    op = operating_point(params, flow=flow)
    L = loop_transfer_functions(params, op=op)
    systems = {"original (with R2), exact": L["pilot-original"], "contrast (no R2), exact": L["pilot-contrast"],
               "original, Eq. (29) with omega_a of Eq. (30)": approximate_loops(params, op=op)["eq29"]}
    styles = dict(_STYLES)
    styles["original, Eq. (29) with omega_a of Eq. (30)"] = dict(color="k", lw=1.0, ls=":")
    data = bode_data(systems, BODE_OMEGA, styles=styles,
                     title=f"Fig. 7: pilot loops G_pilot-o (Eq. 28) and G_pilot-c (Eq. 31)\nd_r2 = {_mm(params.d_r2)}, "
                           f"{to_lpm(flow):.4g} L/min")
    fig, ax = bode_axes()
    plot_bode(data, ax=ax)
    return fig, data


def make_fig08(params=None, *, flow=None):
    """Fig. 8: G_main-o vs G_main-c (exact Eqs. 32, 34) at the given parameters; ``flow`` [m^3/s]."""
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    from ..plotting.frequency import plot_bode, bode_axes
    op = operating_point(params, flow=flow)
    data = _bode_main(params, op, f"Fig. 8: main loops G_main-o (Eq. 32) and G_main-c (Eq. 34)\n"
                                  f"d_r2 = {_mm(params.d_r2)}, {to_lpm(flow):.4g} L/min")
    fig, ax = bode_axes()
    plot_bode(data, ax=ax)
    return fig, data


def make_fig_condition(params=None, *, flow=None, condition: str, d_r2: float):
    """Fig. 11 (Condition I, with Eq. 45) or Fig. 12 (Condition II, with Eq. 49) at ``d_r2`` [m]; ``flow`` [m^3/s]."""
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    from ..plotting.frequency import plot_bode, bode_axes
    p = params.replace(d_r2=d_r2)
    op = operating_point(p, flow=flow)
    ratio = float(normalisation_roots(p, op=op).ratio)
    key = "eq45" if condition == "I" else "eq49"
    fig_no = 11 if condition == "I" else 12
    data = _bode_main(p, op, f"Fig. {fig_no}: main loops G_main-o and G_main-c under Condition {condition}\n"
                             f"d_r2 = {_mm(d_r2)}, omega_c/omega_1 = {ratio:.3g}, {to_lpm(flow):.4g} L/min",
                      approx_key=key)
    fig, ax = bode_axes()
    plot_bode(data, ax=ax)
    return fig, data


def make_fig_normalisation(params=None, *, flow=None, which: str = "alpha", designs=None, curves=None):
    """Fig. 9 (``which="alpha"``) or Fig. 10 (``"beta"``) with the exact roots overlaid; ``flow`` [m^3/s].

    ``curves``: the :func:`~reliefvalve_lti.normalisation.normalisation_curves` of ``params`` at
    ``flow`` with ``designs`` when already computed (both figures draw the same curves)."""
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    from ..plotting.frequency import single_axes
    if curves is None:
        curves = normalisation_curves(params, flow=flow, designs=designs)
    fig, ax = single_axes(figsize=(6.8, 5.0))
    curves.plot(ax=ax, which=which)
    return fig, curves


def make_pole_map(params=None, *, flow=None):
    """Poles of both full models and the zeros of p_s/Q, at the operating point; ``flow`` [m^3/s]."""
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    from ..plotting.frequency import plot_pole_zero_map, panel_axes
    systems = {}
    for m, label in (("original", "original (with R2)"), ("contrast", "contrast (no R2)")):
        sys = state_space(params, flow=flow, model=m)[0, 0]
        systems[label] = (np.linalg.eigvals(sys.A), transmission_zeros(sys))
    fig, ax = panel_axes(2, (11.0, 4.8), (1.25, 1.0))
    plot_pole_zero_map(systems, ax=ax)
    fig.suptitle(f"Full coupled linear models at {to_lpm(flow):.4g} L/min, d_r2 = {_mm(params.d_r2)}")
    return fig, systems


def make_locus(params=None, *, flow=None, values=None, marks=None):
    """Poles of the full original model as d_r2 varies (each point at its own operating point),
    and the least damping ratio along the sweep, with the contrast valve as reference; ``flow``
    [m^3/s], ``values`` of d_r2 [m]."""
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    from ..margins import min_damping
    from ..plotting.frequency import plot_locus_damping, panel_axes
    vals = np.geomspace(0.1e-3, 2.0e-3, 400) if values is None else values
    loc = parameter_locus(params, name="d_r2", values=vals, flow=flow)
    fig, ax = panel_axes(2, (13.0, 5.2), (1.3, 1.0))
    mk = [d for d in (marks if marks is not None else PAPER_DR2) if loc.values[0] <= d <= loc.values[-1]]
    drawn = loc.plot(ax=ax[0], marks=mk)
    for b in loc.stability_boundaries():
        ax[0].annotate(f"stability boundary: d_r2 = {to_mm(b['value']):.3f} mm\n({b['frequency']:.4g} rad/s on the "
                       f"imaginary axis)", (0, b["frequency"]), xytext=(-190, 30), textcoords="offset points",
                       fontsize=7, arrowprops=dict(arrowstyle="->", lw=0.7))
    ref = {"contrast valve (no R2)": min_damping(params, flow=flow, model="contrast")}
    drawn.update(plot_locus_damping(loc, ax=ax[1], references=ref, marks=mk))
    fig.suptitle(f"Parameter locus of d_r2 at {to_lpm(flow):.4g} L/min (each point at its own operating point)")
    return fig, loc, drawn


def matched_relative_difference(a, b) -> float:
    """Largest relative difference between two sets of complex numbers paired by a
    minimum-cost assignment (inf if the counts differ)."""
    from scipy.optimize import linear_sum_assignment
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    if a.shape != b.shape:
        return float("inf")
    if a.size == 0:
        return 0.0
    cost = np.abs(a[:, None] - b[None, :]) / np.abs(b)[None, :]
    i, j = linear_sum_assignment(cost)
    return float(np.max(cost[i, j]))


def _fmt_list(vals, fmt="{:.4g}"):
    vals = list(vals)
    return ", ".join(fmt.format(v) for v in vals) if vals else "none"


def build(ctx) -> Section:
    p, flow = ctx.params, ctx.flow
    op = ctx.cache.get("op_rated") if ctx.is_table3 and ctx.cache.get("op_rated") is not None else None
    op = op if op is not None and abs(float(op.flow) - flow) <= 1e-12 else operating_point(p, flow=flow)
    body, verdicts, readme = [], [], []
    sa = stability_analysis(p, op=op)
    ctx.cache["stability_analysis"] = sa

    # -- three routes ---------------------------------------------------------------------------------
    w = BODE_OMEGA
    L = loop_transfer_functions(p, op=op)
    rows = []
    for m in MODELS:
        bd = block_diagram(p, model=m, op=op)
        ss = state_space(p, model=m, op=op)[0, 0]
        cl = bd.closed_loop("p_s")
        a, b = np.asarray(cl(1j * w)).ravel(), np.asarray(ss(1j * w)).ravel()
        pa, pb = cl.poles(), np.linalg.eigvals(ss.A)
        za, zb = transmission_zeros(cl), transmission_zeros(ss)
        loops = [n for n in LOOP_NAMES if n.endswith(m)]
        lerr = max(float(np.max(np.abs(np.asarray(bd.open_loop(n)(1j * w)).ravel() - L[n](1j * w).ravel())
                                / np.abs(L[n](1j * w).ravel()))) for n in loops)
        rows.append(f"| {m} | {len(bd.blocks)} | {float(np.max(np.abs(a - b) / np.abs(b))):.1e} | "
                    f"{matched_relative_difference(pa, pb):.1e} | {matched_relative_difference(za, zb):.1e} | "
                    f"{lerr:.1e} |")
    body += ["### Block diagrams (Figs. 5, 6) and three routes to one model", "",
             "The block diagrams are reconstructed from Eqs. (19)-(27) as `control.interconnect` systems "
             "(`reliefvalve_lti.block_diagram`): first-order inertial elements for chambers A, B (with R2) and C, "
             "mass-spring elements for the poppets, joined by named signals. Largest relative differences over "
             "1 to 1e6 rad/s:", "",
             "| valve | blocks | p_s/Q: diagram vs state space | poles | zeros (balanced) | loops: diagram vs symbolic |",
             "|---|---|---|---|---|---|"] + rows + [
             "", "The zeros are computed on a balanced realisation: python-control's `zeros()` on the raw state "
             "space (states in Pa, m and m/s) returns spurious right-half-plane zeros.", ""]

    # -- loops --------------------------------------------------------------------------------------------
    body += ["### Loop transfer functions (Eqs. 28-34), each closed on its own", "",
             "| loop | equation | L(0) | gain crossovers [rad/s] | phase margins [deg] | phase crossovers [rad/s] "
             "| gain margins [dB] | closed loop | stability (min damping) | rapidity (bandwidth) [rad/s] "
             "| immunity [dB] |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, la in sa.loops.items():
        mr, q = la.margins, la.qualities
        body.append(f"| {name} | {la.equation} | {la.dc_gain:.4g} | {_fmt_list(mr.gain_crossovers)} | "
                    f"{_fmt_list(mr.phase_margins, '{:.1f}')} | {_fmt_list(mr.phase_crossovers)} | "
                    f"{_fmt_list(mr.gain_margins_db, '{:.1f}')} | "
                    f"{'stable' if la.closed_loop_stable else 'UNSTABLE'} | {q.stability:.4f} | {q.rapidity:.4g} | "
                    f"{q.immunity:.2f} |")
    body += ["", f"Stability = smallest damping ratio of the closed-loop poles; rapidity = closed-loop half-power (-3 dB) "
             f"bandwidth; immunity = attenuation of the closed loop relative to DC over "
             f"{NOISE_BAND[0]:.0e} to {NOISE_BAND[1]:.0e} rad/s (definitions in `reliefvalve_lti.margins`).", ""]
    fig, d7 = make_fig07(p, flow=flow)
    n7 = ctx.save_figure(fig, "fig07_bode_pilot.png")
    fig, d8 = make_fig08(p, flow=flow)
    n8 = ctx.save_figure(fig, "fig08_bode_main.png")
    body += [f"![Fig. 7]({n7})", "", f"![Fig. 8]({n8})", ""]

    # -- assumptions and approximations ----------------------------------------------------------------------
    checks = assumption_checks(p, op=op)
    body += ["### The text's assumptions, as numbers", "", "| assumption | where | ratio | value | holds (>= 10) | detail |",
             "|---|---|---|---|---|---|"]
    for c in checks.values():
        body.append(f"| {c.statement} | {c.where} | {c.quantity} | {c.value:.4g} | {'yes' if c.holds else 'no'} | "
                    f"{c.detail} |")
    wgc_max = {n: (float(np.max(la.margins.gain_crossovers)) if la.margins.gain_crossovers.size else 1e3)
               for n, la in sa.loops.items()}
    ranges = dr2_ranges(p, flow=flow)
    ctx.cache["dr2_ranges"] = ranges
    dsel = condition_dr2(p, flow=flow, ranges=ranges)
    err_rows, approx_err, vs35 = [], {}, {}
    for key, (loop, text) in APPROXIMATIONS.items():
        band_op = (1.0, 10 * wgc_max[loop])
        e_full = approximation_errors(p, op=op, keys=[key])[key]
        e_op = approximation_errors(p, op=op, band=band_op, keys=[key])[key]
        where = "Table 3" if ctx.is_table3 else "this design"
        err_rows.append((key, text, where, p.d_r2, e_op, e_full))
        cond = {"eq45": "I", "eq49": "II"}.get(key)
        if cond:
            pc = p.replace(d_r2=dsel[cond])
            opc = operating_point(pc, flow=flow)
            lc = loop_transfer_functions(pc, op=opc)[loop]
            from ..margins import all_margins
            wg = all_margins(lc).gain_crossovers
            bc = (1.0, 10 * float(np.max(wg)) if wg.size else 1e4)
            ec_op = approximation_errors(pc, op=opc, band=bc, keys=[key])[key]
            ec_full = approximation_errors(pc, op=opc, keys=[key])[key]
            err_rows.append((key, text, f"Condition {cond}", dsel[cond], ec_op, ec_full))
            vs35[key] = approximation_errors(pc, op=opc, band=bc, keys=[key], reference="eq35")[key]
            approx_err[key] = ec_op
        else:
            approx_err[key] = e_op
    body += ["", "### Approximate forms against the exact loops", "",
             f"Operating band: 1 rad/s to ten times the loop's highest gain crossover; full band: 1 to 1e6 rad/s. "
             f"An approximation is counted as reproducing its loop within {ACCEPT_DB:g} dB and {ACCEPT_DEG:g} deg over "
             f"the operating band.", "",
             "| form | evaluated at | d_r2 | operating band [rad/s] | max error [dB] (at rad/s) | max error [deg] "
             "(at rad/s) | full band: max [dB] / [deg] |", "|---|---|---|---|---|---|---|"]
    for key, text, where, d, eo, ef in err_rows:
        body.append(f"| {text} | {where} | {_mm(d)} | {eo.band[0]:.3g} to {eo.band[1]:.3g} | {eo.max_db:.2f} "
                    f"({eo.omega_max_db:.4g}) | {eo.max_deg:.1f} ({eo.omega_max_deg:.4g}) | {ef.max_db:.2f} / "
                    f"{ef.max_deg:.1f} |")
    body += ["", "Against the Eq. (35) form instead (isolating the Condition factorisation from the neglect of "
             "zeta_1), at the Condition's own d_r2 and operating band: " + "; ".join(
                 f"{APPROXIMATIONS[k][1]}: {e.max_db:.2f} dB, {e.max_deg:.1f} deg" for k, e in vs35.items()) + ".", ""]
    c_vbvc, c_w47, c_kh, c_w7, c_z1 = (checks[k] for k in ("VB_VC", "w4_w7", "Kh1_Km1", "w7_high", "zeta1"))
    e29 = approx_err["eq29"]
    ok29 = e29.max_db <= ACCEPT_DB and e29.max_deg <= ACCEPT_DEG
    verdicts.append(Verdict("Eq. (29) assumptions", "V_B >> V_C, omega_4 >> omega_7",
                            f"V_B/V_C = {c_vbvc.value:.3g}, omega_4/omega_7 = {c_w47.value:.3g}",
                            "reproduced" if c_vbvc.holds and c_w47.holds else "differs",
                            f"{checks['w4_w7'].detail}: omega_4 lies below omega_7, not far above it"
                            if not c_w47.holds else ""))
    verdicts.append(Verdict("Eq. (29) approximates Eq. (28)", "approximation (Sec. 4.2)",
                            f"{e29.max_db:.2f} dB, {e29.max_deg:.1f} deg up to {e29.band[1]:.3g} rad/s",
                            "reproduced" if ok29 else "differs",
                            "" if ok29 else f"largest errors at {e29.omega_max_db:.4g} / {e29.omega_max_deg:.4g} rad/s"))
    verdicts.append(Verdict("K_h1 >> K_m1", "assumed (Sec. 4.3.1)", f"K_h1/K_m1 = {c_kh.value:.4g}",
                            "reproduced" if c_kh.holds else "differs", ""))
    verdicts.append(Verdict("omega_7 is high", "assumed (Secs. 4.2, 4.3.3)", f"omega_7/omega_gc = {c_w7.value:.3g}",
                            "reproduced" if c_w7.holds else "differs", c_w7.detail))
    e35 = approx_err["eq35"]
    verdicts.append(Verdict("Eq. (35): minor effect of zeta_1", "neglected",
                            f"kept/neglected s-coefficients = {c_z1.value:.3g}; Eq. (35) off by {e35.max_db:.2f} dB",
                            "reproduced" if c_z1.holds else "differs", c_z1.detail))

    # -- normalisation -------------------------------------------------------------------------------------------
    cls = classify(p, flow=flow, op=op)
    roots, full = cls.roots, normalisation_roots(p, op=op, include_zeta1=True)
    th = cls.thresholds
    symb = ctx.cache.get("normalisation_symbolic") or symbolic_check()
    apx = roots.approximations()
    body += ["", "### Normalisation (Eqs. 35-41) and Conditions I/II", "",
             f"Eqs. (37)-(39) are the coefficient identities of the factorisation Eq. (36); sympy derives Eq. (40) "
             f"from them {'exactly' if symb['eq40'] else 'NOT'} (residual {symb['eq40_residual']}) and Eq. (41) "
             f"{'exactly' if symb['eq41'] else 'NOT'} (residual {symb['eq41_residual']}) with omega_10 = omega_c and "
             f"omega_h1 = sqrt(K_h1/m_1).", "",
             f"At this design omega_c/omega_1 = {cls.ratio:.4g} and K_h1/K_m1 = {cls.K:.4g}; exact-root "
             f"classification: **Condition {cls.condition}** (printed inequalities satisfied: "
             f"{', '.join(cls.printed) or 'none'}).", "",
             "| quantity | exact root of Eq. (35) | with zeta_1 (Eq. 32) | Condition I (Eqs. 42-44) | "
             "Condition II (Eqs. 46-48) |", "|---|---|---|---|---|"]
    for i, (nm, u) in enumerate((("omega_alpha", "rad/s"), ("omega_beta", "rad/s"), ("zeta_beta", "-"))):
        body.append(f"| {nm} [{u}] | {float(getattr(roots, nm)):.5g} | {float(getattr(full, nm)):.5g} | "
                    f"{float(apx['I'][i]):.5g} | {float(apx['II'][i]):.5g} |")
    body += ["", f"Thresholds on omega_c/omega_1 ({100 * th.tolerance:.0f} % tolerance on every approximation; "
             f"Condition II on Eqs. 46-47):", "",
             "| | printed | exact roots support (d_r2 range) | d_r2 at the printed threshold |",
             "|---|---|---|---|",
             f"| Condition I | >= {th.printed_I_min:.3g} | {_range_I(th, ranges)} | {_mm(ranges.printed_I_min)} |",
             f"| Condition II | <= 2 sqrt(K_h1/K_m1) = {th.printed_II_max:.4g} | {_range_II(th, ranges)} | "
             f"{_mm(ranges.printed_II_max)} |", ""]
    if th.three_real_roots:
        lo, hi = th.three_real_roots
        body.append(f"Between the two the cubic has three real roots for omega_c/omega_1 = {lo:.4g} to {hi:.4g} "
                    f"(d_r2 = {_mm(ranges.three_real_roots[0])} to {_mm(ranges.three_real_roots[1])}): no oscillatory "
                    f"quadratic at all, so the printed Condition I boundary 0.5 lies inside a non-oscillatory band.")
    e48 = th.eq48_intervals
    body += ["", f"Eq. (48), zeta_beta = omega_h1/(2 omega_7), is within tolerance only for omega_c/omega_1 in "
             f"{_fmt_list([f'{a:.3g} to {b:.3g}' for a, b in e48], '{}')}: as omega_c/omega_1 -> 0 the exact "
             f"omega_alpha tends to omega_c K/(K+1) and Eq. (39) then leaves 2 zeta_beta/omega_beta -> 0.", ""]
    figs_n = {}
    designs = {f"Fig. 11 design (d_r2 = {_mm(dsel['I'])})": p.replace(d_r2=dsel["I"]),
               f"Fig. 12 design (d_r2 = {_mm(dsel['II'])})": p.replace(d_r2=dsel["II"])}
    curves = normalisation_curves(p, flow=flow, designs=designs)
    for which, name in (("alpha", "fig09_normalisation_alpha.png"), ("beta", "fig10_normalisation_beta.png")):
        fig, _ = make_fig_normalisation(p, flow=flow, which=which, curves=curves)
        figs_n[which] = ctx.save_figure(fig, name)
    fig, d11 = make_fig_condition(p, flow=flow, condition="I", d_r2=dsel["I"])
    n11 = ctx.save_figure(fig, "fig11_bode_main_condition1.png")
    fig, d12 = make_fig_condition(p, flow=flow, condition="II", d_r2=dsel["II"])
    n12 = ctx.save_figure(fig, "fig12_bode_main_condition2.png")
    body += [f"![Fig. 9]({figs_n['alpha']})", "", f"![Fig. 10]({figs_n['beta']})", "",
             f"Figs. 11 and 12 use d_r2 = {_mm(dsel['I'])} (Condition I) and {_mm(dsel['II'])} (Condition II), "
             f"chosen inside the exact ranges where they exist (else at omega_c/omega_1 = 5 and 0.05).", "", f"![Fig. 11]({n11})", "", f"![Fig. 12]({n12})", ""]
    verdicts.append(Verdict("Eqs. (40)-(41) from Eqs. (37)-(39)", "derived", "sympy elimination",
                            "reproduced" if symb["eq40"] and symb["eq41"] else "differs",
                            "holds with omega_10 = omega_c and omega_h1 = sqrt(K_h1/m_1) (printed without the root)"))
    verdicts.append(Verdict("Condition I threshold", "omega_c/omega_1 >= 0.5", _range_I(th, ranges),
                            "differs" if not abs(th.condition_I_min - th.printed_I_min) <= 0.1 * th.printed_I_min
                            else "reproduced",
                            f"Eqs. (42)-(44) against the exact roots ({100 * th.tolerance:.0f} %): "
                            f"{_range_I(th, ranges)}" + (f"; three real roots at {th.three_real_roots[0]:.3g} to "
                                                          f"{th.three_real_roots[1]:.3g}" if th.three_real_roots else "")))
    verdicts.append(Verdict("Condition II threshold", f"omega_c/omega_1 <= 2 sqrt(K_h1/K_m1) = {th.printed_II_max:.3g}",
                            _range_II(th, ranges), "differs",
                            f"the printed bound overlaps Condition I (>= 0.5); Eqs. (46)-(47) against the exact "
                            f"roots: {_range_II(th, ranges)}"))
    verdicts.append(Verdict("Eq. (48) zeta_beta = omega_h1/(2 omega_7)", "Condition II",
                            f"within {100 * th.tolerance:.0f} % only for omega_c/omega_1 in "
                            f"{_fmt_list([f'{a:.3g}-{b:.3g}' for a, b in e48], '{}')}", "differs",
                            "exact zeta_beta -> 0 as omega_c/omega_1 -> 0 while Eq. (48) grows without bound"))

    # -- paper's qualitative claims on the loops ----------------------------------------------------------------------
    lo_, lc_ = sa.loops["pilot-original"], sa.loops["pilot-contrast"]
    band_p = (1.0, 10 * max(wgc_max["pilot-original"], wgc_max["pilot-contrast"]))
    wp = np.logspace(np.log10(band_p[0]), np.log10(band_p[1]), 1500)
    dp = float(np.max(np.abs(20 * np.log10(np.abs(L["pilot-original"](1j * wp).ravel() /
                                                   L["pilot-contrast"](1j * wp).ravel())))))
    verdicts.append(Verdict("Fig. 7: G_pilot-o and G_pilot-c similar in the operating range", "do not differ significantly",
                            f"max difference {dp:.2f} dB up to {band_p[1]:.3g} rad/s",
                            "reproduced" if dp <= ACCEPT_DB else "differs", ""))
    verdicts.append(Verdict("Fig. 7: immunity of G_pilot-o lower than G_pilot-c", "lower",
                            f"{lo_.qualities.immunity:.3f} vs {lc_.qualities.immunity:.3f} dB",
                            "reproduced" if lo_.qualities.immunity < lc_.qualities.immunity else "differs",
                            f"difference {lc_.qualities.immunity - lo_.qualities.immunity:.3f} dB"))
    mo, mc = sa.loops["main-original"], sa.loops["main-contrast"]
    more_stable = mo.margins.gm > mc.margins.gm and mo.qualities.stability > mc.qualities.stability
    verdicts.append(Verdict("Fig. 8: G_main-o more stable than G_main-c", "more stable",
                            f"gain margin {20 * np.log10(mo.margins.gm):.1f} vs {20 * np.log10(mc.margins.gm):.1f} dB, "
                            f"closed-loop min damping {mo.qualities.stability:.3f} vs {mc.qualities.stability:.3f}",
                            "reproduced" if more_stable else "differs",
                            f"phase margins {mo.margins.pm:.1f} vs {mc.margins.pm:.1f} deg"))
    verdicts.append(Verdict("Fig. 8: G_main-c more rapid than G_main-o", "more rapid",
                            f"closed-loop bandwidth {mc.qualities.rapidity:.4g} vs {mo.qualities.rapidity:.4g} rad/s",
                            "reproduced" if mc.qualities.rapidity > mo.qualities.rapidity else "differs",
                            f"gain crossovers {mc.margins.w_pm:.4g} vs {mo.margins.w_pm:.4g} rad/s"))
    # Conditions I and II: oscillation element of the open loops
    cond_rows = []
    for cond in ("I", "II"):
        pc = p.replace(d_r2=dsel[cond])
        Lc = loop_transfer_functions(pc, flow=flow)
        modes = {}
        for n in ("main-original", "main-contrast"):
            from ..margins import pole_modes
            pairs = [md for md in pole_modes(np.roots(Lc[n].den[0][0])) if md.kind == "pair"]
            modes[n] = pairs[0] if pairs else None
        cond_rows.append((cond, dsel[cond], modes))
    for cond, d, modes in cond_rows:
        o, c = modes["main-original"], modes["main-contrast"]
        if o is None or c is None:
            continue
        body.append(f"Condition {cond} (d_r2 = {_mm(d)}): oscillation element of G_main-o at {o.omega_n:.5g} rad/s, "
                    f"damping {o.zeta:.4f}; of G_main-c at {c.omega_n:.5g} rad/s, damping {c.zeta:.4f}.")
        if cond == "I":
            verdicts.append(Verdict("Fig. 11 (Condition I): damping of G_main-o slightly larger", "slightly larger",
                                    f"{o.zeta:.3f} vs {c.zeta:.3f} at d_r2 = {_mm(d)}",
                                    "reproduced" if o.zeta > c.zeta else "differs",
                                    f"resonance at {o.omega_n:.4g} vs {c.omega_n:.4g} rad/s"))
        else:
            verdicts.append(Verdict("Fig. 12 (Condition II): resonance of G_main-o much higher, damping larger",
                                    "much higher, larger",
                                    f"{o.omega_n:.4g} vs {c.omega_n:.4g} rad/s; damping {o.zeta:.3f} vs {c.zeta:.3f}",
                                    "reproduced" if (o.omega_n > 2 * c.omega_n and o.zeta > c.zeta) else "differs",
                                    f"frequency ratio {o.omega_n / c.omega_n:.3g}"))
    body.append("")

    # -- coupled view, poles, locus ---------------------------------------------------------------------------------
    body += ["### Coupled view against the loop-by-loop view", ""]
    body += [f"- {s}" for s in sa.statements()]
    body += ["", "| valve | poles [rad/s] (natural frequency, damping) | stability (min damping) | "
             "rapidity (bandwidth) [rad/s] | resonant peak [dB] | immunity [dB] |", "|---|---|---|---|---|---|"]
    for m, ca in sa.coupled.items():
        modes = "; ".join(f"{md.omega_n:.4g} ({md.zeta:.3f})" for md in ca.modes)
        body.append(f"| {m} | {modes} | {ca.qualities.stability:.4f} | {ca.qualities.rapidity:.4g} | "
                    f"{ca.metrics.resonant_peak_db:.3f} | {ca.qualities.immunity:.2f} |")
    fig, _ = make_pole_map(p, flow=flow)
    npm = ctx.save_figure(fig, "poles_original_vs_contrast.png")
    fig, loc, _ = make_locus(p, flow=flow, marks=sorted(set(PAPER_DR2) | {dsel["II"]}))
    nloc = ctx.save_figure(fig, "pole_locus_dr2.png")
    ctx.cache["locus_dr2"] = loc
    bnd = loc.stability_boundaries()
    imax = int(np.argmax(loc.min_damping))
    body += ["", f"![poles]({npm})", "", f"![d_r2 locus]({nloc})", "",
             f"Along d_r2 = {_mm(loc.values[0])} to {_mm(loc.values[-1])} (each point at its own operating point) "
             f"the least damping ratio of the original valve peaks at {loc.min_damping[imax]:.4f} for d_r2 = "
             f"{_mm(loc.values[imax])}; " + ("; ".join(
                 f"the model is {'unstable' if b['direction'] == 'stabilising' else 'stable'} below d_r2 = "
                 f"{to_mm(b['value']):.3f} mm (a mode at {b['frequency']:.4g} rad/s crosses the imaginary axis)"
                 for b in bnd) or "no stability boundary is crossed") + ".", ""]
    co, cc = sa.coupled["original"], sa.coupled["contrast"]
    verdicts.append(Verdict("Contrast valve unstable (Secs. 4.3.3, 5.3)", "unstable control system",
                            f"coupled linear model stable: max Re p = {cc.max_real_part:.4g} rad/s, min damping "
                            f"{cc.qualities.stability:.4f} (original {co.qualities.stability:.4f})",
                            "differs" if cc.stable else "reproduced",
                            f"R2 raises the least damping ratio by {co.qualities.stability - cc.qualities.stability:.4f} "
                            f"only at d_r2 = {_mm(p.d_r2)}"))
    if bnd:
        b0 = bnd[0]
        verdicts.append(Verdict("A small R2 improves stability (Sec. 4.3.3, conclusion 2)", "smaller is more stable",
                                f"coupled original model unstable below d_r2 = {to_mm(b0['value']):.3f} mm; least "
                                f"damping peaks at d_r2 = {_mm(loc.values[imax])}", "differs",
                                f"a mode at {b0['frequency']:.4g} rad/s crosses into the right half-plane as d_r2 "
                                f"decreases"))
    verdicts.append(Verdict("R2 reduces rapidity (Sec. 4.3.3)", "slower with R2",
                            f"coupled bandwidth {co.qualities.rapidity:.4g} (original) vs {cc.qualities.rapidity:.4g} "
                            f"rad/s (contrast)", "reproduced" if co.qualities.rapidity < cc.qualities.rapidity
                            else "differs", "p_s/Q at the operating point, small signal"))
    agree = sa.agreement()
    verdicts.append(Verdict("Loop-by-loop vs coupled stability", "loop view used throughout Sec. 4",
                            "; ".join(f"{m}: loops {'stable' if a else 'unstable'}, coupled "
                                      f"{'stable' if b else 'unstable'}" for m, (a, b, _) in agree.items()),
                            "reproduced" if all(c for *_, c in agree.values()) else "differs",
                            "the views disagree: " + ", ".join(
                                f"pilot-{m} loop phase margin {sa.loops[f'pilot-{m}'].margins.pm:.1f} deg"
                                for m, (_, _, c) in agree.items() if not c)
                            if not all(c for *_, c in agree.values()) else ""))

    # -- README bullets ---------------------------------------------------------------------------------------------------
    d_pp = co.qualities.stability - cc.qualities.stability
    readme += [
        f"- Frequency analysis at {'Table 3' if ctx.is_table3 else 'this design'} (d_r2 = {_mm(p.d_r2)}, "
        f"{to_lpm(flow):.4g} L/min): both full coupled linear models are "
        f"{'stable' if co.stable else 'unstable'}/{'stable' if cc.stable else 'unstable'} (original/contrast), least "
        f"damping ratio {co.qualities.stability:.4f} vs {cc.qualities.stability:.4f}: R2 adds {d_pp:+.4f}. The paper's "
        f"conclusion that the contrast valve is unstable is {'not ' if cc.stable else ''}supported by the linear model.",
        f"- Loop-by-loop view (the paper's): the pilot loop closed on its own is "
        f"{'unstable' if not lo_.closed_loop_stable else 'stable'} in both valves (phase margin {lo_.margins.pm:.1f} / "
        f"{lc_.margins.pm:.1f} deg), which the coupled model contradicts; the main loop with R2 has the larger gain "
        f"margin ({20 * np.log10(mo.margins.gm):.1f} vs {20 * np.log10(mc.margins.gm):.1f} dB), as Fig. 8 claims.",
    ]
    if bnd:
        readme.append(f"- d_r2 locus: the coupled original valve is unstable below d_r2 = {to_mm(bnd[0]['value']):.3f} mm "
                      f"(mode at {bnd[0]['frequency']:.4g} rad/s); its least damping peaks at "
                      f"{loc.min_damping[imax]:.4f} for d_r2 = {_mm(loc.values[imax])}, so a smaller orifice is not "
                      f"always more stable, contrary to Sec. 4.3.3.")
    readme += [
        f"- Conditions (exact roots of Eq. 35): Condition I for omega_c/omega_1 {_range_I(th, ranges)}, "
        f"Condition II for {_range_II(th, ranges)}; printed: >= 0.5 and <= 2 sqrt(K_h1/K_m1) = {th.printed_II_max:.3g} "
        f"(overlapping). Table 3 has omega_c/omega_1 = {cls.ratio:.3g}: Condition {cls.condition}.",
        f"- The text's assumptions: V_B/V_C = {c_vbvc.value:.3g} and omega_4/omega_7 = {c_w47.value:.3g} (Eq. 29 "
        f"assumes both >> 1), K_h1/K_m1 = {c_kh.value:.3g}, omega_7 is {c_w7.value:.3g} x the pilot gain crossover; "
        f"neglecting zeta_1 (Eq. 35) drops an s-term {1 / c_z1.value:.3g} x larger than the kept ones, so Eq. (35) is "
        f"off by {e35.max_db:.1f} dB near omega_1.",
    ]
    ctx.cache["frequency_dr2"] = dsel
    return Section("frequency", "Frequency-domain analysis (Sec. 4: Figs. 5-12, Eqs. 28-49)", "\n".join(body),
                   figures=[n7, n8, figs_n["alpha"], figs_n["beta"], n11, n12, npm, nloc], verdicts=verdicts,
                   readme="\n".join(readme))
