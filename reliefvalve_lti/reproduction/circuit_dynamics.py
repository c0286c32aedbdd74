"""Report section "circuit_dynamics": the valve in its circuit, simulated (Eqs. 8-18 with the inlet line).

The circuit is the one of the "circuit" section (:mod:`reliefvalve_lti.reproduction.circuit`): the
paper's 1.5 L inlet volume taken as a rigid line of equal volume in a :data:`~.circuit.BORE` bore,
fed by an ideal-flow pump, ending in the valve's own chamber :data:`~.circuit.CHAMBER` (V_A).  The
section simulates the paper's step responses (Figs. 17-21: 0 -> rated flow at 50 ms, run to
:data:`STEP_END` so that a sustained oscillation can be told from a decaying one) for the contrast
valve and d_r2 = 1.6 / 0.8 mm with :func:`reliefvalve_lti.simulation.simulate_batch` (``circuit=``),
sets their reach times, fluctuation amplitudes (at the valve and at the pump), impacts, chatter
flags and dominant frequencies beside the paper's numbers and beside the isolated valve (lumped
1.5 L, the "simulation" section's runs), and draws the bifurcation diagram
(:func:`reliefvalve_lti.hysteresis.hysteresis_sweep`) of the valve across a line length where
the coupled linear model loses its stability.  Every statement is generated from the numbers.
"""
from __future__ import annotations

import math

import numpy as np

from . import Section, Verdict
from .circuit import BORE, CHAMBER, MAP_DR2, ranges_text
from .simulation import STEP_CASES
from .. import simulation as sim
from ..simulation.metrics import CHATTER_IMPACTS
from ..circuit import Circuit
from ..hysteresis import DEFAULT_DISTURBANCE, hysteresis_sweep
from ..linear_model import poles
from ..lti import damping_ratio
from ..paper_values import FLUCTUATION_AMPLITUDES, RESPONSE_TIMES
from ..parameters import ValveParameters, resolve_params
from ..steady_state import resolve_flow
from ..units import to_lpm, to_mm, to_mpa

TITLE = "The valve in its circuit: nonlinear dynamics"
"""Heading of the section in REPORT.md."""

STEP_END = 0.6
"""End of the step runs with the line [s]: 0.55 s after the step, about 500 periods of the line
mode, so that the last window shows the settled limit cycle (or its absence)."""

GROWTH_LAG = 0.1
"""The fluctuation of the last window is compared with that of the window this much earlier [s]
(a ratio near 1: sustained; below 1: decaying; above 1: still growing)."""

SUSTAINED = 0.9
"""Ratio of the two windows' peak-to-peak (:data:`GROWTH_LAG`) at or above which a fluctuation is
called sustained [-]."""

TIME_TOL = 0.05e-3
"""A reach time within this distance of the paper's counts as reproduced [s] (half a unit of the
paper's last printed digit, as in :func:`~reliefvalve_lti.reproduction.simulation.paper_comparison`)."""

AMPLITUDE_TOL = 0.005e6
"""A fluctuation amplitude within this distance of the paper's counts as reproduced [Pa] (half a
unit of the last printed digit)."""

SCAN_LENGTHS = np.linspace(0.3, 2.0, 35)
"""Line lengths [m] over which the linear model locates the boundary the bifurcation sweep crosses."""

SWEEP_STEP = 0.03
"""Grid step of the line-length sweep [m]."""

SWEEP_POINTS = 7
"""Values of the line-length sweep (centred on the linear boundary, rounded to 1 cm)."""

SWEEP_DWELL = 0.1
"""Dwell of each sweep point [s] (extended up to 4 x while the amplitude drifts)."""

CASES = [c for c in STEP_CASES if c[4] is not None]
"""The step cases the paper gives a response time for: (figure file of the isolated-valve run, paper
figure, model, d_r2 [m] or None, key in RESPONSE_TIMES): contrast, d_r2 = 1.6 mm, d_r2 = 0.8 mm."""

LABELS = {"contrast": "contrast (no R2)", "d_r2=1.6mm": "d_r2 = 1.6 mm", "d_r2=0.8mm": "d_r2 = 0.8 mm"}
"""How the report names the cases of :data:`CASES` (by their key in RESPONSE_TIMES)."""


def _params(p, model, d_r2):
    return p if model == "contrast" or d_r2 is None else p.replace(d_r2=d_r2)


def step_runs(params=None, *, circuit, flow=None, t_end=STEP_END):
    """The step responses of :data:`CASES` with the inlet line: ``{key: SimulationResult}``.

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, with its own chamber as ``V_A``; default Table 3.
    circuit : Circuit
        The inlet line.
    flow : float, optional
        Pump flow after the step [m^3/s]; default the valve's rated flow.
    t_end : float
        End of the runs [s].

    Returns
    -------
    dict
        One full :class:`~reliefvalve_lti.simulation.SimulationResult` (with ``p_pump``) per case key,
        from two :func:`~reliefvalve_lti.simulation.simulate_batch` calls (one per model).
    """
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    out = {}
    for model in ("contrast", "original"):
        cases = [c for c in CASES if c[2] == model]
        batch = ValveParameters.batch(params, d_r2=np.array([_params(params, model, c[3]).d_r2 for c in cases]))
        res = sim.simulate_batch(batch, model=model, circuit=circuit, flow=flow, keep="all", t_end=t_end)
        for i, c in enumerate(cases):
            out[c[4]] = res[i]
    return out


def window_ptp(t, x, *, end=None, window=sim.WINDOW):
    """Peak-to-peak of ``x`` over the ``window`` before ``end`` (default the end of the run) [unit of x]."""
    end = t[-1] if end is None else end
    sel = (t >= end - window) & (t <= end)
    return float(np.ptp(x[sel]))


def _least(pl):
    """Least damping ratio and ``|p|`` of the least damped pole, per row."""
    z = np.where(np.isnan(pl), np.inf, damping_ratio(pl))
    i = np.argmin(z, axis=-1)
    zi = np.take_along_axis(z, i[..., None], -1)[..., 0]
    wi = np.abs(np.take_along_axis(pl, i[..., None], -1)[..., 0])
    return zi, wi


def sweep_values(params=None, *, flow=None, scan=SCAN_LENGTHS, step=SWEEP_STEP, points=SWEEP_POINTS):
    """Line lengths of the bifurcation sweep [m], or None when the linear model does not lose its
    stability over ``scan``.

    Among the lengths where the least damping ratio of the coupled valve + line model (original
    valve, ``params`` with its own chamber) changes from positive to negative along ``scan``, the one
    followed by the fastest growth (the most negative ``zeta |p|`` within the next three scan points)
    is taken; its linearly interpolated boundary, rounded to 1 cm, is the centre of ``points``
    values ``step`` apart.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow [m^3/s]; default the valve's rated flow.
    scan : array_like
        Line lengths searched [m].
    step : float
        Grid step of the sweep [m].
    points : int
        Number of values.

    Returns
    -------
    (ndarray, ndarray, ndarray) or None
        ``(values, zeta over scan, |p| over scan)``.
    """
    params = resolve_params(params)
    flow = resolve_flow(params, flow)
    scan = np.asarray(scan, dtype=float)
    z, w = _least(poles(params, flow=flow, circuit=Circuit(line_length=scan, line_diameter=BORE)))
    best, score = None, 0.0
    for k in range(len(scan) - 1):
        if np.isfinite(z[k]) and np.isfinite(z[k + 1]) and z[k] > 0 > z[k + 1]:
            s = float(np.min((z * w)[k + 1:k + 4]))
            if s < score:
                best, score = k, s
    if best is None:
        return None
    k = best
    boundary = scan[k] + (scan[k + 1] - scan[k]) * z[k] / (z[k] - z[k + 1])
    centre = round(float(boundary), 2)
    values = centre + step * (np.arange(points) - (points - 1) // 2)
    return values[values > 0], z, w


def build(ctx) -> Section:
    from ..plotting.circuit import plot_circuit_steps
    p0, flow = ctx.params, ctx.flow
    pname = "Table 3" if ctx.is_table3 else "the given parameter set"
    p = p0.replace(V_A=CHAMBER)
    c = Circuit.equal_volume(p0.V_A, line_diameter=BORE)
    L = float(c.line_length)
    cw = float(c.wave_speed(p))
    t_wave = L / cw
    body, verdicts = [], []
    # -- the step responses with the line, and the isolated valve's ---------------------------------------
    runs = step_runs(p, flow=flow, circuit=c)
    lumped_cache = (ctx.cache.get("simulation") or {}).get("steps") or {}
    lumped = {key: lumped_cache.get(fname) or sim.simulate_step(_params(p0, model, d), model=model, flow=flow)
              for fname, _f, model, d, key in CASES}
    lin_case = {}
    for fname, _f, model, d, key in CASES:
        zc, wc = _least(poles(_params(p, model, d), flow=flow, model=model, circuit=c))
        lin_case[key] = (float(zc), float(wc))
    rows = {}
    for fname, figlabel, model, d, key in CASES:
        r = runs[key]
        m = r.metrics
        t_end = float(r.t[-1])
        pp = m["ripple"]
        pp_before = window_ptp(r.t, r.p_s, end=t_end - GROWTH_LAG)
        rows[key] = {"fig": figlabel, "model": model, "d_r2": r.params.d_r2, "m": m,
                     "ripple_pump": window_ptp(r.t, r.p_pump), "growth": pp / pp_before if pp_before > 0 else math.nan,
                     "lumped": lumped[key].metrics, "paper_t": RESPONSE_TIMES.get(key)}
    impacts_window = sim.WINDOW
    body += [f"The circuit of the section \"The valve in its circuit\", simulated: the paper's inlet volume V_A = {p0.V_A * 1e3:.4g} L "
             f"as a {L:.3g} m line of {to_mm(BORE):.3g} mm bore (wave speed {cw:.4g} m/s, one-way wave time "
             f"L/c = {t_wave * 1e3:.3g} ms) from an ideal-flow pump to the valve's own {CHAMBER * 1e6:.3g} mL chamber "
             f"(V_A of the valve), the valve nonlinear (Eqs. 8-18, seats and impacts), the line its modal model "
             f"({runs[CASES[0][4]].line['order']} modes; see `reliefvalve_lti.simulation.inlet_line`). "
             f"The step of Figs. 17-21, 0 -> {to_lpm(flow):.4g} L/min at {1e3 * runs[CASES[0][4]].t_step:.0f} ms, is run to "
             f"{STEP_END * 1e3:.0f} ms so that the last {impacts_window * 1e3:.0f} ms show a settled state; "
             f"the isolated valve (lumped {p0.V_A * 1e3:.4g} L, no line) is the run of the nonlinear simulation "
             f"section ({pname}). Valves: the contrast valve (no R2) and the original valve with d_r2 = 1.6 and "
             "0.8 mm, the cases of Figs. 17, 18 and 21.", ""]
    if not ctx.is_table3:
        body += ["The comparison with the paper's response times and fluctuation amplitudes does not apply: the "
                 f"parameters differ from Table 3 ({', '.join(sorted(p0.differences()))}).", ""]
    # -- table 1: against the paper -----------------------------------------------------------------------
    body += [f"| valve | reach time, line | reach time, lumped {p0.V_A * 1e3:.4g} L | paper (Sec. 5.4) | "
             f"p-p p_s, line (last {impacts_window * 1e3:.0f} ms) | p-p at the pump, line | p-p p_s, lumped | "
             "paper (Sec. 5.3, experiment) |", "|---|---|---|---|---|---|---|---|"]
    paper_amp = {"contrast": FLUCTUATION_AMPLITUDES["contrast"],
                 ("d_r2=0.8mm" if p0.d_r2 == 0.8e-3 else None): FLUCTUATION_AMPLITUDES["original"]}
    for fname, figlabel, model, d, key in CASES:
        w = rows[key]
        pt = w["paper_t"]
        pa = paper_amp.get(key)
        body.append(f"| {LABELS[key]}, {figlabel} | {_ms(w['m']['reach_time'])} | {_ms(w['lumped']['reach_time'])} | "
                    f"{_ms(pt) if ctx.is_table3 else 'does not apply'} | {_mpa(w['m']['ripple'])} | "
                    f"{_mpa(w['ripple_pump'])} | {_mpa(w['lumped']['ripple'])} | "
                    f"{(_mpa(pa) if pa is not None else '-') if ctx.is_table3 else 'does not apply'} |")
    # -- table 2: what the valve does -----------------------------------------------------------------------
    body += ["", f"| valve | p-p now / {GROWTH_LAG * 1e3:.0f} ms earlier | dominant frequency | least damped linear "
             "mode with the line | main seat / pilot seat / main stop / pilot stop impacts (whole run) | chatter | "
             "final p_s |", "|---|---|---|---|---|---|---|"]
    for fname, figlabel, model, d, key in CASES:
        w, m = rows[key], rows[key]["m"]
        zc, wc = lin_case[key]
        body.append(f"| {LABELS[key]} | {w['growth']:.3g} | {_hz(m['dominant_frequency'])} | zeta = {zc:+.4f} at "
                    f"{wc:.4g} rad/s ({wc / (2 * math.pi):.0f} Hz) | {m['main_seat_impacts']:.0f} / "
                    f"{m['pilot_seat_impacts']:.0f} / {m['main_stop_impacts']:.0f} / {m['pilot_stop_impacts']:.0f} | "
                    f"{'yes' if m['chatter'] else 'no'} | {to_mpa(m['final_p_s']):.4g} MPa |")
    body.append("")
    # -- findings -----------------------------------------------------------------------------------------
    keys = [c[4] for c in CASES]
    reach = {k: rows[k]["m"]["reach_time"] for k in keys}
    reach_l = {k: rows[k]["lumped"]["reach_time"] for k in keys}
    spread = max(reach.values()) - min(reach.values())
    amp = {k: rows[k]["m"]["ripple"] for k in keys}
    sustained = {k: (np.isfinite(rows[k]["growth"]) and rows[k]["growth"] >= SUSTAINED
                     and amp[k] >= 1e-3 * abs(rows[k]["m"]["final_p_s"])) for k in keys}
    z_wh = float(c.characteristic_impedance(p)) * flow
    osc = [k for k in keys if sustained[k]]
    body += [f"Rise: with the line p_s climbs in steps, one at each arrival of the pressure wave at the valve "
             f"(the first at L/c = {t_wave * 1e3:.3g} ms after the step, then every 2L/c = {2 * t_wave * 1e3:.3g} ms; "
             f"the water-hammer pressure of the step, rho c Q / A, is {to_mpa(z_wh):.3g} MPa). The reach time is "
             + " / ".join(f"{reach[k] * 1e3:.2f} ms" for k in keys) + " (" + " / ".join(LABELS[k] for k in keys)
             + f"; {_span([reach[k] / t_wave for k in keys])} L/c), against " + " / ".join(f"{reach_l[k] * 1e3:.2f} ms" for k in keys)
             + f" with the lumped {p0.V_A * 1e3:.4g} L. The three valves differ by {spread * 1e3:.3g} ms: the line "
             "sets the rise, not R2.", ""]
    if osc:
        f_dom = {k: rows[k]["m"]["dominant_frequency"] for k in osc}
        body += [f"Fluctuation: {' / '.join(LABELS[k] for k in osc)} "
                 f"{'oscillate' if len(osc) > 1 else 'oscillates'} in a sustained limit cycle (peak-to-peak of p_s "
                 + " / ".join(f"{to_mpa(amp[k]):#.3g}" for k in osc) + " MPa; at the pump "
                 + " / ".join(f"{to_mpa(rows[k]['ripple_pump']):#.3g}" for k in osc)
                 + " MPa; dominant frequency " + " / ".join(_hz(f_dom[k]) for k in osc)
                 + "), the line mode that the linear model finds unstable ("
                 + " / ".join(f"zeta = {lin_case[k][0]:+.4f} at {lin_case[k][1] / (2 * math.pi):.0f} Hz" for k in osc)
                 + "). " + _chatter_sentence(rows, osc)
                 + (" Without the line the same valves settle (peak-to-peak "
                    + " / ".join(_mpa(rows[k]["lumped"]["ripple"]) for k in osc) + ")." if all(
                        rows[k]["lumped"]["ripple"] < 1e-3 * abs(rows[k]["lumped"]["final_p_s"]) for k in osc) else ""),
                 ""]
    still = [k for k in keys if not sustained[k]]
    if still:
        body += ["No sustained fluctuation for " + ", ".join(
            f"{LABELS[k]} (peak-to-peak {_mpa(amp[k])}, {rows[k]['growth']:.3g} x that of {GROWTH_LAG * 1e3:.0f} ms "
            "earlier)" for k in still) + ".", ""]
    if sustained.get("contrast") and sustained.get("d_r2=0.8mm"):
        ratio = amp["contrast"] / amp["d_r2=0.8mm"]
        body += [f"R2 and the fluctuation: contrast over d_r2 = 0.8 mm, {ratio:.3g} (p_s) and "
                 f"{rows['contrast']['ripple_pump'] / rows['d_r2=0.8mm']['ripple_pump']:.3g} (pump end): R2 "
                 f"{'hardly changes' if abs(math.log(ratio)) < math.log(1.25) else 'changes'} the fluctuation with "
                 "the line"
                 + (f"; the paper measured {to_mpa(FLUCTUATION_AMPLITUDES['contrast']):.3g} / "
                    f"{to_mpa(FLUCTUATION_AMPLITUDES['original']):.3g} MPa = "
                    f"{FLUCTUATION_AMPLITUDES['contrast'] / FLUCTUATION_AMPLITUDES['original']:.3g}." if ctx.is_table3
                    else "."), ""]
    # -- figure: the traces -------------------------------------------------------------------------------
    drawn = plot_circuit_steps([runs[k] for k in keys], [f"{LABELS[k]}, line" for k in keys],
                               reference=lumped[keys[-1]],
                               reference_label=f"{LABELS[keys[-1]]}, lumped {p0.V_A * 1e3:.4g} L (no line)",
                               title=f"step 0 -> {to_lpm(flow):.4g} L/min at {1e3 * runs[keys[0]].t_step:.0f} ms, "
                                     f"{L:.3g} m x {to_mm(BORE):.3g} mm line, {CHAMBER * 1e6:.3g} mL chamber")
    fname_traces = ctx.save_figure(drawn["axes"][0, 0].figure, "circuit_dynamics_steps.png")
    body += [f"![step responses with the line]({fname_traces})", ""]
    # -- verdicts -----------------------------------------------------------------------------------------
    if ctx.is_table3:
        for fname, figlabel, model, d, key in CASES:
            paper, ours = RESPONSE_TIMES[key], reach[key]
            ok = abs(ours - paper) <= TIME_TOL
            verdicts.append(Verdict(
                f"response time with the {L:.3g} m line, {LABELS[key]} ({figlabel})", _ms(paper), _ms(ours),
                "reproduced" if ok else "differs",
                "" if ok else (f"{(ours - paper) * 1e3:+.1f} ms; p_s rises in water-hammer steps "
                               f"({to_mpa(z_wh):.3g} MPa, every 2L/c = {2 * t_wave * 1e3:.3g} ms) and reaches 98 % at "
                               f"{ours / t_wave:.2f} L/c for every valve (spread {spread * 1e3:.3g} ms; lumped "
                               f"{p0.V_A * 1e3:.4g} L: {reach_l[key] * 1e3:.2f} ms): the line, not R2, sets it")))
        for akey, key in (("original", "d_r2=0.8mm" if p0.d_r2 == 0.8e-3 else None), ("contrast", "contrast")):
            if key is None:
                continue
            paper, ours = FLUCTUATION_AMPLITUDES[akey], amp[key]
            ok = abs(ours - paper) <= AMPLITUDE_TOL
            zc, wc = lin_case[key]
            m = rows[key]["m"]
            other = "contrast" if key != "contrast" else "d_r2=0.8mm"
            paper_ratio = FLUCTUATION_AMPLITUDES["contrast"] / FLUCTUATION_AMPLITUDES["original"]
            why = (f"{'a sustained' if sustained[key] else 'no sustained'} limit cycle of the line mode "
                   f"(linear zeta = {zc:+.4f} at {wc / (2 * math.pi):.0f} Hz; simulated {_hz(m['dominant_frequency'])}, "
                   f"{_mpa(rows[key]['ripple_pump'])} at the pump, {m['pilot_seat_impacts']:.0f} pilot seat impacts"
                   f"{', chatter' if m['chatter'] else ''}); {LABELS[other]}: {_mpa(amp[other])}, so contrast / "
                   f"original = {amp['contrast'] / amp['d_r2=0.8mm']:.3g} here and {paper_ratio:.3g} in the paper")
            verdicts.append(Verdict(f"fluctuation amplitude with the {L:.3g} m line, {akey} valve (Sec. 5.3)",
                                    _mpa(paper), _mpa(ours), "reproduced" if ok else "differs", "" if ok else why))
    # -- the bifurcation diagram ----------------------------------------------------------------------------
    hyst = _bifurcation(ctx, p, flow, c, body, rows, sustained)
    ctx.cache["circuit_dynamics"] = {"steps": runs, "lumped": lumped, "hysteresis": hyst}
    readme = _readme(rows, keys, reach, reach_l, amp, sustained, L, hyst, pname, p0, ctx.is_table3)
    figures = [fname_traces] + ([] if hyst is None else ["circuit_dynamics_bifurcation.png"])
    return Section("circuit_dynamics", TITLE, "\n".join(body), figures=figures, verdicts=verdicts, readme=readme)


def _bifurcation(ctx, p, flow, c, body, rows, sustained):
    """The line-length sweep: its figure and generated sentences appended to ``body``; the result (or None)."""
    z0, w0 = (float(v) for v in _least(poles(p, flow=flow, circuit=c)))
    # at the equal-volume line: how fast the critical mode grows, and which d_r2 would be stable
    zd, _wd = _least(poles(ValveParameters.batch(p, d_r2=MAP_DR2), flow=flow, circuit=c))
    body += ["### Onset of the oscillation and its hysteresis", ""]
    growth = ""
    if z0 < 0:
        tau = 1.0 / (-z0 * w0)
        own = [k for k, w in rows.items() if w["model"] == "original" and w["d_r2"] == p.d_r2 and sustained[k]]
        grow = ""
        if own:
            a, ps = rows[own[0]]["m"]["ripple"], abs(rows[own[0]]["m"]["final_p_s"])
            grow = (f"; a kick of {DEFAULT_DISTURBANCE:g} x p_s ({DEFAULT_DISTURBANCE * ps:.3g} Pa) needs "
                    f"ln({_mpa(a)} / {DEFAULT_DISTURBANCE * ps:.3g} Pa) x tau = "
                    f"{math.log(a / (DEFAULT_DISTURBANCE * ps)) * tau:.2g} s to grow to the limit cycle of the step "
                    "response")
        growth = (f"At the {float(c.line_length):.3g} m line the critical mode of the original valve "
                  f"(d_r2 = {to_mm(p.d_r2):.3g} mm) grows slowly: zeta = {z0:+.4f} at {w0:.4g} rad/s, time constant "
                  f"tau = 1/(-zeta |p|) = {1e3 * tau:.0f} ms{grow}. A sweep through a boundary there would need that "
                  "long a dwell at every point. ")
    body += [growth + f"With this line the linear model of the original valve is stable for d_r2 "
             f"{ranges_text(MAP_DR2, zd > 0, unit='mm', scale=1e3)} (grid {to_mm(MAP_DR2[0]):.2g}-{to_mm(MAP_DR2[-1]):.2g} mm, least damping "
             f"{np.min(zd):+.4f} to {np.max(zd):+.4f}). The sweep below takes the line length instead, where the "
             "coupled valve + line model of the same valve changes stability faster.", ""]
    found = sweep_values(p, flow=flow)
    if found is None:
        body += [f"The coupled linear model of the original valve (d_r2 = {to_mm(p.d_r2):.3g} mm, chamber "
                 f"{CHAMBER * 1e6:.3g} mL) does not lose its stability between {SCAN_LENGTHS[0]:.2g} and "
                 f"{SCAN_LENGTHS[-1]:.3g} m of line at {to_lpm(flow):.4g} L/min: no sweep.", ""]
        return None
    values = found[0]
    r = hysteresis_sweep(p, parameter="line_length", values=values,
                         circuit=Circuit(line_length=float(values[0]), line_diameter=BORE), flow=flow,
                         dwell=SWEEP_DWELL, executor="threads", progress=False)
    ax = r.plot()["ax"]
    ax.set_title(f"original valve (d_r2 = {to_mm(p.d_r2):.3g} mm, {CHAMBER * 1e6:.3g} mL chamber) behind a "
                 f"{to_mm(BORE):.3g} mm line: {r.verdict}", fontsize=9)
    ctx.save_figure(ax.figure, "circuit_dynamics_bifurcation.png")
    amp = max(float(np.nanmax(r.amplitude_up)), float(np.nanmax(r.amplitude_down)))
    body += [f"Sweep of the line length over {values[0]:.3g}-{values[-1]:.3g} m in {SWEEP_STEP * 100:.3g} cm steps "
             f"(original valve, d_r2 = {to_mm(p.d_r2):.3g} mm, {to_lpm(flow):.4g} L/min; forward with lengths "
             f"growing, then back; each point starts from the previous one's state, kicked by "
             f"{r.disturbance:g} x p_s, dwell {r.dwell * 1e3:.0f} ms up to {r.max_dwell * 1e3:.0f} ms; "
             "`reliefvalve_lti.hysteresis_sweep`): " + _hysteresis_sentence(r, amp), "",
             "| line length [m] | " + " | ".join(f"{v:.3g}" for v in r.values) + " |",
             "|---|" + "---|" * len(r.values),
             "| zeta_min (linear) | " + " | ".join(f"{z:+.4f}" for z in r.min_damping) + " |",
             "| p-p forward [kPa] | " + " | ".join(_kpa(a, o) for a, o in zip(r.amplitude_up, r.oscillating_up)) + " |",
             "| p-p backward [kPa] | " + " | ".join(_kpa(a, o) for a, o in zip(r.amplitude_down, r.oscillating_down))
             + " |", "", "Bold: the point oscillates (peak-to-peak above "
             f"{r.threshold:g} x p_s and not decaying, or still growing at the end of its dwell).", "",
             "![bifurcation diagram](circuit_dynamics_bifurcation.png)", ""]
    return r


def _hysteresis_sentence(r, amp):
    v, b = r.verdict, r.linear_boundary
    bnd = f"the linear boundary (zeta_min = 0) lies at {b:.4g} m" if math.isfinite(b) else "no linear boundary in the range"
    if v == "no oscillation":
        return f"no point oscillates on either branch; {bnd}."
    if v == "always oscillating":
        return f"every point oscillates on both branches (largest peak-to-peak {to_mpa(amp):.3g} MPa); {bnd}."
    j = int(np.argmin(np.abs(r.values - r.offset))) if math.isfinite(r.offset) else None
    z_off = f" (zeta_min there {r.min_damping[j]:+.4f})" if j is not None else ""
    head = {"supercritical": "**supercritical** (soft): the oscillation starts and stops at the same grid value",
            "subcritical": "**subcritical** (hard self-excitation): once oscillating, the valve keeps oscillating "
                           "at line lengths where it did not start",
            "undetermined": "**undetermined**: the branches differ only where the linear model is too close to "
                            "its boundary to tell"}[v]
    width = "" if not (math.isfinite(r.width) and r.width > 0) else \
        f", width {r.width:.3g} m ({r.width / r.step:.3g} grid step{'' if round(r.width / r.step, 6) == 1 else 's'})"
    return (f"{head}; onset {r.onset:.3g} m, offset {r.offset:.3g} m{z_off}{width}; {bnd}; largest peak-to-peak "
            f"{to_mpa(amp):.3g} MPa.")


def _chatter_sentence(rows, keys):
    counts = " / ".join(f"{rows[k]['m']['main_seat_impacts']:.0f} and {rows[k]['m']['pilot_seat_impacts']:.0f}"
                        for k in keys)
    ch = [k for k in keys if rows[k]["m"]["chatter"]]
    flag = (f"the chatter flag ({CHATTER_IMPACTS} or more seat impacts of one poppet in the last "
            f"{sim.WINDOW * 1e3:.0f} ms while p_s oscillates) is set for "
            + (" / ".join(LABELS[k] for k in ch) if ch else "none of them"))
    return f"Main and pilot seat impacts over the run: {counts}; {flag}."


def _readme(rows, keys, reach, reach_l, amp, sustained, L, hyst, pname, p0, table3):
    paper_t = (f"; paper {' / '.join(f'{RESPONSE_TIMES[k] * 1e3:.1f}' for k in keys)} ms" if table3 else "")
    paper_a = (f"; paper, measured: {to_mpa(FLUCTUATION_AMPLITUDES['contrast']):.2f} MPa without R2, "
               f"{to_mpa(FLUCTUATION_AMPLITUDES['original']):.2f} MPa with" if table3 else "")
    n_osc = sum(bool(sustained[k]) for k in keys)
    lines = [f"- The {p0.V_A * 1e3:.4g} L inlet volume as a {L:.3g} m line ({pname}), step 0 -> rated flow: p_s reaches "
             f"98 % in " + " / ".join(f"{reach[k] * 1e3:.1f}" for k in keys) + " ms ("
             + " / ".join(LABELS[k] for k in keys) + "; lumped " + " / ".join(f"{reach_l[k] * 1e3:.1f}" for k in keys)
             + f" ms{paper_t}); peak-to-peak of p_s at the end " + " / ".join(_mpa(amp[k]) for k in keys)
             + f", sustained in {n_osc} of {len(keys)}{paper_a}."]
    if hyst is not None:
        w = f", width {hyst.width:.3g} m" if math.isfinite(hyst.width) and hyst.width > 0 else ""
        lines.append(f"- Onset of the oscillation over the line length (original valve, "
                     f"d_r2 = {to_mm(hyst.params.d_r2):.3g} mm): {hyst.verdict}, onset {hyst.onset:.3g} m, offset "
                     f"{hyst.offset:.3g} m{w}; linear boundary {hyst.linear_boundary:.4g} m.")
    return "\n".join(lines)


def _span(values):
    lo, hi = min(values), max(values)
    return f"{lo:.2f}" if f"{lo:.2f}" == f"{hi:.2f}" else f"{lo:.2f}-{hi:.2f}"


def _ms(v):
    return "n/a" if v is None or not np.isfinite(v) else f"{v * 1e3:.2f} ms"


def _mpa(v):
    if not np.isfinite(v):
        return "n/a"
    return f"{to_mpa(v):#.3g} MPa" if abs(v) >= 1e3 else f"{v:.2g} Pa"


def _kpa(a, oscillating):
    txt = f"{a / 1e3:.0f}" if a >= 1e5 else f"{a / 1e3:.3g}"
    return f"**{txt}**" if oscillating else txt


def _hz(w):
    return "-" if not np.isfinite(w) else f"{w / (2 * math.pi):.0f} Hz ({w:.4g} rad/s)"
