"""Core subcommands: params, operating-point, coefficients, poles, figures."""
from __future__ import annotations

import numpy as np

from .common import resolve, emit_json, emit_table, write_csv, parse_range
from ..units import format_quantity

L_PER_MIN = 60e3


def register(sub, common):
    p = sub.add_parser("params", parents=[common], help="print the effective parameter set (units; --toml for a parameter file)",
                       description="Print the effective parameter set: Table 3, overridden by --params, then --set.")
    p.add_argument("--toml", action="store_true", help="print as a TOML parameter file")
    p.set_defaults(func=cmd_params)

    p = sub.add_parser("operating-point", parents=[common], help="steady state, Eqs. (1)-(7): p_s, p_b, p_c [Pa], x, y [m]",
                       description="Solve the static Eqs. (1)-(7) at the flow (default 90 L/min).")
    p.set_defaults(func=cmd_operating_point)

    p = sub.add_parser("coefficients", parents=[common], help="linearised coefficients: Table 1 and the reconstructed Table 2 (SI, rad/s)",
                       description="Linearised coefficients K_A..K_G, G_r, f_1, f_2, K_m1, K_m2, K_h1, omega_n, zeta_n at the operating point.")
    p.add_argument("--csv", metavar="FILE", default=None, help="also write name,value,unit as CSV")
    p.set_defaults(func=cmd_coefficients)

    p = sub.add_parser("poles", parents=[common], help="poles of the full coupled linear model [rad/s]",
                       description="Poles of the full coupled linear model (Eqs. 19-27).")
    p.add_argument("--model", choices=["original", "contrast"], default="original",
                   help="original (with R2) or contrast (no R2) valve (default: original)")
    p.add_argument("--csv", metavar="FILE", default=None, help="also write the poles as CSV")
    p.set_defaults(func=cmd_poles)

    p = sub.add_parser("static", parents=[common], help="static p-Q characteristic, Eqs. (1)-(7), and cracking pressures",
                       description="Static pressure-flow characteristic from the steady state at each flow.")
    p.add_argument("--range", metavar="A:B:N", default="1:180:60",
                   help="flows from A to B L/min in N points (default 1:180:60; units may be given, e.g. 0.1:3e-3m^3/s:50)")
    p.add_argument("--csv", metavar="FILE", default=None, help="also write the table as CSV (SI units)")
    p.set_defaults(func=cmd_static)

    p = sub.add_parser("figures", parents=[common], help="regenerate every figure and REPORT.md",
                       description="Regenerate every figure of the paper and the reproduction report REPORT.md.")
    p.add_argument("--out", metavar="DIR", default="figures", help="output folder (default: figures)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--only", metavar="SECTION", action="append", default=None,
                   help="regenerate only these report sections (repeatable; default: all)")
    p.add_argument("--readme", metavar="README.md", default=None,
                   help="also rewrite the generated summary block of this README")
    p.set_defaults(func=cmd_figures)


def cmd_params(args):
    params, flow = resolve(args)
    if args.toml:
        text = params.to_toml().rstrip("\n")
        print(text)
        print(f'flow = "{flow * L_PER_MIN:.10g} L/min"')
        return 0
    from ..parameters import parameter_info
    d = params.to_dict()
    if args.json:
        emit_json({"parameters": d, "flow": flow, "A_1": params.A_1, "A_2": params.A_2})
        return 0
    rows = []
    for name, v in d.items():
        info = parameter_info(name)
        tu = info["table_unit"] or ""
        shown = format_quantity(v, info["unit"], tu or None, digits=6)
        rows.append([name, f"{v:.6g}", info["unit"].replace("**", "^"), shown, info["description"]])
    rows.append(["A_1", f"{params.A_1:.6g}", "m^2", "(derived: pi d_1^2/4)", "main poppet area"])
    rows.append(["A_2", f"{params.A_2:.6g}", "m^2", "(derived: pi d_2^2/4)", "pilot poppet area"])
    emit_table(rows, ["name", "SI value", "SI unit", "as in Table 3", "meaning"])
    print(f"flow: {flow:.6g} m^3/s ({flow * L_PER_MIN:.6g} L/min)")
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
    rows = [["flow", f"{flow:.6g} m^3/s", f"{flow * L_PER_MIN:.4f} L/min"],
            ["p_s", f"{op.p_s:.6g} Pa", f"{op.p_s / 1e6:.4f} MPa"],
            ["p_b", f"{op.p_b:.6g} Pa", f"{op.p_b / 1e6:.4f} MPa"],
            ["p_c", f"{op.p_c:.6g} Pa", f"{op.p_c / 1e6:.4f} MPa"],
            ["x", f"{op.x:.6g} m", f"{op.x * 1e3:.4f} mm"],
            ["y", f"{op.y:.6g} m", f"{op.y * 1e3:.4f} mm"],
            ["Q_x", f"{op.Q_x:.6g} m^3/s", f"{op.Q_x * L_PER_MIN:.4f} L/min"],
            ["Q_y", f"{op.Q_y:.6g} m^3/s", f"{op.Q_y * L_PER_MIN:.4f} L/min"]]
    emit_table(rows, ["quantity", "SI", "engineering"], title=f"Operating point ({op.stage})")
    return 0


def cmd_coefficients(args):
    from ..coefficients import coefficients
    params, flow = resolve(args)
    c = coefficients(params, flow)
    if args.csv:
        c.to_csv(args.csv)
    if args.json:
        emit_json(c.to_dict())
        return 0
    emit_table([[k, f"{float(v):.6g}", c.unit(k)] for k, v in c.items()], ["coefficient", "value", "SI unit"],
               title=f"Linearised coefficients at {flow * L_PER_MIN:.4g} L/min")
    return 0


def cmd_poles(args):
    from ..linear_model import poles
    params, flow = resolve(args)
    pl = poles(params, flow=flow, model=args.model)
    if args.csv:
        write_csv(args.csv, ["real_rad_s", "imag_rad_s", "natural_frequency_rad_s", "damping_ratio"],
                  [pl.real, pl.imag, np.abs(pl), -pl.real / np.abs(pl)])
    if args.json:
        emit_json({"model": args.model, "flow": flow, "poles": [[float(z.real), float(z.imag)] for z in pl]})
        return 0
    rows = []
    for z in pl:
        wn = abs(z)
        zeta = -z.real / wn if wn > 0 else float("nan")
        rows.append([f"{z.real:.6g}", f"{z.imag:+.6g}", f"{wn:.6g}", f"{zeta:.4f}"])
    emit_table(rows, ["Re [rad/s]", "Im [rad/s]", "|p| [rad/s]", "damping ratio"],
               title=f"Poles of the {args.model} valve at {flow * L_PER_MIN:.4g} L/min")
    return 0


def cmd_static(args):
    from ..steady_state import static_characteristic
    params, _ = resolve(args)
    flows = parse_range("--range", args.range, "m**3/s", default_unit="L/min")
    if np.any(flows <= 0):
        from .common import CLIError
        raise CLIError(f"--range: {args.range!r} must hold positive flows only")
    ch = static_characteristic(params, flows)
    op = ch.operating_points
    if args.csv:
        ch.to_csv(args.csv)
    if args.json:
        emit_json(ch.to_dict())
        return 0
    rows = [[f"{q * L_PER_MIN:.4g}", f"{ps / 1e6:.4f}", f"{y * 1e3:.4f}", "open" if mo else "seated"]
            for q, ps, y, mo in zip(flows, op.p_s, op.y, np.atleast_1d(op.main_open))]
    c = ch.cracking
    emit_table(rows, ["flow [L/min]", "p_s [MPa]", "y [mm]", "main stage"],
               title=f"Static p-Q characteristic (pilot cracks at {c.pilot / 1e6:.3f} MPa, main at "
                     f"{c.main / 1e6:.3f} MPa / {c.main_flow * L_PER_MIN:.3f} L/min)")
    return 0


def cmd_figures(args):
    from ..reproduction import generate
    params, flow = resolve(args)
    generate(args.out, params=params, flow=flow, quiet=args.quiet, only=args.only, readme=args.readme)
    return 0
