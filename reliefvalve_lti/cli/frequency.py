"""Frequency-domain subcommands: loops, margins, condition, locus."""
from __future__ import annotations

import re

from ..units import to_lpm, to_mm, to_display
from .common import resolve, emit_json, emit_table, CLIError, parse_range, describe_circuit

DECIDING_VIEW = "coupled"
"""The view whose verdict on stability decides (``reliefvalve margins``): the coupled model."""

DECIDING_REASON = ("the coupled model is the whole linearised valve (Eqs. 19-27: both poppets and chambers A, B "
                   "and C together), so its poles are the valve's; each loop closed on its own holds the other "
                   "stage fixed (pilot loop: main poppet held; main loop: p_c held), which is the paper's "
                   "reasoning about the two stages, not a stability test of the whole valve")
"""Why :data:`DECIDING_VIEW` decides, in the words ``margins`` prints."""


def register(sub, common):
    p = sub.add_parser("loops", parents=[common],
                       help="exact loop transfer functions, Eqs. (28), (31), (32), (34): num/den in s [rad/s]",
                       description="Exact loop transfer functions of the pilot and main stages (original and contrast "
                                   "valves), solved from the linearised Eqs. (19)-(27). Coefficients in descending "
                                   "powers of s (rad/s), leading denominator coefficient 1; loop gains dimensionless.")
    p.set_defaults(func=cmd_loops)

    p = sub.add_parser("margins", parents=[common],
                       help="gain/phase margins at every crossover, damping, stability/rapidity/immunity",
                       description="Loop-by-loop view (each loop closed on its own: every gain and phase crossover, "
                                   "closed-loop poles) and coupled view (full linear model p_s/Q): damping and "
                                   "frequency of each pole pair, resonant peak, bandwidth and the three qualities; "
                                   "says where the two views disagree about stability. The coupled model decides: "
                                   "it is the whole valve; the loop-by-loop view is the paper's reasoning.")
    p.add_argument("--model", choices=["original", "contrast", "both"], default="both",
                   help="which valve's loops and coupled model to print in the table (default: both; JSON has all)")
    p.set_defaults(func=cmd_margins, circuit_ok=True)

    p = sub.add_parser("condition", parents=[common],
                       help="Condition I / II of the main stage (Eqs. 35-49) from the exact roots",
                       description="omega_c/omega_1, K_h1/K_m1, the exact roots omega_alpha, omega_beta, zeta_beta of "
                                   "the cubic Eq. (35), the classification into Condition I, II or neither, and the "
                                   "thresholds (and d_r2 ranges) the exact roots support next to the printed ones.")
    p.add_argument("--tolerance", metavar="TOL", default="0.1",
                   help="relative tolerance within which an approximation of Eqs. (42)-(48) holds (default 0.1)")
    p.set_defaults(func=cmd_condition)

    p = sub.add_parser("locus", parents=[common],
                       help="poles of the full model as one parameter varies (each point at its own operating point)",
                       description="Parameter locus of the full coupled linear model: NAME is any parameter of "
                                   "Table 3 or 'flow'; every point is at its own operating point.")
    p.add_argument("--param", metavar="NAME", default="d_r2",
                   help="parameter swept (default d_r2); with a line also line_length or line_diameter")
    p.add_argument("--range", metavar="A:B:N", default="0.1mm:2mm:200", dest="range_",
                   help="values swept, e.g. 0.1mm:2mm:200 or 10:120L/min:50 (default 0.1mm:2mm:200)")
    p.add_argument("--model", choices=["original", "contrast"], default="original")
    p.add_argument("--csv", metavar="FILE", default=None, help="write the tracked branches as CSV")
    p.set_defaults(func=cmd_locus, circuit_ok=True)


def cmd_loops(args):
    from ..loops import loop_coefficients, LOOP_EQUATIONS
    params, flow = resolve(args)
    coeffs = loop_coefficients(params, flow=flow)
    out = {name: {"num": num.tolist(), "den": den.tolist()} for name, (num, den) in coeffs.items()}
    if args.json:
        emit_json(out)
        return 0
    rows = []
    for name, d in out.items():
        rows.append([name, LOOP_EQUATIONS[name], " ".join(f"{c:.6g}" for c in d["num"]),
                     " ".join(f"{c:.6g}" for c in d["den"])])
    emit_table(rows, ["loop", "equation", "numerator (descending powers of s)", "denominator"],
               title=f"Exact loop transfer functions at {to_lpm(flow):.4g} L/min (s in rad/s, loop gains dimensionless)")
    return 0


def _fmt(vals, f="{:.4g}"):
    import numpy as np
    vals = [v for v in vals if np.isfinite(v)]
    return ", ".join(f.format(v) for v in vals) if vals else "-"


def _num(v, spec=".4g", missing="not defined"):
    """A number for human output; a non-finite value becomes ``missing`` (never 'nan')."""
    import numpy as np
    v = float(v)
    return format(v, spec) if np.isfinite(v) else missing


def _display(name):
    """``(convert, unit)``: the display unit of a swept parameter or the flow in human output
    (the unit Table 3 and ``sweep`` use: mm for lengths, L/min for flows, MPa for pressures...)."""
    from ..parameters import parameter_info
    if name == "flow":
        return (lambda v: to_display(v, "m**3/s", "L/min")), "L/min"
    if name in ("line_length", "line_diameter"):          # circuit axes: the line in m, its bore in mm
        du = "m" if name == "line_length" else "mm"
        return (lambda v: to_display(v, "m", du)), du
    info = parameter_info(name)
    du = info["table_unit"] or info["unit"]
    return (lambda v: to_display(v, info["unit"], du)), ("-" if du == "dimensionless" else du)


def _cmd_margins_circuit(args, params, flow):
    """``margins`` of the valve in its circuit: the minor loop Z_valve * Y_line, both verdicts."""
    from ..circuit_stability import circuit_stability
    models = ["original", "contrast"] if args.model == "both" else [args.model]
    results = {m: circuit_stability(params, circuit=args.circuit, flow=flow, model=m) for m in models}
    if args.json:
        emit_json({"flow": flow, "circuit": args.circuit.to_dict(), **{m: r.to_dict() for m, r in results.items()}})
        return 0
    word = {True: "stable", False: "UNSTABLE", None: "n/a"}
    rows = [[m, _num(r.gain_margin), _num(r.omega_phase_crossover, ".5g", "none"), _num(r.phase_margin),
             _num(r.omega_gain_crossover, ".5g", "none"), word[r.stable_eigen], word[r.stable_nyquist],
             _num(r.least_damping), _num(r.critical_frequency, ".5g"), r.critical_kind] for m, r in results.items()]
    emit_table(rows, ["valve", "GM [-]", "w_pc [rad/s]", "PM [deg]", "w_gc [rad/s]", "eigenvalues", "Nyquist",
                      "least damping", "critical mode [rad/s]", "kind"],
               title=f"Minor loop Z_valve * Y_line at {to_lpm(flow):.4g} L/min, valve (V_A = {params.V_A * 1e3:.4g} L) "
                     f"behind a {args.circuit.describe()}")
    return 0


def cmd_margins(args):
    from ..margins import stability_analysis
    params, flow = resolve(args)
    if args.circuit is not None:
        return _cmd_margins_circuit(args, params, flow)
    sa = stability_analysis(params, flow=flow)
    if args.json:
        d = sa.to_dict()
        d["deciding_view"] = DECIDING_VIEW
        d["deciding_view_reason"] = DECIDING_REASON
        emit_json(d)
        return 0
    models = ["original", "contrast"] if args.model == "both" else [args.model]
    rows = []
    for name, la in sa.loops.items():
        if not any(name.endswith(m) for m in models):
            continue
        m, q = la.margins, la.qualities
        rows.append([name, _fmt(m.gain_crossovers), _fmt(m.phase_margins, "{:.1f}"), _fmt(m.phase_crossovers),
                     _fmt(m.gain_margins_db, "{:.1f}"), "stable" if la.closed_loop_stable else "UNSTABLE",
                     _num(q.stability, ".4f"), _num(q.rapidity), _num(q.immunity, ".2f")])
    emit_table(rows, ["loop", "w_gc [rad/s]", "PM [deg]", "w_pc [rad/s]", "GM [dB]", "closed loop",
                      "stability", "rapidity [rad/s]", "immunity [dB]"],
               title=f"Loops closed on their own at {to_lpm(flow):.4g} L/min")
    print()
    rows = []
    for m in models:
        ca = sa.coupled[m]
        for md in ca.modes:
            rows.append([m, _num(md.pole.real, ".6g"), _num(md.pole.imag, "+.6g"), _num(md.omega_n, ".6g"),
                         _num(md.zeta, ".4f")])
    emit_table(rows, ["valve", "Re p [rad/s]", "Im p [rad/s]", "natural frequency [rad/s]", "damping"],
               title="Coupled model p_s/Q: poles (pairs listed once)")
    print()
    rows = [[m, "stable" if sa.coupled[m].stable else "UNSTABLE", _num(sa.coupled[m].qualities.stability, ".4f"),
             _num(sa.coupled[m].qualities.rapidity), _num(sa.coupled[m].metrics.resonant_peak_db, ".3f", "no peak"),
             _num(sa.coupled[m].qualities.immunity, ".2f")] for m in models]
    emit_table(rows, ["valve", "coupled", "stability (min damping)", "rapidity (bandwidth) [rad/s]",
                      "resonant peak [dB]", "immunity [dB]"], title="Coupled model: three qualities")
    print()
    for s in sa.statements():
        if any(s.startswith(m) for m in models):
            print(re.sub(r"\bnan\b", "not defined", s))
    print()
    print(f"Which view decides: the {DECIDING_VIEW} model. Why: {DECIDING_REASON}.")
    agreement = sa.agreement()
    for m in models:
        loop_stable, coupled_stable, agree = agreement[m]
        print(f"{m} valve: {_verdict_line(sa.coupled[m], coupled_stable)}; "
              + ("the loop-by-loop view agrees." if agree else
                 f"the loop-by-loop view says {'stable' if loop_stable else 'unstable'}, "
                 "which does not decide."))
    return 0


def _verdict_line(ca, stable):
    """``STABLE (coupled model: least damping ratio ... at ... rad/s = ... Hz)`` for one valve."""
    import numpy as np
    modes = [md for md in ca.modes if np.isfinite(md.zeta)]
    where = ""
    if modes:
        least = min(modes, key=lambda md: md.zeta)
        where = (f" of the mode at {_num(least.omega_n)} rad/s = {_num(least.omega_n / (2 * np.pi))} Hz")
    return (f"{'STABLE' if stable else 'UNSTABLE'} by the coupled model (least damping ratio "
            f"{_num(ca.qualities.stability, '.4f')}{where}, max Re p = {_num(ca.max_real_part)} rad/s)")


def cmd_condition(args):
    import numpy as np
    from ..normalisation import classify, dr2_ranges
    try:
        tol = float(args.tolerance)
    except ValueError:
        raise CLIError(f"--tolerance: {args.tolerance!r} is not a number (e.g. 0.1)") from None
    if not (0 < tol < 1):
        raise CLIError(f"--tolerance: {args.tolerance!r} must lie between 0 and 1 (a relative tolerance, e.g. 0.1)")
    params, flow = resolve(args)
    c = classify(params, flow=flow, tol=tol)
    r = dr2_ranges(params, flow=flow, tol=tol)
    if args.json:
        d = c.to_dict()
        d["d_r2_ranges"] = {k: v for k, v in r.to_dict().items() if k != "thresholds"}
        d["tolerance"] = tol
        emit_json(d)
        return 0
    th = c.thresholds
    ro = c.roots
    apx = ro.approximations()
    print(f"omega_c/omega_1 = {_num(c.ratio, '.6g')}, K_h1/K_m1 = {_num(c.K, '.6g')}: Condition {c.condition} "
          f"(exact roots, {100 * tol:g} % tolerance); printed inequalities satisfied: {', '.join(c.printed) or 'none'}")
    units = {"omega_alpha": "rad/s", "omega_beta": "rad/s", "zeta_beta": "-"}
    rows = [[f"{k} [{units[k]}]", _num(getattr(ro, k), ".6g"), _num(apx["I"][i], ".6g"), _num(apx["II"][i], ".6g")]
            for i, k in enumerate(("omega_alpha", "omega_beta", "zeta_beta"))]
    emit_table(rows, ["root (Eq. 35)", "exact", "Condition I (Eqs. 42-44)", "Condition II (Eqs. 46-48)"])
    rows = [["Condition I", f">= {_num(th.printed_I_min)}", *_condition_cells(th.condition_I_min, r.condition_I_min,
                                                                             ">=", tol)],
            ["Condition II", f"<= {_num(th.printed_II_max)}", *_condition_cells(th.condition_II_max,
                                                                               r.condition_II_max, "<=", tol)]]
    emit_table(rows, ["", "printed omega_c/omega_1", "exact roots support", "d_r2 range"])
    if th.three_real_roots:
        lo, hi = th.three_real_roots
        dr = ""
        if r.three_real_roots and all(np.isfinite(r.three_real_roots)):
            dr = f" (d_r2 = {to_mm(r.three_real_roots[0]):.4g} to {to_mm(r.three_real_roots[1]):.4g} mm)"
        print(f"three real roots (no oscillatory quadratic) for omega_c/omega_1 = {_num(lo)} to {_num(hi)}{dr}")
    return 0


def _condition_cells(ratio, d_r2, sign, tol):
    """The "exact roots support" and "d_r2 range" cells of one Condition, in words where it holds nowhere."""
    import numpy as np
    from ..normalisation import DR2_BRACKET
    if not (np.isfinite(ratio) and ratio > 0):
        return [f"nowhere (within {100 * tol:g} %)", "none"]
    if not np.isfinite(d_r2):
        return [f"{sign} {ratio:.4g}", f"not reached for d_r2 in {to_mm(DR2_BRACKET[0]):g} to "
                                       f"{to_mm(DR2_BRACKET[1]):g} mm"]
    return [f"{sign} {ratio:.4g}", f"{sign} {to_mm(d_r2):.4g} mm"]


def cmd_locus(args):
    from ..locus import parameter_locus
    from ..parameters import resolve_name, parameter_info
    from ..locus import CIRCUIT_AXES
    line_axis = args.param in CIRCUIT_AXES
    params, flow = resolve(args, line_axes=(args.param,) if line_axis else ())
    if line_axis:
        name, unit = args.param, "m"
    else:
        name = args.param if args.param == "flow" else resolve_name(args.param, "--param")
        unit = "m**3/s" if name == "flow" else parameter_info(name)["unit"]
    values = parse_range("--range", args.range_, unit)
    if line_axis:
        from ..study import check_axis_values
        check_axis_values(name, values, option="--range", allow_implausible=args.allow_implausible)
    loc = parameter_locus(params, name=name, values=values, flow=flow, model=args.model, circuit=args.circuit)
    if args.csv:
        loc.to_csv(args.csv)
    if args.json:
        emit_json(loc.to_dict())
        return 0
    conv, du = _display(name)
    rows = [[f"{conv(v):.6g}", _num(mr, ".6g"), _num(z, ".4f")]
            for v, mr, z in zip(loc.values, loc.max_real_part, loc.min_damping)]
    where = "" if name == "flow" else f" at {to_lpm(flow):.4g} L/min"
    if args.circuit is not None:
        where += f", behind a {describe_circuit(args.circuit, (name,))}"
    emit_table(rows, [f"{name} [{du}]", "max Re p [rad/s]", "least damping"],
               title=f"Locus of {name} ({args.model} valve{where})")
    for b in loc.stability_boundaries():
        print(f"stability boundary at {name} = {conv(b['value']):.6g} {du} ({b['direction']} for increasing "
              f"{name}; {_num(b['frequency'])} rad/s)")
    return 0
