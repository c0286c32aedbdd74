"""Report section "simulation": the nonlinear model of Eqs. (8)-(18) against Sec. 5 of the paper.

Figures 15 and 17-21, the comparison of response times and fluctuation amplitudes
with the paper (:func:`paper_comparison`, with model-computed bounds where Table 3
cannot produce the paper's number), the chamber-volume alternatives shown beside
Table 3, the stability of the paper's fixed-step solver, and the linear-vs-nonlinear
check.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import Section, Verdict
from .. import simulation as sim
from ..errors import SimulationError
from ..linear_model import poles
from ..lti import damping_ratio
from ..paper_values import RESPONSE_TIMES, FLUCTUATION_AMPLITUDES
from ..parameters import resolve_params
from ..steady_state import static_characteristic, cracking_pressures, resolve_flow
from ..units import to_lpm, from_lpm, to_mm, to_mpa
from ..export import json_ready

STEP_CASES = [
    ("fig17_step_contrast.png", "Fig. 17", "contrast", None, "contrast"),
    ("fig18_step_dr2_1.6mm.png", "Fig. 18", "original", 1.6e-3, "d_r2=1.6mm"),
    ("fig19_step_dr2_1.2mm.png", "Fig. 19", "original", 1.2e-3, None),
    ("fig20_step_dr2_1.0mm.png", "Fig. 20", "original", 1.0e-3, None),
    ("fig21_step_dr2_0.8mm.png", "Fig. 21", "original", 0.8e-3, "d_r2=0.8mm"),
]
"""(file, paper figure, model, d_r2 [m] or None for the parameter set's own, key in RESPONSE_TIMES)."""

V_A_ALTERNATIVES = (150e-6, 15e-6)
"""Chamber-A volumes shown beside Table 3's 1500 mL [m^3]: the printed value read with
its decimal point moved by one and two places (a misprint hypothesis, not a fit)."""


def step_results(params=None, *, flow=None):
    """The step scenarios of Figs. 17-21 (keyed by figure file name); ``flow`` [m^3/s]."""
    params = resolve_params(params)
    out = {}
    for fname, _fig, model, d_r2, _key in STEP_CASES:
        p = params if d_r2 is None else params.replace(d_r2=d_r2)
        out[fname] = sim.simulate_step(p, model=model, flow=flow)
    return out


def ramp_results(params=None, *, flow=None):
    """The ramp scenario of Fig. 15 for both valves; ``flow`` [m^3/s]."""
    return {m: sim.simulate_ramp(params, model=m, flow=flow) for m in ("original", "contrast")}


def _fmt_pole(z):
    return f"{z.real:.3g} rad/s" if abs(z.imag) < 1e-9 * abs(z) else f"{z.real:.3g} +- {abs(z.imag):.3g}j rad/s"


def _fmt_ms(v):
    return "n/a" if not np.isfinite(v) else f"{v * 1e3:.2f} ms"


def _fmt_mpa(v):
    if not np.isfinite(v):
        return "n/a"
    return f"{to_mpa(v):.3g} MPa" if abs(v) >= 1e3 else f"{v:.2g} Pa"


def build(ctx) -> Section:
    from ..plotting.timeresp import plot_time_response, plot_pq_ramp, plot_responses
    p, flow = ctx.params, ctx.flow
    pname = "Table 3" if ctx.is_table3 else "the given parameter set"
    body, verdicts, readme = [], [], []
    # -- solver and its accuracy ----------------------------------------------------------------
    ref = sim.simulate_step(p, model="contrast", flow=flow, rtol=1e-11, atol=1e-11)
    steps = step_results(p, flow=flow)
    default = steps["fig17_step_contrast.png"]
    err = float(np.max(np.abs(default.p_s - ref.p_s)) / abs(ref.metrics["final_p_s"]))
    body += ["Nonlinear model of Eqs. (8)-(18), both valves, seat contact as a hybrid model with located "
             "impact and lift-off events (see `reliefvalve_lti.nonlinear_model`). Solver: compiled RODAS4 "
             f"(L-stable Rosenbrock, order 4), rtol = {sim.DEFAULT_RTOL:g}, atol = {sim.DEFAULT_ATOL:g} "
             f"(relative to 10 MPa / 1 mm / 1 m/s). Against a reference at rtol = 1e-11 the step response of "
             f"the contrast valve differs by at most {err:.1e} of the final p_s "
             f"({default.solver['n_accepted']} steps, {default.solver['wall_time'] * 1e3:.1f} ms).", ""]
    # -- Fig. 15: ramps -----------------------------------------------------------------------
    ramps = ramp_results(p, flow=flow)
    cr = cracking_pressures(p)
    diff_ramps = float(np.max(np.abs(ramps["original"].p_s - ramps["contrast"].p_s)))
    ro = ramps["original"]
    q_crack = float(ro.flow[np.argmax(ro.p_s >= cr.pilot)])
    char = static_characteristic(p, flows=from_lpm(np.linspace(0.05, to_lpm(flow) * 1.05, 300)))
    lines = plot_pq_ramp([ramps["original"], ramps["contrast"]], static=char, figsize=(6.6, 4.6),
                         labels=[f"original (with R2), 0 -> {to_lpm(flow):.4g} L/min in 1 s",
                                 f"contrast (no R2), 0 -> {to_lpm(flow):.4g} L/min in 1 s"],
                         flow_range=(0, to_lpm(flow) * 1.05),
                         p_range=(to_mpa(0.9 * cr.pilot), to_mpa(1.03 * ramps["original"].metrics["peak_p_s"])))
    ax = lines[0].axes
    fig = ax.figure
    lines[0].set_linewidth(3.0)
    lines[0].set_alpha(0.6)
    ax.text(0.02, 0.97, f"the two ramps overlap: largest difference {to_mpa(diff_ramps):.3f} MPa\n"
            f"chamber A charges (dp_s/dt <= E Q / V_A) until p_s reaches the pilot cracking\n"
            f"pressure {to_mpa(cr.pilot):.2f} MPa, at {to_lpm(q_crack):.1f} L/min on this ramp", transform=ax.transAxes,
            fontsize=8, va="top")
    ax.set_title(f"Fig. 15: p-Q characteristic from a flow ramp ({pname})")
    f15 = ctx.save_figure(fig, "fig15_pq_characteristic.png")
    dev = {m: r.static_deviation(flow / 3) for m, r in ramps.items()}
    body += ["### Flow ramp, p-Q characteristic (Fig. 15)", "",
             f"![Fig. 15]({f15})", "",
             f"The flow rises from 0 to {to_lpm(flow):.0f} L/min in 1 s (the paper gives no rate). "
             f"Above {to_lpm(flow) / 3:.0f} L/min the simulated p_s stays within "
             f"{100 * dev['original']:.3f} % (original) and {100 * dev['contrast']:.3f} % (contrast) of the "
             f"static curve: the lag of the large chamber A, which the linear model predicts as "
             f"rate x C A^-2 B (tested to 0.2 %). Below that the curve starts with chamber A charging at "
             f"E Q / V_A until the pilot cracks ({to_mpa(cr.pilot):.2f} MPa, reached at {to_lpm(q_crack):.1f} L/min "
             f"on this ramp). The two valves' ramps differ by at "
             f"most {to_mpa(diff_ramps):.3f} MPa; neither fluctuates at the rated point (ripple of the last 20 ms: "
             f"{ramps['original'].metrics['ripple']:.2g} Pa and {ramps['contrast'].metrics['ripple']:.2g} Pa).", ""]
    verdicts.append(Verdict("Fig. 15: p-Q characteristic barely changed by R2", "curves nearly equal",
                            f"ramps differ by <= {to_mpa(diff_ramps):.3f} MPa", "reproduced",
                            ""))
    verdicts.append(Verdict("Fig. 15: contrast p-Q curve fluctuates", "significant fluctuations",
                            f"ripple {ramps['contrast'].metrics['ripple']:.2g} Pa at {to_lpm(flow):.4g} L/min", "differs",
                            f"the linear model of the contrast valve ({pname}) is stable, and so is the simulated ramp"))
    # -- Figs. 17-21: steps ------------------------------------------------------------------------
    body += [f"### Flow step 0 -> {to_lpm(flow):.4g} L/min at 50 ms (Figs. 17-21)", "",
             "| figure | valve | d_r2 | reach time (98 %) | settling (+-2 %) | overshoot | final p_s | ripple | "
             "paper response time |", "|---|---|---|---|---|---|---|---|---|"]
    for fname, figlabel, model, d_r2, key in STEP_CASES:
        r = steps[fname]
        paper_t = RESPONSE_TIMES.get(key) if key else None
        d_txt = "no R2" if model == "contrast" else f"d_r2 = {to_mm(r.params.d_r2):.1f} mm"
        lines = plot_time_response(r, paper_reach_time=paper_t)
        fig = lines["p_s"].figure
        lines["p_s"].axes.set_title(f"{figlabel}: step 0 -> {to_lpm(flow):.0f} L/min, {model} valve ({d_txt})")
        ctx.save_figure(fig, fname)
        m = r.metrics
        body.append(f"| {figlabel} | {model} | {'-' if model == 'contrast' else f'{to_mm(r.params.d_r2):.1f} mm'} | "
                    f"{_fmt_ms(m['reach_time'])} | {_fmt_ms(m['settling_time'])} | {100 * m['overshoot']:.2f} % | "
                    f"{to_mpa(m['final_p_s']):.3f} MPa | {m['ripple']:.2g} Pa | "
                    f"{'-' if paper_t is None else f'{paper_t * 1e3:.1f} ms'} |")
    body.append("")
    for fname, figlabel, *_ in STEP_CASES:
        body.append(f"![{figlabel}]({fname})")
    body.append("")
    # overlay of p_s for all cases
    drawn = plot_responses([steps[c[0]] for c in STEP_CASES],
                           ["contrast (no R2)"] + [f"original, d_r2 = {to_mm(c[3]):.1f} mm" for c in STEP_CASES[1:]],
                           quantities=("p_s", "x", "y"), t_range=(0.072, 0.095))
    drawn["p_s"][0].axes.set_title("All step cases, zoom on the opening transient (72-95 ms)")
    fo = ctx.save_figure(drawn["p_s"][0].figure, "step_overlay.png")
    body += [f"![overlay]({fo})", ""]
    # -- comparison with the paper ---------------------------------------------------------------
    results = {"contrast": steps["fig17_step_contrast.png"], "d_r2=1.6mm": steps["fig18_step_dr2_1.6mm.png"],
               "d_r2=0.8mm": steps["fig21_step_dr2_0.8mm.png"],
               "original": steps["fig21_step_dr2_0.8mm.png"] if p.d_r2 == 0.8e-3 else sim.simulate_step(p, model="original", flow=flow)}
    rows = paper_comparison(p, flow=flow, results=results)
    body += ["### Comparison with Sec. 5 of the paper", "",
             f"| item | paper | toolkit ({pname}) | verdict | why |", "|---|---|---|---|---|"]
    for row in rows:
        unit = (lambda v: f"{v * 1e3:.2f} ms") if row.unit == "s" else _fmt_mpa
        body.append(f"| {row.item} ({row.source}) | {unit(row.paper)} | {unit(row.toolkit)} | {row.verdict} | "
                    f"{row.reason or '-'} |")
        verdicts.append(Verdict(row.item, unit(row.paper), unit(row.toolkit), row.verdict, row.reason))
    body += ["", f"Simulated ripples below the integration error ({err * abs(ref.metrics['final_p_s']):.2g} Pa, "
             f"the largest p_s difference from the rtol = 1e-11 reference above) are zero within the solver's "
             f"accuracy: the simulated valves do not oscillate at the rated point."]
    bound = sim.charging_time_bound(p, flow=flow)
    reach = {k: results[k].metrics["reach_time"] for k in ("contrast", "d_r2=1.6mm", "d_r2=0.8mm")}
    spread = max(reach.values()) - min(reach.values())
    verdicts.append(Verdict("R2 lengthens the response time (Sec. 5.4)", "9.9 -> 12.5 -> 31.6 ms",
                            f"{reach['contrast'] * 1e3:.2f} / {reach['d_r2=1.6mm'] * 1e3:.2f} / "
                            f"{reach['d_r2=0.8mm'] * 1e3:.2f} ms", "differs",
                            f"all within {spread * 1e3:.2f} ms of each other: the charging of chamber A "
                            f"(>= {bound * 1e3:.1f} ms) dominates"))
    pl_c = poles(p, flow=flow, model="contrast")
    verdicts.append(Verdict("contrast valve unstable (Sec. 5.3 conclusion)", "unstable",
                            f"step settles, ripple {results['contrast'].metrics['ripple']:.2g} Pa", "differs",
                            f"linear poles all stable (largest real part {np.max(pl_c.real):.0f} rad/s) and the "
                            f"nonlinear step response settles"))
    body += ["", f"Bound used above (Eq. 8): until p_s first reaches 98 % of its final value, the outflows are "
             f"non-negative and the main poppet has only moved up, so dp_s/dt <= E Q / V_A = "
             f"{to_mpa(p.E * flow / p.V_A):.0f} MPa/s and the reach time is at least "
             f"V_A 0.98 p_s / (E Q) = {bound * 1e3:.2f} ms for every valve variant with V_A = "
             f"{p.V_A * 1e3:.4g} L. The simulated reach times exceed it by "
             f"{(min(reach.values()) - bound) * 1e3:.2f} to {(max(reach.values()) - bound) * 1e3:.2f} ms.", ""]
    # -- beside Table 3: other chamber A volumes -------------------------------------------------------
    body += ["### Beside Table 3: other chamber-A volumes (not substituted)", "",
             f"Table 3's V_A = 1500 mL makes chamber A's charging dominate every step response. Shown beside "
             f"it, never replacing it: V_A read with its decimal point moved by one and two places "
             f"({', '.join(f'{v * 1e6:.0f} mL' for v in V_A_ALTERNATIVES)}), a misprint hypothesis chosen before "
             f"simulating, not fitted to a paper number. Everything else is {pname}.", "",
             "| V_A | valve | reach time | ripple (last 20 ms) | oscillation | largest linear pole real part |",
             "|---|---|---|---|---|---|"]
    alt_rows = []
    for V_A in (p.V_A,) + tuple(v for v in V_A_ALTERNATIVES if v != p.V_A):
        pa = p.replace(V_A=V_A, allow_implausible=True)
        for label, model, d in (("contrast", "contrast", None), ("original, d_r2 = 1.6 mm", "original", 1.6e-3),
                                ("original, d_r2 = 0.8 mm", "original", 0.8e-3)):
            pp = pa if d is None else pa.replace(d_r2=d)
            try:
                r = sim.simulate_step(pp, model=model, flow=flow)
                m = r.metrics
            except SimulationError as exc:
                body.append(f"| {V_A * 1e6:.0f} mL | {label} | failed: {exc} | | | |")
                continue
            pr = float(np.max(poles(pp, flow=flow, model=model).real))
            osc = "-" if not np.isfinite(m["oscillation_frequency"]) else f"{m['oscillation_frequency'] / (2 * math.pi):.0f} Hz"
            alt_rows.append((V_A, label, m))
            body.append(f"| {V_A * 1e6:.0f} mL{f' ({pname})' if V_A == p.V_A else ''} | {label} | "
                        f"{_fmt_ms(m['reach_time'])} | {_fmt_mpa(m['ripple'])} | {osc} | {pr:.0f} rad/s |")
    body += ["", "No chamber-A volume reproduces the paper's pattern: a smaller V_A shortens every response "
             "alike (R2 does not separate them), and where the valve becomes unstable it does so with and "
             "without R2.", ""]
    # -- the paper's solver ----------------------------------------------------------------------
    body += ["### The paper's solver: fixed-step Runge-Kutta at 1e-6 s", "",
             "| case | pole limiting the step | largest stable step of Dormand-Prince | 1e-6 s stable? | run |",
             "|---|---|---|---|---|"]
    stiff_rows = []
    for fname, figlabel, model, d_r2, _key in STEP_CASES:
        pp = p if d_r2 is None else p.replace(d_r2=d_r2)
        s = sim.stiffness_report(pp, flow=flow, model=model)
        try:
            rf = sim.simulate_step(pp, model=model, flow=flow, method="fixed-rk")
            outcome = f"completes; max |p_s - p_s(RODAS4)| = {_fmt_mpa(np.max(np.abs(rf.p_s - steps[fname].p_s)))}"
        except SimulationError as exc:
            outcome = "diverges (SimulationError: " + str(exc).split(": ", 1)[-1] + ")"
        outcome = outcome.replace("|", "\\|")         # a bar inside a table cell (|p_s - ...|) ends the cell
        stiff_rows.append((figlabel, s, outcome))
        body.append(f"| {figlabel} ({model}{'' if model == 'contrast' else f', d_r2 = {to_mm(pp.d_r2):.1f} mm'}) | "
                    f"{_fmt_pole(s['limiting_pole'])} | {s['dt_limit'] * 1e6:.3g} us | "
                    f"{'yes' if s['stable'] else 'no'} | {outcome} |")
    n_unstable = sum(1 for _, s, _o in stiff_rows if not s["stable"])
    body += ["", "The stiffness comes from the equalisation of chambers B and C through R2 (pole near "
             "-E G_r (1/V_B + 1/V_C), growing as d_r2^4); an explicit method must keep dt |lambda| below "
             f"{sim.DP_REAL_STABILITY:.3f}.", ""]
    verdicts.append(Verdict("paper's solver (fixed-step RK, 1e-6 s, Sec. 5.1)", "used for Figs. 15-21",
                            f"unstable for {n_unstable} of {len(stiff_rows)} step cases",
                            "differs" if n_unstable else "reproduced",
                            "; ".join(f"{f}: dt limit {s['dt_limit'] * 1e6:.2g} us" for f, s, _ in stiff_rows
                                      if not s["stable"])))
    # -- linear vs nonlinear -------------------------------------------------------------------------
    lin = {m: sim.linear_step_comparison(p, model=m, flow=flow) for m in ("original", "contrast")}
    body += ["### Linear vs nonlinear: a 1 % flow step at the operating point", "",
             "| valve | p_s | y | x |", "|---|---|---|---|"]
    for m, c in lin.items():
        e = c["rel_error"]
        body.append(f"| {m} | {100 * e['p_s']:.3f} % | {100 * e['y']:.3f} % | {100 * e['x']:.3f} % |")
    body += ["", "Largest difference between the nonlinear response and the linear model's "
             "(`control.forced_response`) over 50 ms, relative to the largest linear deviation.", ""]
    worst = max(max(c["rel_error"].values()) for c in lin.values())
    verdicts.append(Verdict("linear model = nonlinear model for small steps", "(assumed, Sec. 2.4)",
                            f"within {100 * worst:.2f} % for a 1 % step", "reproduced" if worst < 0.01 else "differs",
                            "" if worst < 0.01 else f"difference {100 * worst:.2f} %"))
    ctx.cache["simulation"] = {"steps": steps, "ramps": ramps, "comparison": rows}
    # -- README bullets -----------------------------------------------------------------------------
    rc = {r.item: r for r in rows}
    paper_rt = " / ".join(f"{RESPONSE_TIMES[k] * 1e3:.1f}" for k in ("contrast", "d_r2=1.6mm", "d_r2=0.8mm"))
    paper_fa = " / ".join(f"{to_mpa(FLUCTUATION_AMPLITUDES[k]):.2f}" for k in ("original", "contrast"))
    decay = " / ".join(f"{rc[f'fluctuation amplitude, {k} valve'].extra['slowest_pole_real']:.0f}"
                       for k in ("original", "contrast"))
    stiffest = min(stiff_rows, key=lambda row: row[1]["lambda_max"].real)
    readme = "\n".join([
        f"- Nonlinear step 0 -> {to_lpm(flow):.0f} L/min ({pname}): p_s reaches 98 % in "
        f"{reach['contrast'] * 1e3:.1f} ms (contrast), {reach['d_r2=1.6mm'] * 1e3:.1f} ms (d_r2 = 1.6 mm), "
        f"{reach['d_r2=0.8mm'] * 1e3:.1f} ms (d_r2 = 0.8 mm); paper {paper_rt} ms. With V_A = {p.V_A * 1e3:.4g} L "
        f"chamber A alone needs >= {bound * 1e3:.1f} ms to charge, so the response time is set by chamber A, "
        f"not by R2 (the three differ by {spread * 1e3:.2f} ms).",
        f"- Fluctuation amplitude at {to_lpm(flow):.0f} L/min: {_fmt_mpa(results['original'].metrics['ripple'])} "
        f"(original) and {_fmt_mpa(results['contrast'].metrics['ripple'])} (contrast) in simulation, vs {paper_fa} MPa "
        f"measured: both linear models are stable (slowest decay rates {decay} rad/s).",
        f"- The paper's fixed-step RK at 1e-6 s is unstable for {n_unstable} of the {len(stiff_rows)} step cases "
        f"(the R2 pole reaches {stiffest[1]['lambda_max'].real:.2g} rad/s in {stiffest[0]}); the compiled "
        f"RODAS4 solver runs a 0.15 s step in about {default.solver['wall_time'] * 1e3:.0f} ms.",
        f"- Linear and nonlinear models agree within {100 * worst:.2f} % for a 1 % flow step; a 1 s ramp follows "
        f"the static curve within {100 * max(dev.values()):.3f} % above {to_lpm(flow) / 3:.0f} L/min.",
    ])
    return Section("simulation", "Nonlinear simulation (Eqs. 8-18, Sec. 5)", "\n".join(body),
                   figures=[n for n in ctx.written if n.startswith(("fig15", "fig17", "fig18", "fig19", "fig20",
                                                                    "fig21", "step_overlay"))],
                   verdicts=verdicts, readme=readme)


# -- the comparison with Sec. 5 of the paper -------------------------------------------------------
@dataclass(frozen=True)
class ComparisonRow:
    """One line of the comparison with Sec. 5 of the paper (SI values)."""

    item: str
    paper: float
    toolkit: float
    unit: str
    verdict: str
    reason: str
    source: str
    extra: dict = field(default_factory=dict)

    @json_ready
    def to_dict(self):
        """JSON-ready dict: the fields, with ``extra`` merged in."""
        return {"item": self.item, "paper": self.paper, "toolkit": self.toolkit, "unit": self.unit,
                "verdict": self.verdict, "reason": self.reason, "source": self.source, **self.extra}


def paper_comparison(params=None, *, flow=None, results: dict | None = None,
                     time_tol: float = 0.05e-3, amplitude_tol: float = 0.005e6) -> list:
    """Response times (Sec. 5.4) and fluctuation amplitudes (Sec. 5.3) against the model.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (the paper's d_r2 = 1.6 mm case replaces only ``d_r2``).
    flow : float, optional
        The step's final flow [m^3/s]; default the operating flow (the rated flow; 90 L/min for Table 3).
    results : dict, optional
        Precomputed step results ``{"contrast": r, "d_r2=1.6mm": r, "d_r2=0.8mm": r,
        "original": r}`` (original = ``params`` itself); computed when missing.
    time_tol, amplitude_tol : float
        A value within this distance of the paper's counts as reproduced [s, Pa];
        default half a unit of the last printed digit (0.1 ms, 0.01 MPa).

    Returns
    -------
    list of ComparisonRow
        Response times: toolkit ``reach_time`` with the chamber-A charging bound
        :func:`reliefvalve_lti.simulation.charging_time_bound` in ``extra``; fluctuation
        amplitudes: toolkit ``ripple`` with the linear model's slowest decay rate in ``extra``.
    """
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    results = dict(results or {})
    cases = {"contrast": ("contrast", p), "d_r2=1.6mm": ("original", p.replace(d_r2=1.6e-3)),
             "d_r2=0.8mm": ("original", p.replace(d_r2=0.8e-3)), "original": ("original", p)}
    for key, (model, pp) in cases.items():
        if key not in results:
            results[key] = sim.simulate_step(pp, model=model, flow=flow)
    rows = []
    for key, paper in RESPONSE_TIMES.items():
        model, pp = cases[key]
        r = results[key]
        ours = r.metrics["reach_time"]
        bound = sim.charging_time_bound(pp, flow=flow)
        ok = abs(ours - paper) <= time_tol
        if ok:
            reason = ""
        elif bound > paper:
            reason = (f"chamber A alone needs >= V_A 0.98 p_s/(E Q) = {bound * 1e3:.1f} ms to charge "
                      f"(V_A = {pp.V_A * 1e3:.4g} L, E = {to_mpa(pp.E):.0f} MPa, Q = {to_lpm(flow):.0f} L/min); "
                      f"a reach time of {paper * 1e3:.1f} ms needs V_A <= "
                      f"{pp.E * flow * paper / (0.98 * r.metrics['final_p_s']) * 1e3:.3g} L")
        else:
            reason = (f"{(ours - paper) * 1e3:+.1f} ms; the model's reach time is set by chamber A for every "
                      f"variant (charging bound {bound * 1e3:.1f} ms), not by R2")
        label = {"contrast": "contrast valve", "d_r2=1.6mm": "original, d_r2 = 1.6 mm",
                 "d_r2=0.8mm": "original, d_r2 = 0.8 mm"}[key]
        fig = {"contrast": "Fig. 17", "d_r2=1.6mm": "Fig. 18", "d_r2=0.8mm": "Fig. 21"}[key]
        rows.append(ComparisonRow(f"response time, {label}", paper, ours, "s",
                                  "reproduced" if ok else "differs", reason, f"Sec. 5.4, {fig}",
                                  {"charging_bound": bound}))
    for key, paper in FLUCTUATION_AMPLITUDES.items():
        model = key
        r = results["original" if key == "original" else "contrast"]
        pl = poles(p, flow=flow, model=model)
        slowest = float(np.max(pl.real))
        damping = float(np.min(damping_ratio(pl)))          # zeta = -Re(p)/|p|, 0 at the origin
        ours = r.metrics["ripple"]
        ok = abs(ours - paper) <= amplitude_tol
        t_settle = r.profile.t_end - sim.WINDOW - r.t_step
        reason = "" if ok else (
            f"the linear model at {to_lpm(flow):.4g} L/min is stable (slowest pole real part {slowest:.0f} rad/s, least "
            f"damping ratio {damping:.3f}): a disturbance decays by exp({slowest:.0f} x {t_settle * 1e3:.0f} ms) "
            f"= {math.exp(slowest * t_settle):.1e} before the last 20 ms; the simulated ripple is "
            f"{ours:.2g} Pa. The paper's amplitude is measured (experiment), not simulated")
        rows.append(ComparisonRow(f"fluctuation amplitude, {key} valve", paper, ours, "Pa",
                                  "reproduced" if ok else "differs", reason, "Sec. 5.3 (experiment)",
                                  {"slowest_pole_real": slowest, "least_damping_ratio": damping}))
    return rows
