"""Report section: the paper's conclusions (1)-(4) (Sec. 6), each tested against the toolkit.

Every verdict is decided by a rule written here and numbers computed by the library:

(1) larger orifice: stability "did not change substantially, except when its damping ratio
    was increased" -> at d_r2 = 1.6 mm the coupled least damping ratio is within 10 % of the
    contrast valve's and not below it, and the main loop closed on its own is at least as damped.
(2) small orifice: beneficial to stability, main-stage resonance raised far above the
    regulating frequency -> at the toolkit's Condition II design the coupled least damping ratio
    exceeds the contrast valve's (the resonance claim is checked with omega_beta/omega_1).
(3) R2 lengthens the response time -> the nonlinear reach time at d_r2 = 0.8 mm exceeds the
    contrast valve's by more than 10 %.
(4) simulation and experiment: the orifice stabilises the valve -> the contrast valve's
    ripple (last 20 ms) exceeds 0.1 MPa and twice the original's.
"""
from __future__ import annotations

import numpy as np

from . import Section, Verdict
from ..margins import stability_analysis, min_damping
from ..linear_model import poles
from ..normalisation import dr2_ranges, normalisation_roots
from ..simulation import simulate_step

NEEDS = {"locus_dr2": "frequency", "dr2_ranges": "frequency", "simulation": "simulation"}
"""Results of other sections this one uses (``ctx.cache`` key: section): the d_r2 locus and the
Condition I/II ranges of d_r2, and the step responses of Figs. 17 and 21 (each computed by this
section when built alone)."""

LARGE_DR2 = 1.6e-3
"""The paper's largest orifice (Fig. 18) [m]."""


def _coupled_min_damping(p, flow, model):
    return float(min_damping(p, flow=flow, model=model))


def build(ctx) -> Section:
    p, flow = ctx.params, ctx.flow
    verdicts, body, readme = [], [], []
    z_con = _coupled_min_damping(p, flow, "contrast")

    # (1) large orifice --------------------------------------------------------------------------
    big = p.replace(d_r2=LARGE_DR2)
    z_big = _coupled_min_damping(big, flow, "original")
    sa_big = stability_analysis(big, flow=flow)
    zl_o = sa_big.loops["main-original"].qualities.stability
    zl_c = sa_big.loops["main-contrast"].qualities.stability
    ok1 = z_big >= z_con and abs(z_big - z_con) <= 0.1 * z_con and zl_o >= zl_c
    txt1 = (f"d_r2 = 1.6 mm: coupled least damping {z_big:.4f} vs contrast {z_con:.4f} "
            f"({100 * (z_big - z_con) / z_con:+.1f} %); main loop closed alone: damping {zl_o:.3f} vs {zl_c:.3f}")
    verdicts.append(Verdict("Conclusion (1): large orifice changes little, damping ratio up", "Sec. 6 (1)", txt1,
                            "reproduced" if ok1 else "differs",
                            "" if ok1 else "the change is not small, or the damping ratio falls"))

    # (2) small orifice -----------------------------------------------------------------------------
    ranges = ctx.cache.get("dr2_ranges") or dr2_ranges(p, flow=flow)
    d_small = float(0.75 * ranges.condition_II_max) if np.isfinite(ranges.condition_II_max) else 0.3e-3
    small = p.replace(d_r2=d_small)
    z_small = _coupled_min_damping(small, flow, "original")
    nr = normalisation_roots(small, flow=flow)
    lift = float(nr.omega_beta / nr.omega_1)
    loc = ctx.cache.get("locus_dr2")
    boundary = ""
    if loc is not None and loc.stability_boundaries():
        b = loc.stability_boundaries()[0]
        boundary = f"; the coupled original valve is unstable below d_r2 = {b['value'] * 1e3:.3f} mm"
    ok2 = z_small > z_con
    txt2 = (f"d_r2 = {d_small * 1e3:.3f} mm (Condition II): coupled least damping {z_small:.4f} vs contrast "
            f"{z_con:.4f}; main-stage resonance omega_beta = {lift:.2f} omega_1{boundary}")
    verdicts.append(Verdict("Conclusion (2): small orifice stabilises, raises the main resonance", "Sec. 6 (2)",
                            txt2, "reproduced" if ok2 else "differs",
                            "" if ok2 else f"the resonance does rise ({lift:.2f} omega_1), but the coupled least damping "
                                           f"falls {100 * (z_con - z_small) / z_con:.0f} % below the contrast valve's"))

    # (3) and (4): nonlinear -------------------------------------------------------------------------------------
    steps = (ctx.cache.get("simulation") or {}).get("steps", {})      # the same runs as Figs. 17 and 21
    r_con = steps.get("fig17_step_contrast.png") or simulate_step(p, model="contrast", flow=flow)
    r_08 = steps.get("fig21_step_dr2_0.8mm.png") or simulate_step(p.replace(d_r2=0.8e-3), model="original", flow=flow)
    t_con, t_08 = r_con.metrics["reach_time"], r_08.metrics["reach_time"]
    ok3 = t_08 > 1.1 * t_con
    txt3 = f"reach time d_r2 = 0.8 mm: {t_08 * 1e3:.2f} ms vs contrast {t_con * 1e3:.2f} ms (paper 31.6 vs 9.9 ms)"
    verdicts.append(Verdict("Conclusion (3): R2 lengthens the response time", "Sec. 6 (3)", txt3,
                            "reproduced" if ok3 else "differs",
                            "" if ok3 else "the charging of chamber A (V_A/E) sets the rise for every variant, not R2"))
    rip_con, rip_o = r_con.metrics["ripple"], r_08.metrics["ripple"]
    ok4 = rip_con > max(0.1e6, 2 * rip_o)
    re_con = float(np.max(poles(p, flow=flow, model="contrast").real))
    txt4 = (f"ripple contrast {rip_con:.3g} Pa vs original {rip_o:.3g} Pa (paper, experiment: 1.64 vs 0.39 MPa)")
    verdicts.append(Verdict("Conclusion (4): the orifice removes the fluctuations", "Sec. 6 (4)", txt4,
                            "reproduced" if ok4 else "differs",
                            "" if ok4 else f"both valves settle: the contrast valve's linear model is stable "
                                           f"(largest real part of its poles {re_con:.4g} rad/s)"))

    body += ["The paper's four conclusions, each decided by the rule in "
             "`reliefvalve_lti/reproduction/conclusions.py` from numbers the toolkit computes:", "",
             "| conclusion | toolkit | verdict |", "|---|---|---|"]
    for v in verdicts:
        body.append(f"| {v.item} | {v.toolkit} | **{v.verdict}** |")
    n_ok = sum(v.verdict == "reproduced" for v in verdicts)
    readme.append(f"- {n_ok} of the paper's four conclusions {'is' if n_ok == 1 else 'are'} reproduced by the model "
                  "with Table 3; the table above gives the numbers behind each verdict.")
    return Section("conclusions", "The paper's conclusions (Sec. 6)", "\n".join(body), verdicts=verdicts,
                   readme="\n".join(readme))
