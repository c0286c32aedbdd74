"""A design report for one's own valve: ``reliefvalve report --params FILE --out DIR``.

Where ``reliefvalve figures`` reproduces the paper, this report answers a designer's
questions about *their* valve, first and plainly:

1. Is it stable over its flow range?  The least damping ratio of the full coupled
   linear model (Eqs. 19-27) over the range, the flow where it is least, and the mode
   (named by its participation factors, :mod:`reliefvalve_lti.modes`).
2. Which view decides, and why: the coupled model; the paper's loop-by-loop view
   (Eqs. 28-34, each loop closed on its own) is shown as the paper's reasoning.
3. How fast it responds: the nonlinear step response 0 -> rated flow (Eqs. 8-18):
   reach time and overshoot; then whether it settles within +/- 2 % or, over the last
   20 ms of the run, still oscillates (ripple and frequency) or chatters (a poppet hitting
   its seat repeatedly: the simulator's ``chatter`` metric).
4. Which d_r2 to drill: :func:`reliefvalve_lti.recommend.recommend`, the largest
   available size whose whole tolerance band meets the damping requirement.

Then the supporting figures (Bode, poles, locus over d_r2, step response, stability map
over d_r2 x flow, the orifice choice) and a table of the inputs.  Nothing is compared
with the paper unless the parameters are Table 3.  Every statement is generated from
computed numbers; :class:`ValveReport` holds them (SI) and writes ``report.json``.

This module sits at the reproduction layer: it uses the studies, analyses and models;
only the CLI imports it.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .batch import evaluate_linear, simulation_end_time
from .errors import OperatingPointError, ReliefValveError
from .locus import parameter_locus
from .linear_model import OUTPUT_NAMES, state_space
from .loops import bode_data
from .margins import stability_analysis
from .modes import modes
from .parameters import ValveParameters, parameter_info, resolve_params
from .recommend import recommend
from .reproduction import Context, check_outdir
from .simulation import simulate_step
from .stability_map import linear_stability_map
from .steady_state import default_flow_range, operating_point, resolve_flow
from .study import D_R2_RANGE
from .units import format_quantity, to_lpm, to_mm, to_mpa
from .export import json_ready

__all__ = ["valve_report", "ValveReport", "DEFAULT_MIN_DAMPING", "REPORT_GRID", "REPORT_FIGURES", "variant_label"]

DEFAULT_MIN_DAMPING = 0.10
"""Damping requirement of the report's orifice choice [-] (the report section "design" of
``reliefvalve figures`` uses the same: a second-order mode with zeta = 0.1 overshoots by
73 % and decays to 2 % in about six cycles)."""

REPORT_GRID = {"flows": 12, "locus": 60, "map_d_r2": 40, "map_flows": 30, "bode": 600}
"""Grid sizes: flows over the range, d_r2 values of the locus, the map's sides, Bode frequencies."""

OVERSHOOT_FLOOR = 1e-4
"""An overshoot below this (0.01 % of the final pressure) is reported as none [-]."""

REPORT_FIGURES = ("bode.png", "poles.png", "locus_dr2.png", "step.png", "stability_map_dr2_flow.png",
                  "orifice.png")
"""The figures the report writes (besides ``REPORT.md`` and ``report.json``)."""


def variant_label(params) -> str:
    """``'Table 3 valve'`` or ``'own valve (x_0 = 3 mm, k_2 = 30 N/mm; Table 3 otherwise)'``."""
    diffs = params.differences()
    if not diffs:
        return "Table 3 valve"
    shown = []
    for name, (val, _) in diffs.items():
        info = parameter_info(name)
        shown.append(f"{name} = {format_quantity(val, info['unit'], info['table_unit'] or None, digits=4)}")
    text = ", ".join(shown[:3]) + (f" and {len(shown) - 3} more" if len(shown) > 3 else "")
    return f"own valve ({text}; Table 3 otherwise)"


def _lpm(q):
    return f"{to_lpm(q):.4g} L/min"


def _ms(t):
    return "not reached in the run" if not np.isfinite(t) else f"{t * 1e3:.3g} ms"


@dataclass
class ValveReport:
    """The numbers behind the design report (SI units) and what was written.

    Attributes
    ----------
    params : ValveParameters
    variant : str
        :func:`variant_label` of the parameters.
    flow : float
        Rated (operating) flow [m^3/s]: the step response, Bode, poles and locus.
    flow_range : (float, float)
        Flow range of the stability verdict and the orifice choice [m^3/s].
    flows : ndarray
        The sampled flows [m^3/s].
    stable : bool
        Every pole of the coupled model in the open left half-plane at every sampled flow.
    min_damping : float
        Least damping ratio over the range [-] (refined between the sampled flows).
    worst_flow : float
        Flow where it is least [m^3/s].
    max_real_part : float
        Largest real part of a pole over the sampled flows [rad/s].
    mode : str
        Name of the least damped mode at ``worst_flow`` (:func:`reliefvalve_lti.modes.modes`).
    mode_frequency : float
        ``|p|`` of that mode [rad/s].
    loop_view : dict
        At ``worst_flow``: ``loop_stable``, ``coupled_stable``, ``agree`` (bool) and the
        margins of the paper's two loops (``pilot``, ``main``: ``stable``, ``phase_margin``
        [deg], ``gain_margin_db`` [dB]).
    step : dict
        Metrics of the nonlinear 0 -> ``flow`` step (:data:`reliefvalve_lti.simulation.METRIC_NAMES`, SI).
    recommendation : Recommendation
        The orifice choice.
    circuit : dict or None
        With an inlet line: the coupled valve + line stability at ``flow`` by both routes
        (:meth:`reliefvalve_lti.circuit_stability.CircuitStability.to_dict`) and the circuit; None
        for the isolated valve.
    statements : list of str
        The answers, one sentence each, in the order of the report.
    markdown : str
        The text of ``REPORT.md``.
    outdir : str
    written : list of str
        Files written, in order.
    """

    params: ValveParameters
    variant: str
    flow: float
    flow_range: tuple
    flows: np.ndarray
    stable: bool
    min_damping: float
    worst_flow: float
    max_real_part: float
    mode: str
    mode_frequency: float
    loop_view: dict
    step: dict
    recommendation: object
    circuit: dict | None = None
    statements: list = field(default_factory=list)
    markdown: str = ""
    outdir: str = ""
    written: list = field(default_factory=list)

    @json_ready
    def to_dict(self) -> dict:
        """The report's numbers, SI units, for ``report.json``."""
        return {"variant": self.variant, "parameters": self.params.to_dict(), "flow": self.flow,
                "flow_range": list(self.flow_range), "flows": np.asarray(self.flows).tolist(),
                "stable": self.stable, "min_damping": self.min_damping, "worst_flow": self.worst_flow,
                "max_real_part": self.max_real_part, "mode": self.mode, "mode_frequency": self.mode_frequency,
                "loop_view": self.loop_view, "step": {k: float(v) for k, v in self.step.items()},
                "recommendation": self.recommendation.to_dict(), "circuit": self.circuit,
                "statements": list(self.statements),
                "units": {"flow": "m^3/s", "max_real_part": "rad/s", "mode_frequency": "rad/s",
                          "step": "s, Pa, -", "d_r2": "m"}}


# -- the numbers ---------------------------------------------------------------------------------
def _stability_over_range(p, flows):
    """Least damping over the flows, refined between the sampled flows by bounded minimisation."""
    from scipy.optimize import minimize_scalar
    res = evaluate_linear(p, flow=flows)
    if not np.all(res["main_open"]):
        bad = flows[~res["main_open"]].min()
        raise OperatingPointError(f"flow range: at {_lpm(bad)} the main poppet is seated; the report needs the "
                                  "main stage open over the whole range")
    z = res["min_damping"]
    k = int(np.argmin(z))
    q, zq = float(flows[k]), float(z[k])
    lo, hi = float(flows[max(k - 1, 0)]), float(flows[min(k + 1, flows.size - 1)])
    if hi > lo:
        r = minimize_scalar(lambda f: float(evaluate_linear(p, flow=f)["min_damping"]), bounds=(lo, hi),
                            method="bounded", options={"xatol": 1e-9})
        if r.fun < zq:
            q, zq = float(r.x), float(r.fun)
    return res, q, zq


def _loop_view(p, flow):
    sa = stability_analysis(params=p, flow=flow)
    loop_stable, coupled_stable, agree = sa.agreement()["original"]
    out = {"loop_stable": bool(loop_stable), "coupled_stable": bool(coupled_stable), "agree": bool(agree)}
    for stage in ("pilot", "main"):
        la = sa.loops[f"{stage}-original"]
        m = la.margins
        out[stage] = {"stable": bool(la.closed_loop_stable),
                      "phase_margin": float(m.pm), "phase_crossover": float(m.w_pm),
                      "gain_margin_db": float(20 * np.log10(m.gm)) if np.isfinite(m.gm) else float("inf"),
                      "gain_crossover": float(m.w_gm)}
    return sa, out


def _loop_text(stage, d):
    pm = (f"phase margin {d['phase_margin']:.1f} deg at {d['phase_crossover']:.4g} rad/s"
          if np.isfinite(d["phase_margin"]) else "no gain crossover")
    gm = (f"gain margin {d['gain_margin_db']:.1f} dB at {d['gain_crossover']:.4g} rad/s"
          if np.isfinite(d["gain_margin_db"]) else "no phase crossover")
    return f"the {stage} loop alone is {'stable' if d['stable'] else 'UNSTABLE'} ({pm}, {gm})"


# -- the report ------------------------------------------------------------------------------------
def valve_report(params=None, *, out, flow=None, flow_range=None, min_damping: float = DEFAULT_MIN_DAMPING,
                 tolerance=None, sizes=None, quiet: bool = False, grid: dict | None = None,
                 circuit=None) -> ValveReport:
    """Write a design report of one valve (``REPORT.md``, figures, ``report.json``) into ``out``.

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.
    out : path
        Output folder (created if missing; files the report does not write are left alone).
    flow : float, optional
        Rated flow [m^3/s] of the step response, Bode, poles and locus; default the
        valve's operating flow (:func:`reliefvalve_lti.steady_state.resolve_flow`).
    flow_range : (float, float), optional
        Flow range of the stability verdict and the orifice choice [m^3/s]; default
        :func:`reliefvalve_lti.steady_state.default_flow_range`.
    min_damping : float
        Damping requirement of the orifice choice [-], default :data:`DEFAULT_MIN_DAMPING`.
    tolerance, sizes : optional
        Diameter tolerance [m] and available sizes [m] of the orifice choice (defaults of
        :func:`reliefvalve_lti.recommend.recommend`: +/- 0.01 mm, the 0.05 mm series).
    quiet : bool
        No progress bar (it is also off when stderr is not a terminal).
    grid : dict, optional
        Overrides of :data:`REPORT_GRID` (smaller grids for tests).
    circuit : Circuit, optional
        The valve's inlet line (:class:`reliefvalve_lti.circuit.Circuit`; ``V_A`` is then the
        valve's own inlet chamber): the report adds the stability of the valve in this circuit at
        ``flow``, by the eigenvalues of the coupled model and by the Nyquist criterion
        (:func:`reliefvalve_lti.circuit_stability.circuit_stability`).  The rest of the report
        is the isolated valve's.

    Returns
    -------
    ValveReport
    """
    p = resolve_params(params)
    q_rated = float(resolve_flow(p, flow))
    operating_point(p, flow=q_rated, warn=False).require_main_open("the design report")
    fr = default_flow_range(p) if flow_range is None else tuple(float(v) for v in flow_range)
    if not (0 < fr[0] <= fr[1]) or not np.isfinite(fr[1]):
        raise ReliefValveError(f"flow range: ({fr[0]!r}, {fr[1]!r}) m^3/s must satisfy 0 < low <= high")
    g = dict(REPORT_GRID, **(grid or {}))
    check_outdir(out)
    ctx = Context(out, params=p, flow=q_rated, quiet=quiet)
    variant = variant_label(p)
    steps = ["stability over the range", "modes", "loop view", "step response", "orifice choice", "figures",
             "REPORT.md"]
    bar = ctx.progress(total=len(steps), desc="design report")

    def step(name):
        if hasattr(bar, "set_postfix_str"):
            bar.set_postfix_str(name)

    # 1. stability over the range
    step(steps[0])
    flows = np.linspace(fr[0], fr[1], g["flows"]) if fr[1] > fr[0] else np.array([fr[0]])
    lin, q_worst, z_worst = _stability_over_range(p, flows)
    max_re = float(np.max(lin["max_real_part"]))
    stable = bool(max_re < 0 and z_worst > 0)
    bar.update()
    step(steps[1])
    md = modes(p, flow=q_worst)
    i_mode = md.least_damped()
    mode_name = md.names[i_mode]
    mode_w = float(md.natural_frequency[i_mode])
    bar.update()
    # 2. the views
    step(steps[2])
    sa, lv = _loop_view(p, q_worst)
    bar.update()
    # 3. step response
    step(steps[3])
    t_end = float(simulation_end_time(p, flow=q_rated))
    # output every 10 us (the simulator's default) up to a million samples; a slowly charging valve
    # (a large V_A) runs longer and is sampled more coarsely
    sim = simulate_step(p, model="original", flow=q_rated, t_end=t_end, dt_out=max(1e-5, t_end / 1e6))
    metrics = {k: float(v) for k, v in sim.metrics.items()}
    bar.update()
    # 4. orifice
    step(steps[4])
    rec_kw = {k: v for k, v in (("tolerance", tolerance), ("sizes", sizes)) if v is not None}
    rec = recommend(p, min_damping=min_damping, flow_range=fr, n_flows=g["flows"], **rec_kw)
    bar.update()

    # -- statements -------------------------------------------------------------------------------
    fr_text = f"{to_lpm(fr[0]):.4g}-{to_lpm(fr[1]):.4g} L/min" if fr[1] > fr[0] else _lpm(fr[0])
    where = (f"at {_lpm(q_worst)}, in the mode \"{mode_name}\" ({mode_w:.4g} rad/s = "
             f"{mode_w / (2 * np.pi):.4g} Hz)")
    if stable:
        s_stab = (f"**Stable** over {fr_text} ({flows.size} flows): every pole of the coupled linear model lies in "
                  f"the left half-plane (largest real part {max_re:.4g} rad/s); the least damping ratio is "
                  f"{z_worst:.4f} {where}.")
    else:
        n_bad = int(np.sum(lin["max_real_part"] >= 0))
        bad = flows[lin["max_real_part"] >= 0]
        s_stab = (f"**Unstable** at {n_bad} of {flows.size} flows over {fr_text}"
                  + (f" ({_lpm(bad.min())} to {_lpm(bad.max())})" if n_bad else "")
                  + f": largest real part of a pole {max_re:.4g} rad/s; the least damping ratio is {z_worst:.4f} "
                  f"{where}.")
    agree = "agrees with" if lv["agree"] else "disagrees with"
    s_view = (f"**The coupled model decides**: it linearises the whole valve at once (all {len(md.states)} states, "
              "Eqs. 19-27), so the stages act on each other through chambers A, B and C as they do in the valve. "
              f"The paper's reasoning closes each loop on its own (Eqs. 28-34); at {_lpm(q_worst)} "
              f"{_loop_text('pilot', lv['pilot'])} and {_loop_text('main', lv['main'])}: the loop view "
              f"{agree} the coupled model, which is {'stable' if lv['coupled_stable'] else 'UNSTABLE'} there"
              + ("." if lv["agree"] else "; where they disagree, the coupling the loop view leaves out decides."))
    s_speed = _response_text(q_rated, metrics)
    ch = rec.choice
    if rec.manufacturable:
        s_orifice = (f"**Orifice**: for a least damping ratio >= {min_damping:g} over {fr_text}, "
                     f"{ch.summary()}.")
        if rec.feasible:
            s_orifice += (f" The exact boundary is {to_mm(rec.d_r2):.3f} mm"
                          + (" (the top of the searched range)." if rec.limited_by == "search range" else "."))
    else:
        s_orifice = f"**Orifice**: for a least damping ratio >= {min_damping:g} over {fr_text}, {ch.summary()}."
    z_now = float(np.min(lin["min_damping"]))
    s_orifice += (f" The present d_r2 = {to_mm(p.d_r2):.3f} mm has {z_now:.4f} at the sampled flows "
                  f"({'meets' if z_now >= min_damping else 'misses'} the requirement).")
    statements = [s_stab, s_view, s_speed, s_orifice]
    circ = None
    if circuit is not None:
        from .circuit_stability import circuit_stability
        cs = circuit_stability(p, circuit=circuit, flow=q_rated, model="original")
        circ = {"circuit": circuit.to_dict(), **cs.to_dict()}
        word = {True: "stable", False: "UNSTABLE", None: "not decided"}
        statements.insert(1, (
            f"**In its circuit** ({circuit.describe()}) at {_lpm(q_rated)}: the coupled valve + line model is "
            f"**{word[cs.stable_eigen]}** by its eigenvalues and {word[cs.stable_nyquist]} by the Nyquist criterion "
            f"on the minor loop; least damping ratio {cs.least_damping:.4f} in a {cs.critical_kind} at "
            f"{cs.critical_frequency:.4g} rad/s ({cs.critical_frequency / (2 * np.pi):.4g} Hz). The rest of this "
            "report is the valve alone (V_A its own inlet chamber)."))

    # -- figures ------------------------------------------------------------------------------------
    step(steps[5])
    title = f"{variant}"
    _figures(ctx, p, q_rated, q_worst, fr, g, sa, sim, rec, title)
    bar.update()

    # -- REPORT.md ----------------------------------------------------------------------------------
    step(steps[6])
    text = _markdown(p, variant, q_rated, fr_text, statements, md, q_worst, rec, metrics)
    report = ValveReport(params=p, variant=variant, flow=q_rated, flow_range=fr, flows=flows, stable=stable,
                         min_damping=z_worst, worst_flow=q_worst, max_real_part=max_re, mode=mode_name,
                         mode_frequency=mode_w, loop_view=lv, step=metrics, recommendation=rec, circuit=circ,
                         statements=statements, markdown=text, outdir=ctx.outdir)
    ctx.write_text("REPORT.md", text)
    ctx.write_text("report.json", json.dumps(report.to_dict(), indent=1, allow_nan=False) + "\n")
    bar.update()
    bar.close()
    report.written = list(ctx.written)
    return report


def _figures(ctx, p, q_rated, q_worst, fr, g, sa, sim, rec, variant):
    from .plotting import frequency as pf

    # Bode of the coupled p_s/Q, original and contrast valve
    w = np.logspace(1, 6, g["bode"])
    systems = {}
    for model, label in (("original", "original (with R2)"), ("contrast", "contrast (no R2)")):
        sys_ = state_space(p, flow=q_rated, model=model)
        systems[label] = sys_[OUTPUT_NAMES[model].index("p_s"), 0]             # p_s/Q of the coupled model
    bode = bode_data(systems, w, title="", units="Pa/(m^3/s)")                 # the figure title names the valve
    fig = _first_axes(pf.plot_bode(bode)).figure
    fig.suptitle(f"Bode diagram of p_s/Q (coupled model), {_lpm(q_rated)}\n{variant}", fontsize=9)
    ctx.save_figure(fig, "bode.png")

    # poles at the rated flow and at the least damped flow
    systems = {f"{_lpm(q_rated)}": (sa.coupled["original"].poles, sa.coupled["original"].zeros)}
    if abs(q_worst - q_rated) > 1e-9:
        rated = stability_analysis(params=p, flow=q_rated).coupled["original"]
        systems = {f"rated {_lpm(q_rated)}": (rated.poles, rated.zeros),
                   f"least damped {_lpm(q_worst)}": (sa.coupled["original"].poles, sa.coupled["original"].zeros)}
    ax = _first_axes(pf.plot_pole_zero_map(systems))
    ax.figure.suptitle(f"Poles of the coupled model at {', '.join(systems)}\n{variant}", fontsize=9)
    ctx.save_figure(ax.figure, "poles.png")

    # locus over d_r2 at the rated flow
    d_vals = np.linspace(D_R2_RANGE[0], D_R2_RANGE[1], g["locus"])
    loc = parameter_locus(params=p, name="d_r2", values=d_vals, flow=q_rated)
    drawn = loc.plot()
    ax = _first_axes(drawn)
    ax.figure.suptitle(f"Pole locus over d_r2 = {to_mm(d_vals[0]):.2g}-{to_mm(d_vals[-1]):.2g} mm, "
                       f"{_lpm(q_rated)}\n{variant}", fontsize=9)
    ctx.save_figure(ax.figure, "locus_dr2.png")

    # step response
    drawn = sim.plot()
    ax = _first_axes(drawn)
    ax.figure.suptitle(f"Step 0 -> {_lpm(q_rated)} (nonlinear model), d_r2 = {to_mm(p.d_r2):.3g} mm\n{variant}",
                       fontsize=9)
    ctx.save_figure(ax.figure, "step.png")

    # stability map d_r2 x flow
    m = linear_stability_map(p, x=("d_r2", np.linspace(D_R2_RANGE[0], D_R2_RANGE[1], g["map_d_r2"])),
                             y=("flow", np.linspace(fr[0], fr[1], g["map_flows"]) if fr[1] > fr[0]
                                else np.array([fr[0], fr[0] * 1.01])), progress=False)
    drawn = m.plot()
    ax = _first_axes(drawn)
    ax.figure.suptitle(f"Least damping ratio over d_r2 x flow {to_lpm(fr[0]):.3g}-{to_lpm(fr[1]):.3g} L/min\n{variant}", fontsize=9)
    ctx.save_figure(ax.figure, "stability_map_dr2_flow.png")

    # the orifice choice
    drawn = rec.plot()
    ax = _first_axes(drawn)
    ax.set_title(f"Worst-case damping over {to_lpm(fr[0]):.3g}-{to_lpm(fr[1]):.3g} L/min against d_r2\n{variant}",
                 fontsize=9)
    ctx.save_figure(ax.figure, "orifice.png")


def _first_axes(drawn):
    """The first Axes of what a ``.plot()`` returned (an Axes, artists, or tuples of them)."""
    stack = [drawn]
    while stack:
        d = stack.pop(0)
        if hasattr(d, "figure") and hasattr(d, "set_title"):
            return d
        if hasattr(d, "axes") and getattr(d, "axes", None) is not None and hasattr(d.axes, "set_title"):
            return d.axes
        if isinstance(d, dict):
            stack.extend(d.values())
        elif isinstance(d, (list, tuple, np.ndarray)):
            stack.extend(list(np.ravel(np.asarray(d, dtype=object))))
    raise ReliefValveError("report: a plot returned nothing to save")


def _response_text(q_rated, metrics) -> str:
    """The answer on the step response: reach time and overshoot, then how it ends: settled
    within +/- 2 %, or still oscillating over the final window (with its ripple, its frequency and,
    when a poppet hits its seat repeatedly there, the chatter), as the simulator's metrics say."""
    from .simulation import WINDOW
    from .simulation.metrics import CHATTER_IMPACTS, CHATTER_RIPPLE
    overshoot = metrics.get("overshoot", float("nan"))
    final = metrics["final_p_s"]
    text = (f"**Response**: after a flow step 0 -> {_lpm(q_rated)} (nonlinear model, Eqs. 8-18) p_s reaches 98 % "
            f"of its final {to_mpa(final):.4g} MPa after {_ms(metrics['reach_time'])}, "
            + (f"with an overshoot of {overshoot * 100:.3g} % (peak {to_mpa(metrics['peak_p_s']):.4g} MPa)"
               if overshoot >= OVERSHOOT_FLOOR else "without overshoot"))
    ripple = metrics["ripple"]
    if not (np.isfinite(ripple) and ripple >= CHATTER_RIPPLE * abs(final)):
        return text + f", and stays within +/- 2 % after {_ms(metrics['settling_time'])}."
    w_ms = f"{WINDOW * 1e3:.3g} ms"
    freq = metrics.get("dominant_frequency", float("nan"))
    at = f" at {freq / (2 * np.pi):.4g} Hz" if np.isfinite(freq) else ""
    if metrics.get("chatter") == 1.0:
        hits = [(k, int(metrics.get(f"{k}_seat_impacts", 0))) for k in ("pilot", "main")]
        hits = [(k, n) for k, n in hits if n]
        who = " and ".join(f"the {k} poppet {n} times" if i else f"the {k} poppet hits its seat {n} times"
                           for i, (k, n) in enumerate(hits))
        which = "one of them " if len(hits) > 1 else ""
        return (text + f", but does not settle: **the valve chatters**. p_s oscillates by {to_mpa(ripple):.3g} MPa "
                f"peak to peak over the last {w_ms}{at}, and {who} over the run ({which}at least "
                f"{CHATTER_IMPACTS} times within those last {w_ms}).")
    if np.isfinite(metrics.get("oscillation_frequency", float("nan"))):
        return (text + f", but does not settle: p_s oscillates by {to_mpa(ripple):.3g} MPa peak to peak over the "
                f"last {w_ms}{at}, a sustained oscillation without chatter.")
    return (text + f", and has not settled by the end of the run: p_s still moves by {to_mpa(ripple):.3g} MPa "
            f"peak to peak over the last {w_ms}{at}, decaying.")


def _inputs_table(p) -> list:
    rows = ["| symbol | meaning | value | Table 3 |", "|---|---|---|---|"]
    base = ValveParameters()
    for name, val in p.to_dict().items():
        info = parameter_info(name)
        tu = info["table_unit"] or None
        v = format_quantity(val, info["unit"], tu, digits=4)
        t3 = format_quantity(getattr(base, name), info["unit"], tu, digits=4)
        changed = val != getattr(base, name)
        v, t3 = v.replace("**", "^"), t3.replace("**", "^")
        rows.append(f"| `{name}` | {info['description']} | {'**' + v + '**' if changed else v} | {t3} |")
    return rows


def _markdown(p, variant, q_rated, fr_text, statements, md, q_worst, rec, metrics) -> str:
    from . import __version__
    diffs = p.differences()
    lines = [f"# Design report: {variant}", "",
             f"Generated by `reliefvalve report` (reliefvalve_lti {__version__}). Every number below is computed by "
             f"the toolkit; rated flow {_lpm(q_rated)}, flow range {fr_text}.", "", "## Answers", ""]
    lines += [f"* {s}" for s in statements]
    lines += ["", f"### Modes at {_lpm(q_worst)} (least damped flow)", "",
              "| mode | pole [rad/s] | natural frequency [Hz] | damping ratio |", "|---|---|---|---|"]
    names = md.names
    for i, z in enumerate(md.poles):
        if z.imag < 0:
            continue
        sign = "+/-" if z.imag > 0 else ""
        pole = f"{z.real:.4g} {sign} {abs(z.imag):.4g}j" if z.imag > 0 else f"{z.real:.4g}"
        lines.append(f"| {names[i]} | {pole} | {abs(z) / (2 * np.pi):.4g} | {md.damping_ratio[i]:.4f} |")
    lines += ["", "## Figures", "",
              "![Bode diagram](bode.png)", "",
              f"Bode diagram of p_s/Q of the coupled model at {_lpm(q_rated)}, with R2 and without (contrast).", "",
              "![poles](poles.png)", "", "Poles of the coupled model (complex plane and damping against frequency).",
              "", "![locus](locus_dr2.png)", "", f"Poles as d_r2 varies, each at its own operating point, "
              f"{_lpm(q_rated)}.", "", "![step response](step.png)", "",
              f"Nonlinear step response 0 -> {_lpm(q_rated)} (reach time {_ms(metrics['reach_time'])}).", "",
              "![stability map](stability_map_dr2_flow.png)", "",
              "Least damping ratio over d_r2 and flow; the boundary of linear stability is drawn.", "",
              "![orifice choice](orifice.png)", "",
              "Worst-case damping over the flow range against d_r2, the requirement, the feasible diameters and "
              "the size to drill with its tolerance band.", "", "## Inputs", ""]
    lines += _inputs_table(p)
    lines += ["", f"Rated flow {_lpm(q_rated)}; flow range {fr_text}. Values in bold differ from Table 3. "
              "SI values are in `report.json`.", ""]
    if not diffs:
        from .paper_values import TABLE4, TABLE4_FLOW
        from .steady_state import operating_point as _op
        op = _op(p, flow=TABLE4_FLOW, warn=False)
        lines += ["## Comparison with the paper", "",
                  "The parameters are Table 3, so the paper applies: at 90 L/min the toolkit's operating point "
                  f"is p_s = {to_mpa(op.p_s):.4g} MPa (Table 4: {to_mpa(TABLE4['p_s']):.4g} MPa), "
                  f"x = {to_mm(op.x):.3g} mm (Table 4: {to_mm(TABLE4['x']):.3g} mm), y = {to_mm(op.y):.3g} mm "
                  f"(Table 4: {to_mm(TABLE4['y']):.3g} mm). The full reproduction is `reliefvalve figures`.", ""]
    else:
        lines += ["The parameters differ from Table 3 (" + ", ".join(f"`{k}`" for k in diffs)
                  + "), so nothing here is compared with the paper.", ""]
    return "\n".join(lines)
