"""Report section "design": orifice trade-off, stability maps, uncertainty, recommendation.

Beyond the paper: the paper's closing design rule (Sec. 6, "R2 small enough for
stability, as large as possible for speed") is turned into numbers for the paper's
valve (Table 3) over its operating range, the two-parameter maps show where the
orifice matters, and a Latin-hypercube study shows how sure the answer is.
Figures: ``tradeoff_dr2.png``, ``stability_map_dr2_VA.png``, ``uncertainty_dr2.png``.
"""
from __future__ import annotations

import numpy as np

from . import Section, Verdict
from ..batch import FLOW_IMMUNITY_BAND, evaluate_linear
from ..recommend import recommend
from ..simulation import charging_time_bound
from ..stability_map import linear_stability_map, nonlinear_stability_map
from ..steady_state import default_flow_range
from ..sweep import orifice_tradeoff
from ..uncertainty import uncertainty_study, DEFAULT_DISTRIBUTIONS
from ..units import to_lpm, to_mm

REQUIRED_DAMPING = 0.10
"""Damping requirement of the report's recommendation [-] (a common design target for a
hydraulic pressure regulator: overshoot of a second-order mode about 73 %, decaying to
2 % in about six cycles)."""

TIGHT_DAMPING = 0.107
"""A requirement close to the best worst-case damping the orifice can give at Table 3 [-]:
it shows where an upper bound on d_r2 appears."""

SMALL_VA = 30e-6
"""Chamber A volume of the compact-circuit variant [m^3] (30 mL instead of Table 3's 1.5 L)."""

SMALL_VA_DAMPING = 0.05
"""Damping requirement for the compact-circuit variant [-]."""

RIPPLE_FLOWS = 3
"""Flows of the range at which the ripple requirement is simulated (ends and middle)."""

MAX_RIPPLE = 0.39e6
"""Ripple limit [Pa]: the fluctuation amplitude the paper measured on its original valve (Sec. 5.3)."""

GRID = {"tradeoff_d_r2": 37, "flows": 12, "map_linear": 60, "map_nonlinear": 16}
"""Grid sizes of the section (trade-off diameters and flows, linear and nonlinear map sides)."""

UNCERTAINTY_SAMPLES = 128
UNCERTAINTY_SEED = 2024
UNCERTAINTY_CANDIDATES = np.array([0.3e-3, 0.4e-3, 0.6e-3, 0.8e-3, 1.2e-3, 1.6e-3])


RIPPLE_OSCILLATING = 1e3
"""A ripple above this at the end of a run counts as an oscillation [Pa] (1 kPa, 0.004 % of the
set pressure; decayed transients leave ~1e-8 Pa of numerical noise)."""


def _mm(v):
    return f"{to_mm(v):.3g} mm"


def _band(band):
    """A frequency band [rad/s] as text, e.g. ``2e3-2e5``."""
    return "-".join(f"{w:.0e}".replace("e+0", "e").replace("e+", "e") for w in band)


def _ripple(v):
    """A ripple [Pa] in MPa for the tables; below 1 kPa shown as '< 0.001'."""
    return "< 0.001" if np.isfinite(v) and v < RIPPLE_OSCILLATING else f"{v / 1e6:.3g}"


def build(ctx) -> Section:
    p = ctx.params
    body, verdicts, readme = [], [], []
    q_lo, q_hi = default_flow_range(p)
    flows = np.linspace(q_lo, q_hi, GRID["flows"])
    fr = f"{to_lpm(q_lo):.3g}-{to_lpm(q_hi):.3g} L/min"
    rated = ctx.flow

    # -- recommendation for the paper's valve ---------------------------------------------
    rec = recommend(p, min_damping=REQUIRED_DAMPING, max_ripple=MAX_RIPPLE, flow_range=(q_lo, q_hi),
                    ripple_flows=RIPPLE_FLOWS)
    rec_damp = recommend(p, min_damping=REQUIRED_DAMPING, flow_range=(q_lo, q_hi))
    rec_tight = recommend(p, min_damping=TIGHT_DAMPING, flow_range=(q_lo, q_hi))
    small = p.replace(V_A=SMALL_VA)
    rec_small = recommend(small, min_damping=SMALL_VA_DAMPING, flow_range=(q_lo, q_hi))
    rec_small0 = recommend(small, min_damping=0.0, flow_range=(q_lo, q_hi))
    rec_stab = recommend(p, min_damping=0.0, flow_range=(q_lo, q_hi))
    ctx.cache["design_recommendation"] = rec

    # -- trade-off --------------------------------------------------------------------------
    d_grid = np.linspace(0.2e-3, 2.0e-3, GRID["tradeoff_d_r2"])
    tr = orifice_tradeoff(p, d_r2=d_grid, flows=flows, nonlinear=True, progress=False if ctx.quiet else None)
    ctx.cache["design_tradeoff"] = tr
    z_w = tr.worst("min_damping")
    k_best = int(np.nanargmax(z_w))
    i_rated = int(np.argmin(np.abs(tr.flows - rated)))
    from ..plotting.design import plot_tradeoff
    axes, _ = plot_tradeoff(tr, recommendation=rec_tight, rated_flow=tr.flows[i_rated],
                            recommendation_label=f"largest d_r2 with\n$\\zeta_{{min}}$ >= {TIGHT_DAMPING}:\n"
                                                 f"{to_mm(rec_tight.d_r2):.3g} mm" if rec_tight.feasible else None)
    fig = axes[0].figure
    fig.suptitle(f"Orifice trade-off, Table 3 valve, {tr.flows.size} flows over {fr}", fontsize=11)
    ctx.save_figure(fig, "tradeoff_dr2.png")

    bw_T = tr.worst("flow_bandwidth")
    imm_T = tr.worst("flow_immunity")
    reach = tr.at_flow("reach_time", tr.flows[i_rated])
    ripple_w = tr.worst("ripple")
    unstable_d = tr.values[tr.worst("max_real_part") >= 0]
    contrast = evaluate_linear(p, flow=tr.flows, model="contrast")
    z_contrast = float(np.nanmin(contrast["min_damping"]))
    k_sat = int(np.argmax(bw_T >= 0.99 * np.nanmax(bw_T)))
    quiet = ripple_w < RIPPLE_OSCILLATING
    k_quiet = next((k for k in range(quiet.size) if quiet[k:].all()), None)
    charge = float(charging_time_bound(p, flow=tr.flows[i_rated]))
    k_imm = int(np.nanargmax(imm_T))
    body += ["Beyond the paper: the design rule of Sec. 6 (\"R2 small enough for stability, as large as possible "
             "for speed\") evaluated for the Table 3 valve over its operating range "
             f"({tr.flows.size} flows, {fr}), every design at its own operating point.", "",
             "![orifice trade-off](tradeoff_dr2.png)", "",
             "| d_r2 | worst zeta_min | worst max Re p [rad/s] | worst bandwidth of T [rad/s] | "
             "worst attenuation of T [dB] | reach time at "
             f"{to_lpm(tr.flows[i_rated]):.3g} L/min [ms] | worst ripple [MPa] |", "|---|---|---|---|---|---|---|"]
    shown = (0.2e-3, 0.3e-3, 0.4e-3, 0.55e-3, 0.6e-3, p.d_r2, 1.2e-3, 1.6e-3, 2.0e-3)
    for k in sorted({int(np.argmin(np.abs(tr.values - v))) for v in shown}):
        body.append(f"| {_mm(tr.values[k])} | {z_w[k]:.4f} | {tr.worst('max_real_part')[k]:.4g} | {bw_T[k]:.4g} | "
                    f"{imm_T[k]:.3g} | {reach[k] * 1e3:.4g} | {_ripple(ripple_w[k])} |")
    small_bad = z_w[0] < z_w[k_best]
    body += ["", f"* **Stability.** The worst-case smallest damping ratio goes from {z_w[0]:.4f} at "
             f"{_mm(tr.values[0])} to its best, {z_w[k_best]:.4f}, at {_mm(tr.values[k_best])}, and then to "
             f"{z_w[-1]:.4f} at {_mm(tr.values[-1])}; the contrast valve (no R2) has {z_contrast:.4f} over the same "
             "flows. "
             + (f"Linearly unstable at some flow of the range: d_r2 = {', '.join(_mm(v) for v in unstable_d)}. "
                if unstable_d.size else "No design of the scan is linearly unstable. ")
             + ("With these parameters a *small* orifice is the least damped: the opposite of the paper's rule."
                if small_bad else ""),
             f"* **Rapidity.** The bandwidth of T (the valve taking over a flow change) grows from {bw_T[0]:.4g} "
             f"rad/s at {_mm(tr.values[0])} to {bw_T[-1]:.4g} rad/s and is within 1 % of its largest value from "
             f"{_mm(tr.values[k_sat])} on: R2 slows the valve only when it is small (the paper: R2 reduces the "
             f"response speed). The nonlinear reach time of the 0 -> {to_lpm(tr.flows[i_rated]):.3g} L/min step "
             f"stays between {np.nanmin(reach) * 1e3:.4g} and {np.nanmax(reach) * 1e3:.4g} ms for every d_r2: it is "
             f"set by charging chamber A (V_A = {p.V_A * 1e6:.4g} mL; the charging-time bound "
             f"V_A p_s / (E Q) is {charge * 1e3:.3g} ms), not by the orifice.",
             f"* **Immunity.** The attenuation of T over {_band(FLOW_IMMUNITY_BAND)} rad/s falls from {imm_T[k_imm]:.3g} dB at "
             f"{_mm(tr.values[k_imm])} to {imm_T[-1]:.3g} dB at {_mm(tr.values[-1])}: the smaller the orifice, the fewer "
             "high-frequency flow disturbances move the poppets (the paper's immunity trend). The frequency-domain "
             f"part's immunity of p_s/Q is {np.nanmin(tr.worst('immunity')):.4g}-{np.nanmax(tr.worst('immunity')):.4g} "
             "dB for every d_r2: above 1e4 rad/s p_s/Q is the compliance of chamber A.",
             f"* **Ripple.** The largest ripple at the end of the step response is {_ripple(ripple_w[0])} MPa at "
             f"{_mm(tr.values[0])}"
             + (f"; it stays below {RIPPLE_OSCILLATING / 1e3:g} kPa from {_mm(tr.values[k_quiet])} on." if k_quiet
                is not None else "."), ""]

    # -- recommendation text ----------------------------------------------------------------
    body += ["### Recommendation for the paper's valve", ""]
    body += [f"Requirement: smallest damping ratio >= {REQUIRED_DAMPING} at every one of {rec.flows.size} flows over "
             f"{fr}, and ripple after the 0 -> Q step <= {MAX_RIPPLE / 1e6:.2f} MPa (the paper's measured fluctuation "
             f"of its original valve, Sec. 5.3) at {RIPPLE_FLOWS} flows of the range.", "",
             f"* **{rec.summary()}.**",
             "* Feasible diameters: " + ", ".join(f"{_mm(a)} to {_mm(b)}" for a, b in rec.feasible_intervals)
             + (". The binding edge is the *lower* one: a smaller orifice fails the requirement."
                if rec.feasible and rec.limited_by == "search range" and rec.feasible_intervals[0][0] > d_grid[0]
                else "."),
             f"* Damping alone: {rec_damp.summary()}; re-checked per design (one `poles()` call per flow): "
             f"{'yes' if rec_damp.verified else 'NO'}.",
             f"* A tighter damping requirement, {TIGHT_DAMPING}, close to the best the orifice can give "
             f"({z_w[k_best]:.4f}), produces an upper bound: {rec_tight.summary()} "
             f"(feasible {', '.join(f'{_mm(a)}-{_mm(b)}' for a, b in rec_tight.feasible_intervals) or 'none'}; "
             f"re-checked: {'yes' if rec_tight.verified else 'NO'}).",
             f"* With a compact circuit (V_A = {SMALL_VA * 1e6:.3g} mL instead of {p.V_A * 1e6:.4g} mL) the "
             f"paper's rule holds: {rec_small.summary()}; for bare stability (zeta_min >= 0): "
             f"{rec_small0.summary()}.", ""]
    verdicts.append(Verdict(
        "Sec. 6 design rule: a small R2 stabilises",
        "R2 small enough for stability, as large as possible for speed",
        f"Table 3: worst zeta_min {z_w[0]:.3f} at 0.2 mm, best {z_w[k_best]:.4f} at {_mm(tr.values[k_best])}",
        "differs",
        f"with V_A = {p.V_A * 1e6:.4g} mL a small orifice destabilises (linearly stable over {fr} only for d_r2 in "
        + ", ".join(f"{to_mm(a):.3g}-{to_mm(b):.3g} mm" for a, b in rec_stab.feasible_intervals) + "); "
        f"the rule holds only with a small chamber A: at V_A = {SMALL_VA * 1e6:.3g} mL stable only for d_r2 in "
        + ", ".join(f"{to_mm(a):.3g}-{to_mm(b):.3g} mm" for a, b in rec_small0.feasible_intervals)))

    # -- stability maps d_r2 x V_A ------------------------------------------------------------
    d_map = np.linspace(0.2e-3, 2.0e-3, GRID["map_linear"])
    va_map = np.geomspace(1e-6, 5e-3, GRID["map_linear"])
    lm = linear_stability_map(p, x=("d_r2", d_map), y=("V_A", va_map), flow=rated)
    n_nl = GRID["map_nonlinear"]
    nm = nonlinear_stability_map(p, x=("d_r2", np.linspace(0.2e-3, 2.0e-3, n_nl)), y=("V_A", np.geomspace(1e-6, 5e-3, n_nl)),
                                 flow=rated, progress=False if ctx.quiet else None)
    ctx.cache["design_maps"] = (lm, nm)
    from ..plotting.design import plot_stability_maps
    axes, _ = plot_stability_maps(lm, nm)
    other = "Table 3 otherwise" if ctx.is_table3 else "this valve otherwise"
    axes[0].figure.suptitle(f"Stability over d_r2 x V_A at {to_lpm(rated):.3g} L/min ({other})", fontsize=11)
    ctx.save_figure(axes[0].figure, "stability_map_dr2_VA.png")
    lin_at_nl = linear_stability_map(p, x=("d_r2", nm.x_values), y=("V_A", nm.y_values), flow=rated)
    agree = np.mean(lin_at_nl.stable == (nm.ripple < RIPPLE_OSCILLATING))
    contrast_va = linear_stability_map(p, x=("V_A", va_map), y=("flow", [rated]), model="contrast")
    va_c = va_map[~contrast_va.stable[0]]
    i_small = int(np.argmin(np.abs(va_map - 20e-6)))
    d_ok = d_map[lm.stable[i_small]]
    body += ["### Where the orifice matters: stability map d_r2 x V_A", "",
             "![stability map](stability_map_dr2_VA.png)", "",
             f"Linear view {len(va_map)} x {len(d_map)} points, nonlinear view {len(nm.y_values)} x {len(nm.x_values)} "
             f"step simulations (0 -> {to_lpm(rated):.3g} L/min, long enough for chamber A to charge), at "
             f"{to_lpm(rated):.3g} L/min.", ""]
    line = f"* {100 * lm.stable_fraction:.1f} % of the map is linearly stable. "
    if va_c.size:
        line += f"The contrast valve (no R2) is linearly unstable for V_A up to {va_c.max() * 1e6:.3g} mL"
        line += (f"; there a band of small orifices stabilises the valve (at V_A = {va_map[i_small] * 1e6:.3g} mL: "
                 f"d_r2 from {_mm(d_ok.min())} to {_mm(d_ok.max())}), the paper's mechanism." if d_ok.size
                 else f"; at V_A = {va_map[i_small] * 1e6:.3g} mL no orifice of the map stabilises it.")
    else:
        line += "The contrast valve is stable over the whole V_A range."
    if rec_stab.feasible:
        line += (f" With Table 3's V_A = {p.V_A * 1e6:.4g} mL the orifice matters only when it is small: the valve is "
                 f"linearly stable over {fr} for d_r2 >= {_mm(rec_stab.feasible_intervals[0][0])}.")
    body += [line,
             f"* The nonlinear view agrees with the linear one at {100 * agree:.1f} % of its points (a ripple above "
             f"{RIPPLE_OSCILLATING / 1e3:g} kPa at the end of the run where the linear model is unstable, below it "
             f"where it is stable); the largest ripple is {_ripple(np.nanmax(nm.ripple))} MPa."]
    if nm.chatter is not None:
        n_ch, n_osc = int(np.sum(nm.chatter & nm.ok)), int(np.sum(nm.ok & (nm.ripple >= RIPPLE_OSCILLATING)))
        from ..simulation.metrics import CHATTER_IMPACTS, WINDOW
        body.append(f"* A poppet chatters (crossed in the figure: it hits its seat {CHATTER_IMPACTS} or more times in "
                    f"the last {WINDOW * 1e3:g} ms while p_s oscillates) at {n_ch} of the {int(np.sum(nm.ok))} "
                    f"points; {n_osc} points oscillate.")
    body.append("")

    # -- uncertainty ------------------------------------------------------------------------------
    un = uncertainty_study(p, d_r2=UNCERTAINTY_CANDIDATES, samples=UNCERTAINTY_SAMPLES, seed=UNCERTAINTY_SEED,
                           flows=np.array([q_lo, rated, q_hi]), nonlinear=True, sim_flow=rated,
                           progress=False if ctx.quiet else None)
    ctx.cache["design_uncertainty"] = un
    axes, _ = un.plot(damping_threshold=REQUIRED_DAMPING)
    axes[0].figure.suptitle(f"Uncertainty: {un.n_samples} Latin-hypercube samples of {len(un.names)} coefficients "
                            f"(seed {un.seed}); worst case over {to_lpm(q_lo):.3g}, {to_lpm(rated):.3g}, "
                            f"{to_lpm(q_hi):.3g} L/min", fontsize=10)
    ctx.save_figure(axes[0].figure, "uncertainty_dr2.png")
    pst, plo, phi = un.probability_stable()
    preq = un.probability("min_damping", REQUIRED_DAMPING)
    qz = un.quantiles("min_damping")
    qr = un.quantiles("ripple")
    qt = un.quantiles("reach_time")
    ranking = un.sensitivity()
    body += ["### Uncertainty", "",
             "![uncertainty](uncertainty_dr2.png)", "",
             "Uncertain factors (multiplicative on Table 3; toolkit assumptions, see `reliefvalve_lti.uncertainty`): "
             + "; ".join(f"{k}: {d.describe()}" for k, d in DEFAULT_DISTRIBUTIONS.items())
             + ". The damping factors f_1, f_2 scale A_m, l_1 (A_p, l_2), which enter only the damping "
             "coefficients. Ripple and reach time from the step to the rated flow.", "",
             f"| d_r2 | P(stable) [95 % interval] | P(zeta_min >= {REQUIRED_DAMPING:.2f}) | zeta_min 5 / 50 / 95 % | "
             "ripple median / 95 % [MPa] | reach time median / 95 % [ms] |", "|---|---|---|---|---|---|"]
    for i, d in enumerate(un.d_r2):
        body.append(f"| {_mm(d)} | {pst[i]:.3f} [{plo[i]:.3f}, {phi[i]:.3f}] | {preq[i]:.3f} | "
                    f"{qz[i, 0]:.4f} / {qz[i, 1]:.4f} / {qz[i, 2]:.4f} | {_ripple(qr[i, 1])} / {_ripple(qr[i, 2])} | "
                    f"{qt[i, 1] * 1e3:.4g} / {qt[i, 2] * 1e3:.4g} |")
    body += ["", f"Sensitivity ranking of zeta_min at d_r2 = {_mm(un.sensitivity_d_r2())} (Spearman rank correlation): "
             + ", ".join(f"{n} {r:+.2f}" for n, r in ranking) + f": {ranking[0][0]} matters most.", ""]
    k_rec = int(np.argmin(np.abs(un.d_r2 - p.d_r2)))
    readme += [f"- Design rule at Table 3: over {fr} the worst-case damping is best at d_r2 = "
               f"{_mm(tr.values[k_best])} (zeta_min = {z_w[k_best]:.4f}) and lowest at {_mm(tr.values[0])} "
               f"(zeta_min = {z_w[0]:.3f}" + ("; linearly unstable" if z_w[0] < 0 else "") + f"). {rec.summary()}.",
               f"- With a compact circuit (V_A = {SMALL_VA * 1e6:.3g} mL) the paper's rule holds: {rec_small.summary()}.",
               f"- Uncertainty ({un.n_samples} LHS samples): P(stable) = {pst[k_rec]:.3f} at d_r2 = {_mm(un.d_r2[k_rec])}; "
               f"P(zeta_min >= {REQUIRED_DAMPING}) = {preq[k_rec]:.3f}; most influential: {ranking[0][0]} "
               f"(rho = {ranking[0][1]:+.2f})."]
    return Section("design", "Design exploration: orifice trade-off, stability maps, uncertainty",
                   "\n".join(body), figures=["tradeoff_dr2.png", "stability_map_dr2_VA.png", "uncertainty_dr2.png"],
                   verdicts=verdicts, readme="\n".join(readme))
