"""Calibration subcommand: ``reliefvalve fit TRACE.csv --free V_A,E --out fitted.toml``.

Reads a measured trace (CSV, units in the header brackets), fits the free parameters of
the valve model to it (:func:`reliefvalve_lti.calibration.calibrate`), prints the table
of estimates with their 95 % intervals, and writes the fitted parameter file (the
intervals as comments; readable by ``--params``).  The flow input is the trace's flow
column; without one (or with ``--t-step``) a step of ``--flow`` at ``--t-step``.
"""
from __future__ import annotations

import math
import re

from .common import resolve, emit_json, emit_table, CLIError, parse_flow, check_png, check_file
from ..units import to_si

_NUMBER = re.compile(r"^\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*$")
_LEAD = re.compile(r"^\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def register(sub, common):
    p = sub.add_parser("fit", parents=[common],
                       help="fit model parameters (e.g. V_A, E) to a measured trace, with 95 %% intervals",
                       description="Fit free parameters of the nonlinear valve model to a measured trace (CSV with "
                                   "units in the header: 't [s]', 'p_s [MPa]', optionally 'Q [L/min]', 'x [mm]', "
                                   "'y [mm]'). Prints the estimates with standard errors and 95 % intervals and "
                                   "writes the fitted parameter file.")
    p.add_argument("trace", metavar="TRACE.csv", help="the measured trace")
    p.add_argument("--free", metavar="NAMES", default="V_A,E", help="parameters to fit, comma separated (default V_A,E)")
    p.add_argument("--bounds", metavar="NAME=LO:HI", action="append", default=[],
                   help="bounds of a free parameter, e.g. V_A=0.1L:3L (repeatable or comma separated; a unit on HI "
                        "applies to LO; default a factor of 10 each side of the start)")
    p.add_argument("--out", metavar="FILE.toml", required=True, help="write the fitted parameter file here")
    p.add_argument("--png", metavar="FILE.png", default=None, help="also draw the fit into a PNG file")
    p.add_argument("--model", choices=["original", "contrast"], default="original",
                   help="original (with R2) or contrast (no R2) valve (default: original)")
    p.add_argument("--t-step", metavar="T", default=None,
                   help="time of a flow step 0 -> --flow (default 50 ms when the trace has no flow column; "
                        "giving it overrides the trace's flow column)")
    p.add_argument("--flow-initial", metavar="Q", default=None, help="flow before the step (default 0: from rest)")
    p.add_argument("--starts", metavar="N", default=None,
                   help="points of the global stage (default 4 n + 4 for n free parameters; 0: local fit only)")
    p.set_defaults(func=cmd_fit)


def parse_bounds(items, free) -> dict:
    """``["V_A=0.1L:3L", "E=0.5GPa:2GPa"]`` (or comma separated) -> ``{name: (lo, hi)}`` [SI]."""
    from ..parameters import parameter_info, resolve_name
    out = {}
    for item in items:
        for part in (s for s in item.split(",") if s.strip()):
            if "=" not in part or ":" not in part:
                raise CLIError(f"--bounds: {part!r} is not NAME=LO:HI (e.g. V_A=0.1L:3L)")
            name, rng = part.split("=", 1)
            name = resolve_name(name.strip(), "--bounds")
            if name not in free:
                raise CLIError(f"--bounds: {name!r} is not a free parameter (--free {','.join(free)})")
            a, b = (s.strip() for s in rng.split(":", 1))
            unit = parameter_info(name)["unit"]
            if _NUMBER.match(a) and not _NUMBER.match(b):
                a = f"{a} {_LEAD.sub('', b).strip()}"
            lo, hi = to_si(f"--bounds {name}", a, unit), to_si(f"--bounds {name}", b, unit)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise CLIError(f"--bounds: {part.strip()!r} must give 0 < LO < HI")
            out[name] = (lo, hi)
    return out


def cmd_fit(args):
    from ..calibration import calibrate
    from ..parameters import resolve_name
    from ..traces import read_trace
    params, flow = resolve(args)                       # parameter errors first, then the trace
    free = tuple(resolve_name(s.strip(), "--free") for s in args.free.split(",") if s.strip())
    if not free:
        raise CLIError("--free: name at least one parameter, e.g. --free V_A,E")
    bounds = parse_bounds(args.bounds, free)
    check_png(args.png)
    check_file(args.out, "--out")
    starts = None
    if args.starts is not None:
        try:
            starts = int(args.starts)
        except ValueError:
            raise CLIError(f"--starts: {args.starts!r} is not a whole number") from None
        if not 0 <= starts <= 10_000:
            raise CLIError(f"--starts: {starts} must be between 0 and 10000")
    trace = read_trace(args.trace)
    scenario = None
    if args.t_step is not None or trace.flow is None:
        t_step = to_si("--t-step", args.t_step or "50 ms", "s")
        if not (math.isfinite(t_step) and t_step >= 0):
            raise CLIError(f"--t-step: {args.t_step!r} must be a non-negative time (e.g. '50 ms')")
        q0 = 0.0
        if args.flow_initial is not None and to_si("--flow-initial", args.flow_initial, "m**3/s") != 0:
            q0 = parse_flow(args.flow_initial, "--flow-initial")
        scenario = {"kind": "step", "flow": flow, "t_step": t_step, "flow_initial": q0}
    res = calibrate(params, trace, free=free, bounds=bounds or None, scenario=scenario, model=args.model,
                    starts=starts)
    from ..export import atomic_write_text
    atomic_write_text(args.out, res.to_toml())
    if args.png:
        from ..plotting.calibration import save_calibration_plot
        save_calibration_plot(res, args.png)
    if args.json:
        emit_json({"estimates": {k: {"value": e.value, "std_error": e.std_error, "low": e.low, "high": e.high,
                                     "unit": e.unit, "on_bound": e.on_bound} for k, e in res.estimates.items()},
                   "correlation": res.correlation, "residuals": res.residuals, "warnings": list(res.warnings),
                   "n_simulations": res.n_simulations, "out": args.out})
        return 0
    emit_table(res.table(), ["parameter", "value", "std error", "95 % low", "95 % high", "unit", "note"],
               title=f"Fit of {', '.join(free)} to {args.trace} ({args.model} valve, {len(trace)} samples of "
                     f"{', '.join(trace.names)})")
    for c, d in res.residuals.items():
        label, unit, conv = trace.display(c)
        print(f"residual {c}: rms {conv(d['rms']):.4g} {unit} (initial {conv(d['rms_initial']):.4g} {unit}; "
              f"noise estimated {conv(d['noise']):.4g} {unit})")
    print(f"{res.n_simulations} simulations, {res.wall_time:.2f} s; wrote {args.out}")
    return 0
