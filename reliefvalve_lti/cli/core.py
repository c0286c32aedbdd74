"""Core subcommands: params, operating-point, coefficients, poles, static, figures.

Human-readable output shows flows in L/min, lengths in mm and pressures in MPa (other
quantities in SI); ``--json`` output is SI throughout."""
from __future__ import annotations

import math

from .common import resolve, emit_json, emit_table, write_csv, parse_range, CLIError, output_folder
from ..units import format_quantity, to_lpm, to_mm, to_mpa


def register(sub, common):
    p = sub.add_parser("params", parents=[common], help="print the effective parameter set (units; --toml for a parameter file)",
                       description="Print the effective parameter set: Table 3, overridden by --params, then --set, "
                                   "then --set-pressure. --toml writes it as a parameter file (with rated_flow, the "
                                   "default flow of every analysis; --flow does not change the rating, "
                                   "--set rated_flow=40L/min does).")
    p.add_argument("--toml", action="store_true", help="print as a TOML parameter file")
    p.add_argument("--set-pressure", metavar="P", default=None,
                   help="choose the pilot spring so that the pilot cracks at P (with a unit, e.g. '16 MPa'; "
                        "a bare number is Pa): p = k_2 x_0 / A_2, Eq. (5) at x = 0")
    p.add_argument("--by", choices=["preload", "stiffness"], default="preload",
                   help="with --set-pressure: change the pre-compression x_0 (default) or the stiffness k_2")
    p.set_defaults(func=cmd_params)

    p = sub.add_parser("operating-point", parents=[common], help="steady state, Eqs. (1)-(7): p_s, p_b, p_c [MPa], x, y [mm]",
                       description="Solve the static Eqs. (1)-(7) at the flow (default: the valve's rated_flow, "
                                   "90 L/min for Table 3).")
    p.set_defaults(func=cmd_operating_point)

    p = sub.add_parser("coefficients", parents=[common], help="linearised coefficients: Table 1 and the reconstructed Table 2 (SI, rad/s)",
                       description="Linearised coefficients K_A..K_G, G_r, f_1, f_2, K_m1, K_m2, K_h1, omega_n, zeta_n at the operating point.")
    p.add_argument("--csv", metavar="FILE", default=None, help="also write name,value,unit as CSV")
    p.set_defaults(func=cmd_coefficients)

    p = sub.add_parser("poles", parents=[common], help="poles of the full coupled linear model [rad/s], named by mode, with a verdict",
                       description="Poles of the full coupled linear model (Eqs. 19-27) at the flow (default: the "
                                   "valve's rated_flow, 90 L/min for Table 3), each named by the parts of the valve "
                                   "that dominate it (participation factors), and whether the valve is stable.")
    p.add_argument("--model", choices=["original", "contrast"], default="original",
                   help="original (with R2) or contrast (no R2) valve (default: original)")
    p.add_argument("--csv", metavar="FILE", default=None, help="also write the poles as CSV")
    p.set_defaults(func=cmd_poles, circuit_ok=True)

    p = sub.add_parser("static", parents=[common], help="static p-Q characteristic, Eqs. (1)-(7), and cracking pressures",
                       description="Static pressure-flow characteristic from the steady state at each flow.")
    p.add_argument("--range", metavar="A:B:N", default=None,
                   help="flows from A to B L/min in N points (default: 1/900 to 4/3 of rated_flow in 60 points, "
                        "0.1:120:60 for Table 3; units may be given, e.g. 0.1:3e-3m^3/s:50)")
    p.add_argument("--csv", metavar="FILE", default=None, help="also write the table as CSV (SI units)")
    p.set_defaults(func=cmd_static)

    p = sub.add_parser("figures", parents=[common], help="regenerate every figure and REPORT.md",
                       description="Regenerate every figure of the paper and the reproduction report REPORT.md. "
                                   "Shows a progress bar on a terminal and ends with one line on stdout saying "
                                   "what was written where.")
    p.add_argument("--out", metavar="DIR", default="figures", help="output folder (default: figures)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar on stderr (there is none either when stderr is not a terminal); the "
                        "final line saying what was written where is still printed, on stdout")
    p.add_argument("--only", metavar="SECTION", action="append", default=None,
                   help="regenerate only these report sections (repeatable; default: all)")
    p.add_argument("--readme", metavar="README.md", default=None,
                   help="also rewrite the generated summary block of this README")
    p.add_argument("--jobs", metavar="N", type=int, default=None,
                   help="build up to N report sections at once, in worker processes (default: all cores; "
                        "1: one after the other in this process); the report is the same")
    p.set_defaults(func=cmd_figures, staged=False)


def _num(v, spec=".6g", missing="not defined"):
    """Format a number for human output; non-finite values become words, never 'nan'."""
    v = float(v)
    if math.isnan(v):
        return missing
    if math.isinf(v):
        return "infinite" if v > 0 else "-infinite"
    return format(v, spec)


def cmd_params(args):
    from ..steady_state import set_cracking_pressure, check_plausible
    params, flow = resolve(args, check=False)
    if args.set_pressure is not None:
        params = set_cracking_pressure(params, pressure=args.set_pressure, by=args.by)
    check_plausible(params, flow=flow, allow_implausible=args.allow_implausible)
    if args.toml:
        print(params.to_toml().rstrip("\n"))
        return 0
    from ..parameters import parameter_info
    d = params.to_dict()
    if args.json:
        emit_json({"parameters": d, "flow": flow, "A_1": params.A_1, "A_2": params.A_2})
        return 0
    rows = []
    for name, v in d.items():
        info = parameter_info(name)
        if v is None:                       # a stroke stop that is not set
            rows.append([name, "none", info["unit"].replace("**", "^"), format_quantity(v, info["unit"]),
                         info["description"]])
            continue
        tu = info["table_unit"] or ""
        shown = format_quantity(v, info["unit"], tu or None, digits=6).replace("**", "^")
        rows.append([name, f"{v:.6g}", info["unit"].replace("**", "^"), shown, info["description"]])
    rows.append(["A_1", f"{params.A_1:.6g}", "m^2", "(derived: pi d_1^2/4)", "main poppet area"])
    rows.append(["A_2", f"{params.A_2:.6g}", "m^2", "(derived: pi d_2^2/4)", "pilot poppet area"])
    emit_table(rows, ["name", "SI value", "SI unit", "in the paper's units", "meaning"])
    from ..steady_state import cracking_pressures
    print(f"analysis flow: {to_lpm(flow):.6g} L/min; pilot cracks at {to_mpa(cracking_pressures(params).pilot):.4g} MPa")
    return 0


def cmd_operating_point(args):
    from ..steady_state import operating_point
    params, flow = resolve(args)
    op = operating_point(params, flow)
    d = op.to_dict()
    d["main_stage"] = "open" if op.main_open else "seated"
    d["pilot_stage"] = "open" if op.pilot_open else "seated"
    if args.json:
        emit_json(d)
        return 0
    rows = [["flow", f"{to_lpm(flow):.4f}", "L/min", "flow through the valve Q_p - Q_L"],
            ["p_s", f"{to_mpa(op.p_s):.4f}", "MPa", "inlet pressure (chamber A)"],
            ["p_b", f"{to_mpa(op.p_b):.4f}", "MPa", "main spring chamber B"],
            ["p_c", f"{to_mpa(op.p_c):.4f}", "MPa", "pilot chamber C"],
            ["x", f"{to_mm(op.x):.4f}", "mm", "pilot poppet opening"],
            ["y", f"{to_mm(op.y):.4f}", "mm", "main poppet opening"],
            ["Q_x", f"{to_lpm(op.Q_x):.4f}", "L/min", "pilot flow (through R1)"],
            ["Q_y", f"{to_lpm(op.Q_y):.4f}", "L/min", "main port flow"]]
    emit_table(rows, ["quantity", "value", "unit", "meaning"], title=f"Operating point ({op.stage})")
    return 0


def cmd_coefficients(args):
    from ..coefficients import coefficients
    params, flow = resolve(args)
    c = coefficients(params, flow=flow)
    if args.csv:
        c.to_csv(args.csv)
    if args.json:
        emit_json(c.to_dict())
        return 0
    emit_table([[k, _num(v), c.unit(k)] for k, v in c.items()], ["coefficient", "value", "SI unit"],
               title=f"Linearised coefficients at {to_lpm(flow):.4g} L/min")
    return 0


def _circuit_title(circuit) -> str:
    """The circuit in words for a title (m, mm, L)."""
    return f"behind a {circuit.describe()}"


def _cmd_poles_circuit(args, params, flow):
    """``poles`` of the valve in its circuit: the coupled valve + modal line poles, the critical mode."""
    import numpy as np
    from ..circuit_stability import circuit_stability
    r = circuit_stability(params, circuit=args.circuit, flow=flow, model=args.model)
    pl = np.asarray(r.poles)
    zeta = -pl.real / np.abs(pl)
    verdict = (f"{'stable' if r.stable_eigen else 'UNSTABLE'} (least damping {r.least_damping:.4g}, critical mode "
               f"{r.critical_frequency:.5g} rad/s, {r.critical_kind}; {r.line_order} line modes)")
    if args.csv:
        write_csv(args.csv, ["real_rad_s", "imag_rad_s", "natural_frequency_rad_s", "damping_ratio"],
                  [pl.real, pl.imag, np.abs(pl), zeta])
    if args.json:
        emit_json({"model": args.model, "flow": flow, "circuit": args.circuit.to_dict(),
                   "poles": [[float(z.real), float(z.imag)] for z in pl], "stable": bool(r.stable_eigen),
                   "least_damping": r.least_damping, "critical_frequency": r.critical_frequency,
                   "critical_kind": r.critical_kind, "line_order": r.line_order})
        return 0
    rows = [[f"{z.real:.6g}", f"{z.imag:+.6g}", f"{abs(z):.6g}", f"{abs(z.imag) / (2 * np.pi):.4g}", f"{zt:.4f}"]
            for z, zt in zip(pl, zeta)]
    emit_table(rows, ["Re [rad/s]", "Im [rad/s]", "|p| [rad/s]", "f [Hz]", "damping ratio"],
               title=f"Poles of the {args.model} valve (V_A = {params.V_A * 1e3:.4g} L) at {to_lpm(flow):.4g} L/min "
                     f"{_circuit_title(args.circuit)}")
    print(f"verdict: {verdict}")
    return 0


def cmd_poles(args):
    import numpy as np
    from ..linear_model import poles
    from ..modes import modes
    params, flow = resolve(args)
    if args.circuit is not None:
        return _cmd_poles_circuit(args, params, flow)
    pl = poles(params, flow=flow, model=args.model)
    md = modes(params, flow=flow, model=args.model)
    names = md.names
    zeta = md.damping_ratio
    if args.csv:
        write_csv(args.csv, ["real_rad_s", "imag_rad_s", "natural_frequency_rad_s", "damping_ratio", "mode"],
                  [pl.real, pl.imag, np.abs(pl), zeta, names])
    if args.json:
        emit_json({"model": args.model, "flow": flow, "poles": [[float(z.real), float(z.imag)] for z in pl],
                   "modes": md.to_list(), "stable": bool(md.stable)})
        return 0
    rows = []
    for z, zt, name in zip(pl, zeta, names):
        rows.append([f"{z.real:.6g}", f"{z.imag:+.6g}", f"{abs(z):.6g}", f"{abs(z.imag) / (2 * np.pi):.4g}",
                     f"{zt:.4f}", name])
    emit_table(rows, ["Re [rad/s]", "Im [rad/s]", "|p| [rad/s]", "f [Hz]", "damping ratio", "mode"],
               title=f"Poles of the {args.model} valve at {to_lpm(flow):.4g} L/min")
    print(f"verdict: {md.verdict()}")
    return 0


def cmd_static(args):
    import numpy as np
    from ..steady_state import static_characteristic, check_plausible, static_flows, small_opening_mask
    from ..steady_state import SMALL_OPENING_LIMIT
    params, _ = resolve(args)
    if args.range is None:
        flows = static_flows(params, n=60)
    else:
        flows = parse_range("--range", args.range, "m**3/s", default_unit="L/min")
    if np.any(flows <= 0):
        raise CLIError(f"--range: {args.range!r} must hold positive flows only")
    # the flow and p_s limits hold for the whole range; openings that are not small are marked
    check_plausible(params, flow=float(np.max(flows)), allow_implausible=args.allow_implausible, openings=False)
    ch = static_characteristic(params, flows)
    op = ch.operating_points
    if args.csv:
        ch.to_csv(args.csv)
    if args.json:
        emit_json(ch.to_dict())
        return 0
    not_small = np.atleast_1d(small_opening_mask(op))
    rows = [[f"{to_lpm(q):.4g}", f"{to_mpa(ps):.4f}", f"{to_mm(y):.4f}", f"{to_mm(x):.4f}",
             ("open" if mo else "seated") + (" *" if ns else "")]
            for q, ps, y, x, mo, ns in zip(flows, op.p_s, op.y, op.x, np.atleast_1d(op.main_open), not_small)]
    c = ch.cracking
    emit_table(rows, ["flow [L/min]", "p_s [MPa]", "y [mm]", "x [mm]", "main stage"],
               title=f"Static p-Q characteristic (pilot cracks at {to_mpa(c.pilot):.3f} MPa, main at "
                     f"{to_mpa(c.main):.3f} MPa / {to_lpm(c.main_flow):.3f} L/min)")
    if np.any(not_small):
        print(f"* opening not small against its port: the area term neglected in Eqs. (3)/(7) exceeds "
              f"{100 * SMALL_OPENING_LIMIT:.0f} %, so the model is approximate there")
    return 0


def cmd_figures(args):
    from ..reproduction import generate
    params, flow = resolve(args)
    with output_folder(args.out):
        ctx = generate(args.out, params=params, flow=flow, quiet=args.quiet, only=args.only, readme=args.readme,
                       jobs=args.jobs)
    print(ctx.summary())
    return 0
