"""Report section "calibration": what the paper's numbers imply for E and V_A.

The paper reports response times (Sec. 5.4: 9.9 ms contrast, 12.5 ms at d_r2 = 1.6 mm,
31.6 ms at d_r2 = 0.8 mm) and fluctuation amplitudes (Sec. 5.3, experiment: 0.39 MPa
with the orifice, 1.64 MPa without) that Table 3 does not produce.  This section asks
which bulk modulus E and chamber-A volume V_A would produce them, with the calibration
machinery of :mod:`reliefvalve_lti.calibration` (fits to the reported numbers, each
with a sigma of half a unit of its last printed digit), and whether those values are
plausible.  Every sentence is generated from computed numbers.

Plausibility of E: the effective bulk modulus of mineral oil with some undissolved air
(and the compliance of hoses) is taken to lie in :data:`E_PLAUSIBLE` = 0.5-1.8 GPa:
pure mineral oil is near 1.5-1.8 GPa and entrained air lowers it (survey: H. Gholizadeh,
R. Burton, G. Schoenau, "Fluid bulk modulus: a literature survey", Int. J. Fluid Power
12(3), 2011, pp. 5-16).  V_A, the volume in front of the valve, depends on the rig; it
is compared with Table 3's printed 1500 mL, not judged.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from . import Section
from ..calibration import fit_metrics, MetricTarget, CalibrationWarning
from ..paper_values import RESPONSE_TIMES, FLUCTUATION_AMPLITUDES
from ..simulation import simulate_batch, charging_time_bound

E_PLAUSIBLE = (0.5e9, 1.8e9)
"""Plausible effective bulk modulus of mineral oil with some air [Pa] (see the module docstring)."""

E_PROBES = (0.5e9, 0.8e9, 1.8e9)
"""Bulk moduli at which the V_A needed for each reach time is fitted [Pa]: the plausible ends and Table 3."""

BOX = {"V_A": (5e-6, 3e-3), "E": (0.2e9, 3e9)}
"""Search box of the two-parameter fits and of the map [m^3, Pa]."""

V_A_RANGE = (1e-6, 10e-3)
"""Bounds of V_A in the one-parameter fits at fixed E [m^3]."""

GRID = (20, 12)
"""Map resolution (V_A points, E points), log spaced over :data:`BOX`."""

TIME_SIGMA = 0.05e-3
"""Half a unit of the last printed digit of the response times (0.1 ms) [s]."""

AMPLITUDE_SIGMA = 0.005e6
"""Half a unit of the last printed digit of the fluctuation amplitudes (0.01 MPa) [Pa]."""

REFINE_STARTS = 32
"""Quasi-random points of the local search around the best map cell for the amplitudes."""

CASES = {"contrast": {"model": "contrast"},
         "d_r2=1.6mm": {"model": "original", "d_r2": 1.6e-3},
         "d_r2=0.8mm": {"model": "original", "d_r2": 0.8e-3}}
"""The paper's three step cases (Figs. 17, 18, 21), keys of ``RESPONSE_TIMES``."""

LABEL = {"contrast": "contrast valve", "d_r2=1.6mm": "d_r2 = 1.6 mm", "d_r2=0.8mm": "d_r2 = 0.8 mm"}


def _ms(v):
    return "n/a" if not np.isfinite(v) else f"{v * 1e3:.2f} ms"


def _mpa(v):
    return "n/a" if not np.isfinite(v) else f"{v / 1e6:.3g} MPa"


def _ml(v):
    return f"{v * 1e6:.4g} mL"


def _gpa(v):
    return f"{v / 1e9:.3g} GPa"


def _estimate(fit, name, fmt):
    """The estimate with its interval when the fit meets its targets, else the best compromise."""
    e = fit.estimates[name]
    if not fit.reproduced:
        return f"{fmt(e.value)} (best compromise; no interval, the targets are not met)"
    return _interval(e, fmt)


def _interval(e, fmt):
    if not (np.isfinite(e.low) and np.isfinite(e.high) and e.low > 0 and e.high / e.low < 100):
        return f"{fmt(e.value)} (95 % interval unbounded: not determined)"
    return f"{fmt(e.value)} [{fmt(e.low)}, {fmt(e.high)}]"


def _diagnostics(fit):
    """The fit's warnings, except "targets not met" (the verdict sentence says it)."""
    return [w for w in fit.warnings if not w.startswith("the targets are not met")]


def _plausible_E(v):
    return E_PLAUSIBLE[0] <= v <= E_PLAUSIBLE[1]


def scan(params, flow, grid=GRID):
    """Reach time and ripple of the three cases over the (V_A, E) box, in parallel batches.

    Returns ``(V_A [m^3], E [Pa], {case: {"reach_time": (nE, nV), "ripple": (nE, nV)}})``."""
    VA = np.geomspace(*BOX["V_A"], grid[0])
    E = np.geomspace(*BOX["E"], grid[1])
    GV, GE = np.meshgrid(VA, E)
    out = {}
    for key, c in CASES.items():
        base = params.replace(**{k: v for k, v in c.items() if k != "model"})
        b = base.batch(base, V_A=GV.ravel(), E=GE.ravel())
        res = simulate_batch(b, model=c["model"], scenario="step", keep="none", on_failure="nan", flow=flow)
        out[key] = {k: res.metrics[k].reshape(GV.shape) for k in ("reach_time", "ripple")}
    return VA, E, out


def _fit(params, targets, free, cases, flow, starts=None, bounds=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)     # kept in result.warnings, reported below
        return fit_metrics(params, targets, free=free, cases=cases, bounds=bounds or BOX,
                           scenario={"kind": "step", "flow": flow}, starts=starts)


def reach_time_fits(params, flow):
    """Per case, the V_A that gives the paper's reach time at each E of :data:`E_PROBES`; and the
    joint (V_A, E) fit of all three reach times.  Returns ``(per_case, joint)``."""
    per_case = {}
    for key in CASES:
        tgt = [MetricTarget("reach_time", RESPONSE_TIMES[key], TIME_SIGMA, case=key)]
        per_case[key] = {E: _fit(params.replace(E=E), tgt, ("V_A",), {key: CASES[key]}, flow, starts=4,
                                 bounds={"V_A": V_A_RANGE})
                         for E in E_PROBES}
    targets = [MetricTarget("reach_time", RESPONSE_TIMES[k], TIME_SIGMA, case=k) for k in CASES]
    joint = _fit(params, targets, ("V_A", "E"), CASES, flow)
    return per_case, joint


def amplitude_fit(params, flow, VA, E, maps):
    """Fit (V_A, E) to both fluctuation amplitudes (original at the parameter set's d_r2, and
    contrast), starting from the best point of the map.  Returns ``(fit, start)``."""
    orig = "d_r2=0.8mm" if math.isclose(params.d_r2, 0.8e-3) else None
    r_o = maps[orig]["ripple"] if orig else None
    r_c = maps["contrast"]["ripple"]
    t_o, t_c = FLUCTUATION_AMPLITUDES["original"], FLUCTUATION_AMPLITUDES["contrast"]
    cost = ((r_c - t_c) / t_c) ** 2 + (((r_o - t_o) / t_o) ** 2 if r_o is not None else 0.0)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    start = params.replace(V_A=float(VA[j]), E=float(E[i]), allow_implausible=True)
    # the ripple jumps at the onset of the oscillation: search the neighbouring map cells
    # (quasi-random points, one parallel batch) before the local fit
    bounds = {"V_A": (float(VA[max(j - 1, 0)]), float(VA[min(j + 1, len(VA) - 1)])),
              "E": (float(E[max(i - 1, 0)]), float(E[min(i + 1, len(E) - 1)]))}
    cases = {"original": {"model": "original"}, "contrast": {"model": "contrast"}}
    targets = [MetricTarget("ripple", t_o, AMPLITUDE_SIGMA, case="original"),
               MetricTarget("ripple", t_c, AMPLITUDE_SIGMA, case="contrast")]
    return _fit(start, targets, ("V_A", "E"), cases, flow, starts=REFINE_STARTS, bounds=bounds), start


TITLE = "What the paper's numbers imply (calibration)"
"""Heading of the section in REPORT.md."""


def build(ctx, grid=GRID) -> Section:
    from ..plotting.calibration import plot_target_contours
    p, flow = ctx.params, ctx.flow
    if not ctx.is_table3:
        return Section("calibration", TITLE, "The section asks which E and V_A would make the paper's valve "
                       "reproduce the paper's reported reach times and fluctuation amplitudes; it does not apply "
                       "to another parameter set (changed: " + ", ".join(sorted(p.differences())) + "). Fit your "
                       "own measurements with `reliefvalve fit` (`reliefvalve_lti.calibrate`).")
    body = []
    VA, E, maps = scan(p, flow, grid)
    # -- reach times ------------------------------------------------------------------------------
    rt = np.stack([maps[k]["reach_time"] for k in CASES])
    lo_t, hi_t = 0.5 * min(RESPONSE_TIMES.values()), 2.0 * max(RESPONSE_TIMES.values())
    with np.errstate(invalid="ignore"):
        spread = np.nanmax(rt, axis=0) / np.nanmin(rt, axis=0) - 1.0
        near = np.all((rt >= lo_t) & (rt <= hi_t), axis=0)
    max_spread = float(np.nanmax(spread[near])) if np.any(near) else float(np.nanmax(spread))
    max_spread_all = float(np.nanmax(spread))
    ratio_paper = max(RESPONSE_TIMES.values()) / min(RESPONSE_TIMES.values())
    per_case, joint = reach_time_fits(p, flow)
    body += ["What the paper's reported numbers imply for the two parameters nobody measures well, the effective "
             "bulk modulus E and the volume V_A in front of the valve (everything else as "
             f"{'Table 3' if ctx.is_table3 else 'the given parameter set'}). Each reported number is a fit target "
             f"with a sigma of half a unit of its last printed digit ({TIME_SIGMA * 1e3:.2f} ms, "
             f"{AMPLITUDE_SIGMA / 1e6:.3f} MPa); the fits are `reliefvalve_lti.calibration.fit_metrics` "
             "(least squares on the compiled simulator, log-scaled parameters, 95 % intervals from the Jacobian "
             "at the optimum). Plausible E of mineral oil with some air: "
             f"{_gpa(E_PLAUSIBLE[0])} to {_gpa(E_PLAUSIBLE[1])} (pure oil about 1.5-1.8 GPa, lowered by "
             "undissolved air and hose compliance; survey: Gholizadeh, Burton, Schoenau, Int. J. Fluid Power "
             "12(3), 2011, 5-16).", "",
             "### Response times (Sec. 5.4)", "",
             f"Over the map (V_A {_ml(BOX['V_A'][0])} to {_ml(BOX['V_A'][1])}, E {_gpa(BOX['E'][0])} to "
             f"{_gpa(BOX['E'][1])}, {grid[0]} x {grid[1]} points, each a 0 -> {flow * 60e3:.0f} L/min step) the "
             f"reach times of the three valves at the same (V_A, E) differ by at most {100 * max_spread:.1f} % "
             f"where they lie between {lo_t * 1e3:.1f} and {hi_t * 1e3:.1f} ms ({int(np.sum(near))} points; "
             f"{100 * max_spread_all:.1f} % over the whole map, where tiny V_A make the poppets ring); "
             f"the paper's differ by a factor of {ratio_paper:.2f}. Each reported time alone fixes mainly "
             "V_A / E (the charging of chamber A); the V_A it needs at three bulk moduli:", "",
             "| case | paper | V_A at E = " + " | V_A at E = ".join(_gpa(e) for e in E_PROBES) +
             " | charging bound V_A <= E Q t / (0.98 p_s) at 0.8 GPa |",
             "|---|---|" + "---|" * len(E_PROBES) + "---|"]
    for key in CASES:
        cells = []
        for e in E_PROBES:
            f = per_case[key][e]
            ok = "" if f.reproduced else f" (reaches {_ms(f.achieved[0])})"
            cells.append(f"{_estimate(f, 'V_A', _ml)}{ok}")
        pb = p.replace(**{k: v for k, v in CASES[key].items() if k != "model"}).replace(E=0.8e9)
        ratio = RESPONSE_TIMES[key] / charging_time_bound(pb, flow=flow)
        body.append(f"| {LABEL[key]} | {RESPONSE_TIMES[key] * 1e3:.1f} ms | " + " | ".join(cells) +
                    f" | {_ml(pb.V_A * ratio)} |")
    body.append("")
    jv, je = joint.estimates["V_A"], joint.estimates["E"]
    res = joint.normalised_residuals
    ratio_txt = ""
    if abs(joint.correlation[0, 1]) > 0.99:
        ratio_txt = (f" (V_A and E correlate at {joint.correlation[0, 1]:+.4f}: the fit fixes only "
                     f"V_A / E = {jv.value / je.value * 1e15:.4g} mL/GPa)")
    body += [f"All three at once (free V_A and E, one set for the three valves): V_A = {_estimate(joint, 'V_A', _ml)}, "
             f"E = {_estimate(joint, 'E', _gpa)}{ratio_txt}; the fitted set gives "
             + ", ".join(f"{_ms(a)} for the {LABEL[t.case]} (paper {t.value * 1e3:.1f} ms, {r:+.0f} sigma)"
                         for a, t, r in zip(joint.achieved, joint.targets, res)) + "."]
    if joint.reproduced:
        verdict_t = ("One parameter set reproduces all three reach times within their rounding; "
                     + ("its E is plausible." if _plausible_E(je.value) else
                        f"its E = {_gpa(je.value)} lies outside the plausible {_gpa(E_PLAUSIBLE[0])} to "
                        f"{_gpa(E_PLAUSIBLE[1])}."))
    else:
        verdict_t = (f"No parameter set of the box reproduces the three reach times at once: the worst of them is "
                     f"missed by {np.max(np.abs(res)):.0f} sigma ({np.max(np.abs(joint.achieved - [t.value for t in joint.targets])) * 1e3:.1f} ms), "
                     f"because R2 changes the model's reach time by at most {100 * max_spread:.1f} % while the "
                     f"paper's times differ by a factor of {ratio_paper:.2f}. Separately, each is reproduced with a "
                     "plausible E" + (" (every row of the table above)" if all(
                         per_case[k][e].reproduced for k in CASES for e in E_PROBES if _plausible_E(e)) else
                         " only in some rows of the table above") + ".")
    body += ["", f"**{verdict_t}**", ""]
    if _diagnostics(joint):
        body += ["Fit diagnostics: " + "; ".join(_diagnostics(joint)) + ".", ""]
    # -- fluctuation amplitudes -------------------------------------------------------------------
    amp, start = amplitude_fit(p, flow, VA, E, maps)
    av, ae = amp.estimates["V_A"], amp.estimates["E"]
    rc = maps["contrast"]["ripple"]
    inband = (E >= E_PLAUSIBLE[0]) & (E <= E_PLAUSIBLE[1])
    max_c_pl = float(np.nanmax(rc[inband])) if np.any(inband) else float("nan")
    n_osc = int(np.sum(rc > 0.1 * FLUCTUATION_AMPLITUDES["contrast"]))
    ro = maps["d_r2=0.8mm"]["ripple"]
    removed = (rc > 0.1 * FLUCTUATION_AMPLITUDES["contrast"]) & (ro < 0.1 * FLUCTUATION_AMPLITUDES["original"])
    n_removed_pl = int(np.sum(removed & inband[:, None]))
    rel_miss = [(a - t.value) / t.value for a, t in zip(amp.achieved, amp.targets)]
    quiet_o = np.where(np.isfinite(ro), ro, np.inf) <= FLUCTUATION_AMPLITUDES["original"] + AMPLITUDE_SIGMA
    best_c_quiet = float(np.nanmax(np.where(quiet_o, rc, np.nan))) if np.any(quiet_o) else float("nan")
    body += ["### Fluctuation amplitudes (Sec. 5.3, experiment)", "",
             f"On the map the contrast valve's step response ends in a sustained oscillation (ripple of the last "
             f"20 ms above {_mpa(0.1 * FLUCTUATION_AMPLITUDES['contrast'])}) at {n_osc} of {rc.size} points; its "
             f"largest ripple with a plausible E is {_mpa(max_c_pl)}. Fitting (V_A, E) to both amplitudes "
             f"(original valve {_mpa(FLUCTUATION_AMPLITUDES['original'])}, contrast "
             f"{_mpa(FLUCTUATION_AMPLITUDES['contrast'])}) from the best map point (V_A = {_ml(start.V_A)}, "
             f"E = {_gpa(start.E)}): V_A = {_estimate(amp, 'V_A', _ml)}, E = {_estimate(amp, 'E', _gpa)}, giving "
             + ", ".join(f"{_mpa(a)} for the {t.case} valve ({r:+.1f} sigma)"
                         for a, t, r in zip(amp.achieved, amp.targets, amp.normalised_residuals)) + "."]
    if amp.reproduced and _plausible_E(ae.value):
        verdict_a = (f"A plausible set reproduces both amplitudes: E = {_gpa(ae.value)}, V_A = {_ml(av.value)} "
                     f"({av.value / p.V_A:.3g} times Table 3's V_A).")
    elif amp.reproduced:
        verdict_a = (f"Only an implausible set reproduces both amplitudes: E = {_gpa(ae.value)} lies outside "
                     f"{_gpa(E_PLAUSIBLE[0])} to {_gpa(E_PLAUSIBLE[1])}.")
    else:
        verdict_a = ("No set found reproduces both amplitudes: the best fit misses them by "
                     + " and ".join(f"{100 * m:+.0f} %" for m in rel_miss)
                     + f" ({np.max(np.abs(amp.normalised_residuals)):.0f} sigma).")
    body += ["", f"**{verdict_a}**", "",
             f"On the map, where the original valve's ripple stays at or below the paper's "
             f"{_mpa(FLUCTUATION_AMPLITUDES['original'])}, the contrast valve's ripple reaches at most "
             f"{_mpa(best_c_quiet)} (paper {_mpa(FLUCTUATION_AMPLITUDES['contrast'])})"
             + (", so no map point gives both amplitudes." if best_c_quiet < FLUCTUATION_AMPLITUDES["contrast"]
                - AMPLITUDE_SIGMA else "."), "",
             f"The paper's qualitative finding, an oscillating contrast valve whose oscillation the orifice "
             f"removes (contrast ripple above {_mpa(0.1 * FLUCTUATION_AMPLITUDES['contrast'])}, original at "
             f"d_r2 = 0.8 mm below {_mpa(0.1 * FLUCTUATION_AMPLITUDES['original'])}), holds at {n_removed_pl} of the "
             f"{int(np.sum(inband)) * len(VA)} map points with a plausible E.", ""]
    if _diagnostics(amp):
        body += ["Fit diagnostics: " + "; ".join(_diagnostics(amp)) + ".", ""]
    # -- figure -------------------------------------------------------------------------------------
    ax = plot_target_contours(
        VA * 1e6, E / 1e9,
        {f"{LABEL[k]}: {RESPONSE_TIMES[k] * 1e3:.1f} ms": (maps[k]["reach_time"] * 1e3, RESPONSE_TIMES[k] * 1e3)
         for k in CASES},
        shade=(maps["contrast"]["ripple"] / 1e6, 0.1 * FLUCTUATION_AMPLITUDES["contrast"] / 1e6,
               "contrast valve oscillates"),
        band=(E_PLAUSIBLE[0] / 1e9, E_PLAUSIBLE[1] / 1e9, "plausible E"),
        points={"reach-time fit": (jv.value * 1e6, je.value / 1e9), "amplitude fit": (av.value * 1e6, ae.value / 1e9),
                "Table 3": (p.V_A * 1e6, p.E / 1e9)},
        xlabel="chamber A volume $V_A$ [mL]", ylabel="bulk modulus $E$ [GPa]")
    ax.set_title("Where the paper's reach times lie in (V_A, E): one contour per valve", fontsize=10)
    fname = ctx.save_figure(ax.figure, "calibration_paper_numbers.png")
    body += [f"![paper numbers in (V_A, E)]({fname})", "",
             f"Simulations: {joint.n_simulations} for the joint reach-time fit, {amp.n_simulations} for the "
             f"amplitude fit, {3 * rt[0].size} for the map.", ""]
    ctx.cache["calibration"] = {"joint": joint, "per_case": per_case, "amplitude": amp, "map": (VA, E, maps),
                                "max_spread": max_spread}
    return Section("calibration", TITLE, "\n".join(body))
