"""The ``report`` subcommand: a design report of one's own valve (REPORT.md, figures, report.json)."""
from __future__ import annotations

import math
import os
import sys

from .common import resolve, emit_json, CLIError, output_folder
from .design import parse_flow_range, parse_list

__all__ = ["register", "cmd_report"]


def register(sub, common):
    p = sub.add_parser("report", parents=[common],
                       help="design report of your valve: stable or not, which view decides, how fast, which d_r2 "
                            "to drill, with figures",
                       description="A design report of the valve of --params/--set in --out: first the answers (is "
                                   "it stable over its flow range, with the least damping ratio, the flow and the "
                                   "mode; which view decides; the step response's reach time, overshoot and whether it settles or chatters; the "
                                   "d_r2 to drill), then the Bode diagram, poles, locus over d_r2, step response, "
                                   "stability map over d_r2 x flow, the orifice choice and a table of the inputs. "
                                   "Writes REPORT.md, report.json (SI) and six PNG figures; compares with the paper "
                                   "only when the parameters are Table 3.",
                       epilog="Exit status: 0 when the report was written (also when no available size meets the "
                              "damping requirement: the report says so); 2 on bad input (nothing written).")
    p.add_argument("--out", metavar="DIR", default="report", help="output folder (default: report)")
    p.add_argument("--flow-range", metavar="A:B", default=None,
                   help="flow range of the verdict and the orifice choice, e.g. 10:120L/min (default: 10 L/min or 1.5 "
                        "x the main-stage opening flow, to 120 L/min)")
    p.add_argument("--min-damping", metavar="Z", default="0.1",
                   help="damping requirement of the orifice choice (default 0.1)")
    p.add_argument("--tolerance", metavar="T", default="0.01mm",
                   help="manufacturing tolerance of the diameter, +/- T (default 0.01mm)")
    p.add_argument("--sizes", metavar="LIST", default=None,
                   help="available sizes, a list (0.5mm,0.6mm) or a range A:B:N (default: the 0.05 mm drill series, "
                        "0.2-2 mm)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no closing line")
    p.set_defaults(func=cmd_report, circuit_ok=True, staged=False)


def cmd_report(args):
    from ..units import to_si
    from ..valve_report import valve_report
    params, flow = resolve(args)
    try:
        z = float(args.min_damping)
    except ValueError:
        raise CLIError(f"--min-damping: {args.min_damping!r} is not a number") from None
    if not -1.0 <= z <= 1.0:
        raise CLIError(f"--min-damping: {z:g} must be a damping ratio between -1 and 1")
    tol = to_si("--tolerance", args.tolerance, "m")
    if not math.isfinite(tol) or tol < 0:
        raise CLIError(f"--tolerance: {args.tolerance!r} must be a diameter >= 0, e.g. 0.01mm")
    sizes = parse_list("--sizes", args.sizes, "d_r2", args.allow_implausible) if args.sizes else None
    fr = parse_flow_range(args, params) if args.flow_range else None
    with output_folder(args.out):
        rep = valve_report(params, out=args.out, flow=flow, flow_range=fr, min_damping=z, tolerance=tol,
                           sizes=sizes, quiet=args.quiet, circuit=args.circuit)
    if args.json:
        emit_json(rep.to_dict())
    if not args.quiet:
        figs = [f for f in rep.written if f.endswith(".png")]
        print(f"wrote REPORT.md, report.json and {len(figs)} figures to {os.path.abspath(rep.outdir)}",
              file=sys.stderr)
    return 0
