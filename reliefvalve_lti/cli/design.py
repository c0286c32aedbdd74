"""Design-exploration subcommands: sweep, map, uncertainty, recommend, hysteresis.

Ranges are written ``NAME=A:B:N`` (``--x d_r2=0.3mm:2mm:100``, ``--y flow=10:120L/min:100``);
append ``:log`` for geometric spacing (``--y V_A=10mL:5L:40:log``).  A unit written only
on B applies to A too; a value without any unit is SI (flows: m^3/s).  Flow ranges are
``A:B`` (``--flow-range 10:120L/min``).  Lists are comma separated
(``--d-r2 0.4mm,0.8mm,1.6mm``).  Every study runs on all local cores by default
(``--executor``), or on a Dask cluster (``--scheduler ADDRESS``); ``--results FILE`` writes
finished chunks as they come and resumes an interrupted run.
"""
from __future__ import annotations

import contextlib
import math
import re
import sys

from .common import resolve, emit_json, emit_table, CLIError, parse_range, describe_circuit, check_png
from ..units import to_si, to_lpm, to_mm, to_mpa

_NUM = re.compile(r"^\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*$")


# -- option parsing --------------------------------------------------------------------------
def parse_axis(option: str, text: str, allow_implausible: bool = False):
    """``NAME=A:B:N[:log]`` -> ``(name, SI values)``; errors name the option."""
    import numpy as np
    from ..parameters import resolve_name
    from ..study import AXIS_FLOW, axis_unit, check_axis_values, is_circuit_axis
    if text is None or "=" not in text:
        raise CLIError(f"{option}: {text!r} is not NAME=A:B:N (e.g. d_r2=0.3mm:2mm:100 or flow=10:120L/min:100)")
    name, rng = (s.strip() for s in text.split("=", 1))
    if name != AXIS_FLOW and not is_circuit_axis(name):
        name = resolve_name(name, option)
    log = False
    if rng.lower().endswith(":log"):
        rng, log = rng[:-4], True
    vals = parse_range(f"{option} {name}", rng, axis_unit(name))
    if log:
        if vals[0] <= 0 or vals[-1] <= 0:
            raise CLIError(f"{option}: a :log range needs positive ends")
        vals = np.geomspace(vals[0], vals[-1], vals.size)
    check_axis_values(name, vals, option=option, allow_implausible=allow_implausible)
    return name, vals


def parse_pair(option: str, text: str, name: str):
    """``A:B`` with optional units (a unit on B applies to A) -> ``(low, high)`` SI."""
    import numpy as np
    from ..study import axis_unit, check_axis_values
    parts = [s.strip() for s in str(text).split(":")]
    if len(parts) != 2 or not all(parts):
        raise CLIError(f"{option}: {text!r} is not A:B (e.g. 10:120L/min)")
    a, b = parts
    if _NUM.match(a) and not _NUM.match(b):
        unit = re.sub(r"^\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", "", b).strip()
        a = f"{a} {unit}"
    lo, hi = to_si(option, a, axis_unit(name)), to_si(option, b, axis_unit(name))
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0 or hi < lo:
        raise CLIError(f"{option}: {text!r} must give positive ends with A <= B")
    check_axis_values(name, np.array([lo, hi]), option=option)
    return lo, hi


def parse_flow_range(args, params):
    """``--flow-range A:B`` -> ``(low, high)`` [m^3/s], its upper end held to the rating as a single
    ``--flow`` is: more than FLOW_LIMIT_FACTOR (4) times the rated flow is refused unless
    ``--allow-implausible``."""
    from ..steady_state import FLOW_LIMIT_FACTOR
    from ..units import to_lpm
    lo, hi = parse_pair("--flow-range", args.flow_range, "flow")
    rated = float(params.rated_flow)
    if hi > FLOW_LIMIT_FACTOR * rated and not getattr(args, "allow_implausible", False):
        raise CLIError(f"--flow-range: {to_lpm(hi):.4g} L/min is {hi / rated:.3g} times the rated flow "
                       f"{to_lpm(rated):.4g} L/min (more than {FLOW_LIMIT_FACTOR:g} times is outside what the valve "
                       "is rated for; set rated_flow if the rating is wrong, or pass --allow-implausible)")
    return lo, hi


def parse_list(option: str, text: str, name: str, allow_implausible: bool = False):
    """``a,b,c`` or ``A:B:N[:log]`` of values of ``name`` -> SI array."""
    import numpy as np
    from ..study import axis_unit, check_axis_values
    if ":" in text:
        return parse_axis(option, f"{name}={text}", allow_implausible)[1]
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise CLIError(f"{option}: no values in {text!r}")
    vals = np.array([to_si(option, s, axis_unit(name)) for s in items])
    check_axis_values(name, vals, option=option, allow_implausible=allow_implausible)
    return vals


def _positive_int(option, text, lo=1, hi=10_000_000):
    try:
        n = int(text)
    except (TypeError, ValueError):
        raise CLIError(f"{option}: {text!r} is not a whole number") from None
    if not lo <= n <= hi:
        raise CLIError(f"{option}: {n} must be between {lo} and {hi}")
    return n


@contextlib.contextmanager
def _executor(args):
    """The executor keyword arguments of a study; a dask client (--scheduler) is closed afterwards."""
    kw, client = _executor_kwargs(args)
    try:
        yield kw
    finally:
        if client is not None:
            client.close()


def _executor_kwargs(args):
    if getattr(args, "scheduler", None):
        try:
            from distributed import Client
        except ImportError:
            raise CLIError("--scheduler: dask.distributed is not installed (pip install 'reliefvalve_lti[dask]')") from None
        try:
            client = Client(args.scheduler, timeout=10)
        except (OSError, TimeoutError, ValueError) as exc:
            raise CLIError(f"--scheduler: cannot connect to {args.scheduler!r}: {exc}") from None
        return {"client": client}, client
    return {"executor": args.executor}, None


def _flows(args, params, flow, explicit_flow):
    import numpy as np
    from ..steady_state import default_flow_range
    n = _positive_int("--flows", args.flows, 1, 10_000)
    if args.flow_range:
        lo, hi = parse_flow_range(args, params)
    elif explicit_flow:
        return np.array([flow])
    else:
        lo, hi = default_flow_range(params)
    return np.linspace(lo, hi, n) if hi > lo and n > 1 else np.array([lo])


def _study_options(p, nonlinear=True, flows=True, range_default=True):
    g = p.add_argument_group("study options")
    if flows:
        g.add_argument("--flow-range", metavar="A:B", default=None,
                       help="flow range, e.g. 10:120L/min (default: 10 L/min or 1.5 x the main-stage opening "
                            "flow, to 120 L/min)" if range_default else
                            "flow range, e.g. 10:120L/min, each sample's worst case over it (default: the "
                            "operating flow --flow alone)")
        g.add_argument("--flows", metavar="N", default="12", help="flows sampled over the range (default 12)")
    g.add_argument("--model", choices=["original", "contrast"], default="original",
                   help="original (with R2) or contrast (no R2) valve (default: original)")
    if nonlinear:
        g.add_argument("--nonlinear", action="store_true",
                       help="also run the nonlinear batch simulator (step 0 -> Q): ripple, reach and settling time "
                            "(with a line option: the valve fed through its line)")
    g.add_argument("--csv", metavar="FILE", default=None, help="also write the results as CSV (SI units)")
    g.add_argument("--results", metavar="FILE", default=None,
                   help="write finished chunks to FILE as they complete; re-running the same study resumes from it")
    g.add_argument("--executor", choices=["threads", "processes", "serial"], default="threads",
                   help="local execution (default: threads on all cores)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on a Dask cluster, e.g. tcp://10.0.0.5:8786 (needs dask.distributed)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")


# -- registration ----------------------------------------------------------------------------
def register(sub, common):
    p = sub.add_parser("sweep", parents=[common],
                       help="sweep one parameter (default d_r2 0.2-2 mm) over a flow range: stability, rapidity, immunity",
                       description="Sweep one parameter over a flow range: smallest damping ratio and largest real "
                                   "part of the full coupled poles, loop margins, bandwidth and immunity (and, with "
                                   "--nonlinear, step-response ripple and response times); worst case over the flows.")
    p.add_argument("--param", metavar="NAME=A:B:N", default="d_r2=0.2mm:2mm:37",
                   help="swept parameter and range (default d_r2=0.2mm:2mm:37; append :log for geometric spacing); "
                        "with a line also line_length or line_diameter (e.g. line_length=0.5m:10m:40)")
    _study_options(p)
    p.set_defaults(func=cmd_sweep, circuit_ok=True)

    p = sub.add_parser("map", parents=[common], help="two-parameter stability map (linear; --nonlinear adds the ripple map)",
                       description="Stability map over two parameters or a parameter and the flow: largest real part "
                                   "and smallest damping ratio of the full coupled poles at every point (its own "
                                   "operating point); with --nonlinear also the sustained ripple from batch simulation.")
    p.add_argument("--x", metavar="NAME=A:B:N", default="d_r2=0.3mm:2mm:100",
                   help="x axis (default d_r2=0.3mm:2mm:100); a parameter, flow, or with a line line_length / "
                        "line_diameter (e.g. line_length=0.3m:10m:100:log)")
    p.add_argument("--y", metavar="NAME=A:B:N", default="flow=10:120L/min:100", help="y axis (default flow=10:120L/min:100)")
    p.add_argument("--png", metavar="FILE.png", default=None, help="also draw the map(s) into a PNG file")
    _study_options(p, flows=False)
    p.set_defaults(func=cmd_map, circuit_ok=True)

    p = sub.add_parser("uncertainty", parents=[common],
                       help="Latin-hypercube Monte Carlo: probability of stability per candidate d_r2, sensitivity ranking",
                       description="Monte Carlo (Latin hypercube, seeded) over the uncertain coefficients (C_d, C_v, "
                                   "damping f_1/f_2, E, chamber volumes; see reliefvalve_lti.uncertainty): probability "
                                   "of linear stability and distribution of the smallest damping ratio for each "
                                   "candidate d_r2, and which coefficient matters most. With a line (--line-length) "
                                   "each sample is the coupled valve + line model (and, with --nonlinear, the valve "
                                   "simulated behind its line); the factor on E also changes the line's wave speed.")
    p.add_argument("--samples", metavar="N", default="256", help="number of samples (default 256)")
    p.add_argument("--line-length-tolerance", metavar="T", default=None,
                   help="with a line: relative scatter of its length, a fraction (0.1: a uniform factor 0.9-1.1 "
                        "on --line-length)")
    p.add_argument("--seed", metavar="S", default="0", help="seed (default 0); the same seed gives the same result")
    p.add_argument("--d-r2", metavar="LIST", default="0.3mm,0.4mm,0.6mm,0.8mm,1.2mm,1.6mm",
                   help="candidate diameters, a list (0.4mm,0.8mm) or a range A:B:N (default 0.3,0.4,0.6,0.8,1.2,1.6 mm)")
    _study_options(p, range_default=False)
    p.set_defaults(func=cmd_uncertainty, circuit_ok=True)

    p = sub.add_parser("recommend", parents=[common],
                       help="the d_r2 to drill: largest available size that meets a damping (and/or ripple) "
                            "requirement over a flow range, over its whole tolerance band",
                       description="The size to drill: the largest available orifice size (--sizes) whose whole "
                                   "tolerance band (--tolerance) has a smallest damping ratio (full coupled poles) of "
                                   "at least --min-damping at every sampled flow of --flow-range (and, with "
                                   "--max-ripple, a step-response ripple below it), with the margin at the band's "
                                   "worst point and the next larger size, which fails. Also shown: the exact "
                                   "boundary (the largest diameter that meets the requirement), the feasible "
                                   "intervals and a direct re-check at and just above the boundary.",
                       epilog="Exit status: 0 when an available size meets the requirement over its whole band; 1 "
                              "when none does (the best worst-case value and the d_r2 where it was found are "
                              "printed); 2 on bad input.")
    p.add_argument("--min-damping", metavar="Z", default=None, help="required smallest damping ratio, e.g. 0.1")
    p.add_argument("--max-ripple", metavar="R", default=None, help="largest allowed ripple, e.g. 0.39MPa (needs the simulator)")
    p.add_argument("--flow-range", metavar="A:B", default=None,
                   help="flow range, e.g. 10:120L/min (default: 10 L/min or 1.5 x the main-stage opening flow, to 120 L/min)")
    p.add_argument("--flows", metavar="N", default="12", help="flows sampled over the range (default 12)")
    p.add_argument("--d-r2-range", metavar="A:B", default="0.2mm:2mm", help="searched diameters (default 0.2mm:2mm)")
    p.add_argument("--grid", metavar="N", default="37", help="diameters of the coarse scan (default 37)")
    p.add_argument("--tolerance", metavar="T", default="0.01mm",
                   help="manufacturing tolerance of the diameter, +/- T (default 0.01mm)")
    p.add_argument("--sizes", metavar="LIST", default=None,
                   help="available sizes, a list (0.5mm,0.6mm,0.8mm) or a range A:B:N (default: the 0.05 mm drill "
                        "series within --d-r2-range)")
    p.add_argument("--csv", metavar="FILE", default=None,
                   help="also write the coarse scan (d_r2 and the worst case of each required metric, SI) as CSV")
    p.add_argument("--line-lengths", metavar="LIST", default=None,
                   help="with a line: also take the worst case over these line lengths, a list (1m,2m,5m) or a "
                        "range A:B:N (0.5m:5m:10); the line's own modes stay lightly damped, so ask e.g. "
                        "--min-damping 0")
    p.set_defaults(func=cmd_recommend, circuit_ok=True)

    p = sub.add_parser("hysteresis", parents=[common],
                       help="onset of the oscillation and its hysteresis: sweep one parameter forward and back "
                            "with continuation (simulator), supercritical or subcritical",
                       description="Sweep one parameter (the flow, a valve parameter or, with a line, line_length) "
                                   "through its values and back; every point starts from the final state of the "
                                   "previous one, gets a small kick of p_s and dwells until the peak-to-peak of p_s "
                                   "settles. Prints the amplitude on both branches, the onset (first oscillating "
                                   "value going forward), the offset (last one coming back), the verdict "
                                   "(supercritical: together within a grid step; subcritical: apart) and the linear "
                                   "boundary (least damping ratio 0).")
    p.add_argument("--param", metavar="NAME=A:B:N", default=None,
                   help="swept quantity and values, in the order of the forward branch (A > B sweeps downwards), "
                        "e.g. d_r2=0.26mm:0.21mm:11 or flow=10:120L/min:12 (default: the flow over the valve's "
                        "range, 12 values); --flow is the flow of a parameter sweep")
    p.add_argument("--dwell", metavar="T", default="0.2 s", help="simulated time per point (default 0.2 s)")
    p.add_argument("--max-dwell", metavar="T", default=None,
                   help="longest time per point while the amplitude drifts (default 4 x --dwell)")
    p.add_argument("--threshold", metavar="R", default="5e-5",
                   help="peak-to-peak of p_s, relative to p_s, above which a point oscillates (default 5e-5)")
    p.add_argument("--disturbance", metavar="R", default="1e-5",
                   help="kick of p_s at the start of every point, relative to p_s (default 1e-5)")
    p.add_argument("--png", metavar="FILE.png", default=None, help="also draw the bifurcation diagram into a PNG file")
    g = p.add_argument_group("study options")
    g.add_argument("--model", choices=["original", "contrast"], default="original",
                   help="original (with R2) or contrast (no R2) valve (default: original)")
    g.add_argument("--csv", metavar="FILE", default=None, help="also write the results as CSV (SI units)")
    g.add_argument("--executor", choices=["threads", "processes", "serial"], default="threads",
                   help="where the two branches run (default: threads)")
    g.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run on a Dask cluster, e.g. tcp://10.0.0.5:8786 (needs dask.distributed)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_hysteresis, circuit_ok=True)


# -- commands --------------------------------------------------------------------------------
def _fmt(v, scale=1.0, digits=4):
    v = float(v)
    if not math.isfinite(v):
        return "-" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return f"{v * scale:.{digits}g}"


def _yes_no(flag):
    """A chatter flag (1.0, 0.0 or NaN for a failed run) as table text."""
    flag = float(flag)
    return "-" if math.isnan(flag) else ("yes" if flag == 1.0 else "no")


def _line_axes(*texts):
    """The circuit axes (``line_length``, ``line_diameter``) named by ``NAME=A:B:N`` option values."""
    from ..study import is_circuit_axis
    names = [str(t).split("=", 1)[0].strip() for t in texts if t is not None]
    return tuple(n for n in names if is_circuit_axis(n))


def cmd_sweep(args):
    from ..parameters import parameter_info
    from ..study import CIRCUIT_AXES, is_circuit_axis
    from ..sweep import parameter_sweep
    line_axes = _line_axes(args.param)
    params, flow = resolve(args, line_axes=line_axes)
    name, values = parse_axis("--param", args.param, args.allow_implausible)
    if name == "flow":
        raise CLIError("--param: sweep a parameter; flows are set with --flow-range and --flows")
    flows = _flows(args, params, flow, args.flow is not None)
    with _executor(args) as kw:
        res = parameter_sweep(params, name=name, values=values, flows=flows, model=args.model, nonlinear=args.nonlinear,
                              circuit=args.circuit, results_file=args.results,
                              progress=False if args.quiet else None, **kw)
    if args.csv:
        res.to_csv(args.csv)
    if args.json:
        emit_json(res.to_dict())
        return 0
    info = dict(CIRCUIT_AXES[name]) if is_circuit_axis(name) else parameter_info(name)
    du = info["table_unit"] or info["unit"]
    from ..units import format_quantity
    cols = ["min_damping", "max_real_part", "phase_margin_main", "gain_margin_main", "bandwidth", "flow_bandwidth",
            "immunity", "flow_immunity"]
    headers = [f"{name} [{du}]", "zeta_min", "max Re p [rad/s]", "PM main [deg]", "GM main [dB]",
               "bw p_s/Q [rad/s]", "bw T [rad/s]", "immunity [dB]", "flow immunity [dB]"]
    if args.circuit is not None:                              # the coupled model: stability metrics only
        cols, headers = cols[:2] + ["least_damped_frequency"], headers[:3] + ["least damped |p| [rad/s]"]
    if "ripple" in res.metrics:
        cols += ["reach_time", "settling_time", "ripple"]
        headers += ["reach [ms]", "settle [ms]", "ripple [MPa]"]
    scale = {"reach_time": 1e3, "settling_time": 1e3, "ripple": 1e-6}
    worst = {c: res.worst(c) for c in cols}
    chatter = res.worst("chatter") if "chatter" in res.metrics else None
    if chatter is not None:
        headers += ["chatters"]
    rows = []
    for i, v in enumerate(values):
        shown = format_quantity(v, info["unit"], du, digits=4).split(" ")[0]
        rows.append([shown] + [_fmt(worst[c][i], scale.get(c, 1.0)) for c in cols])
        if chatter is not None:
            rows[-1].append(_yes_no(chatter[i]))
    where = "" if args.circuit is None else f" behind a {describe_circuit(args.circuit, line_axes)}"
    emit_table(rows, headers, title=f"Sweep of {name}, {args.model} valve{where}; worst case over {res.flows.size} "
                                    f"flows, {to_lpm(res.flows.min()):.4g}-{to_lpm(res.flows.max()):.4g} L/min")
    return 0


def cmd_map(args):
    import numpy as np
    from ..stability_map import linear_stability_map
    line_axes = _line_axes(args.x, args.y)
    params, flow = resolve(args, line_axes=line_axes)
    x = parse_axis("--x", args.x, args.allow_implausible)
    y = parse_axis("--y", args.y, args.allow_implausible)
    if x[0] == y[0]:
        raise CLIError(f"--y: the same quantity {y[0]!r} is on both axes")
    check_png(args.png)
    progress = False if args.quiet else None
    nl = None
    with _executor(args) as kw:
        lm = linear_stability_map(params, x=x, y=y, model=args.model, flow=flow, circuit=args.circuit,
                                  results_file=args.results, progress=progress, **kw)
        if args.nonlinear:
            from ..stability_map import nonlinear_stability_map
            nl_file = None if args.results is None else args.results + ".nonlinear"
            nl = nonlinear_stability_map(params, x=x, y=y, model=args.model, flow=flow, circuit=args.circuit,
                                         results_file=nl_file, progress=progress, **kw)
    if args.csv:
        lm.to_csv(args.csv)
        if nl is not None:
            nl.to_csv(args.csv.rsplit(".", 1)[0] + "_nonlinear.csv")
    if args.png:
        from ..plotting.design import save_stability_maps
        save_stability_maps(lm, nl, args.png)
    if args.json:
        d = {"linear": lm.to_dict()}
        if nl is not None:
            d["nonlinear"] = nl.to_dict()
        emit_json(d)
        return 0
    n_open = int(np.count_nonzero(lm.main_open))
    rows = [["grid", f"{len(lm.y_values)} x {len(lm.x_values)} ({lm.y_name} x {lm.x_name})"],
            ["points with the main stage open", f"{n_open}"],
            ["linearly stable", f"{100 * lm.stable_fraction:.1f} %"],
            ["smallest damping ratio", _fmt(np.nanmin(lm.min_damping))],
            ["largest real part [rad/s]", _fmt(np.nanmax(lm.max_real_part))],
            ["stability boundary points", f"{len(lm.boundary())}"]]
    if nl is not None:
        rows.append(["largest ripple [MPa]", _fmt(np.nanmax(nl.ripple), 1e-6)])
        rows.append(["points that chatter", f"{int(np.count_nonzero(nl.chatter))} of {nl.chatter.size}"])
    where = "" if args.circuit is None else f" behind a {describe_circuit(args.circuit, line_axes)}"
    emit_table(rows, ["quantity", "value"], title=f"Stability map, {args.model} valve{where}")
    return 0


def cmd_uncertainty(args):
    from ..uncertainty import uncertainty_study
    params, flow = resolve(args)
    n = _positive_int("--samples", args.samples, 2, 10_000_000)
    seed = _positive_int("--seed", args.seed, 0, 2 ** 63 - 1)
    cands = parse_list("--d-r2", args.d_r2, "d_r2", args.allow_implausible)
    flows = _flows(args, params, flow, True)     # as uncertainty_study: the operating flow unless --flow-range
    dists = None
    if args.line_length_tolerance is not None:
        from ..uncertainty import DEFAULT_DISTRIBUTIONS, Uniform
        if args.circuit is None:
            raise CLIError("--line-length-tolerance: needs a line (--line-length L)")
        try:
            tol = float(args.line_length_tolerance)
        except ValueError:
            tol = math.nan
        if not 0.0 < tol < 1.0:
            raise CLIError(f"--line-length-tolerance: {args.line_length_tolerance!r} must be a fraction between 0 "
                           "and 1, e.g. 0.1 for +/-10 %")
        dists = dict(DEFAULT_DISTRIBUTIONS, line_length=Uniform(1.0 - tol, 1.0 + tol))
    with _executor(args) as kw:
        res = uncertainty_study(params, d_r2=cands, samples=n, seed=seed, flows=flows, nonlinear=args.nonlinear,
                                circuit=args.circuit, distributions=dists, results_file=args.results,
                                progress=False if args.quiet else None, **kw)
    if args.csv:
        res.to_csv(args.csv)
    if args.json:
        emit_json(res.to_dict())
        return 0
    p, lo, hi = res.probability_stable()
    q = res.quantiles("min_damping")
    rows = []
    for i, d in enumerate(res.d_r2):
        row = [f"{to_mm(d):.4g}", f"{p[i]:.3f}", f"{lo[i]:.3f}-{hi[i]:.3f}", _fmt(q[i, 0]), _fmt(q[i, 1]), _fmt(q[i, 2])]
        if "ripple" in res.metrics:
            rq = res.quantiles("ripple")[i]
            tq = res.quantiles("reach_time")[i]
            row += [_fmt(rq[1], 1e-6), _fmt(rq[2], 1e-6), _fmt(tq[1], 1e3), _fmt(tq[2], 1e3)]
        if "chatter" in res.metrics:
            pc, pc_lo, pc_hi = (a[i] for a in res.probability_chatter())
            row += [f"{pc:.3f}", f"{pc_lo:.3f}-{pc_hi:.3f}"]
        rows.append(row)
    headers = ["d_r2 [mm]", "P(stable)", "95 % interval", "zeta_min 5 %", "median", "95 %"]
    if "ripple" in res.metrics:
        headers += ["ripple median [MPa]", "ripple 95 %", "reach median [ms]", "reach 95 %"]
    if "chatter" in res.metrics:
        headers += ["P(chatter)", "95 % interval"]
    fl = f"{to_lpm(res.flows.min()):.4g}" + (f"-{to_lpm(res.flows.max()):.4g}" if res.flows.size > 1 else "")
    where = "" if args.circuit is None else f", behind a {describe_circuit(args.circuit)}"
    emit_table(rows, headers, title=f"Uncertainty: {res.n_samples} Latin-hypercube samples, seed {res.seed}, "
                                    f"flow {fl} L/min{where}")
    print()
    emit_table([[nm, f"{rho:+.3f}"] for nm, rho in res.sensitivity()], ["factor", "Spearman rho with zeta_min"],
               title=f"Sensitivity ranking at d_r2 = {to_mm(res.sensitivity_d_r2()):.4g} mm")
    return 0


def cmd_recommend(args):
    from ..steady_state import default_flow_range
    from ..recommend import recommend
    params, _flow = resolve(args)
    if args.min_damping is None and args.max_ripple is None:
        raise CLIError("recommend: give --min-damping Z and/or --max-ripple R")
    z = None
    if args.min_damping is not None:
        try:
            z = float(args.min_damping)
        except ValueError:
            raise CLIError(f"--min-damping: {args.min_damping!r} is not a number") from None
        if not -1.0 <= z <= 1.0:
            raise CLIError(f"--min-damping: {z:g} must be a damping ratio between -1 and 1")
    r = None
    if args.max_ripple is not None:
        r = to_si("--max-ripple", args.max_ripple, "Pa")
        if not math.isfinite(r) or r <= 0:
            raise CLIError(f"--max-ripple: {args.max_ripple!r} must be a positive pressure, e.g. 0.39MPa")
    fr = parse_flow_range(args, params) if args.flow_range else default_flow_range(params)
    dr = parse_pair("--d-r2-range", args.d_r2_range, "d_r2")
    if dr[1] <= dr[0]:
        raise CLIError(f"--d-r2-range: {args.d_r2_range!r} needs A < B")
    tol = to_si("--tolerance", args.tolerance, "m")
    if not math.isfinite(tol) or tol < 0:
        raise CLIError(f"--tolerance: {args.tolerance!r} must be a diameter >= 0, e.g. 0.01mm")
    sizes = parse_list("--sizes", args.sizes, "d_r2", args.allow_implausible) if args.sizes else None
    lengths = None
    if args.line_lengths is not None:
        if args.circuit is None:
            raise CLIError("--line-lengths: give the line with --line-length (or a [circuit] table)")
        lengths = parse_list("--line-lengths", args.line_lengths, "line_length", args.allow_implausible)
    if args.circuit is not None and r is not None:
        raise CLIError("--max-ripple: the simulator models the isolated valve; with a line give --min-damping only")
    rec = recommend(params, min_damping=z, max_ripple=r, flow_range=fr,
                    n_flows=_positive_int("--flows", args.flows, 1, 10_000), d_r2_range=dr,
                    n_grid=_positive_int("--grid", args.grid, 3, 100_000), tolerance=tol, sizes=sizes,
                    circuit=args.circuit, line_lengths=lengths)
    if args.csv:
        rec.to_csv(args.csv)
    code = 0 if rec.manufacturable else 1
    if code:
        # the toolkit's convention for a non-zero exit: one line on stderr
        print("reliefvalve recommend: no available size meets the requirement over its whole tolerance band",
              file=sys.stderr)
    if args.json:
        emit_json(rec.to_dict())
        return code
    ch = rec.choice
    print(ch.summary())
    if args.circuit is not None:
        ls = (f"line lengths {', '.join(f'{v:.4g}' for v in lengths)} m" if lengths is not None
              else f"line length {args.circuit.line_length:.4g} m")
        print(f"the valve (V_A = {params.V_A * 1e3:.4g} L) behind a {describe_circuit(args.circuit, ('line_length',))}; "
              f"worst case also over {ls}")
    req = ", ".join(f"smallest damping ratio >= {v:.4g}" if k == "min_damping" else f"ripple <= {to_mpa(v):.4g} MPa"
                    for k, v in rec.requirement.items())
    rows = [["requirement", f"{req} at {rec.flows.size} flows over {to_lpm(rec.flow_range[0]):.4g}-"
                            f"{to_lpm(rec.flow_range[1]):.4g} L/min"],
            ["available sizes", f"{ch.sizes.size} sizes, {to_mm(ch.sizes[0]):.2f}-{to_mm(ch.sizes[-1]):.2f} mm, "
                                f"each +/- {to_mm(ch.tolerance):.3g} mm ({ch.band_points} points per band)"]]
    if ch.feasible:
        lo, hi = ch.band
        rows.append(["size to drill", f"{to_mm(ch.d_r2):.2f} mm (band {to_mm(lo):.3f}-{to_mm(hi):.3f} mm)"])
        if "min_damping" in ch.worst:
            rows.append(["worst damping over the band", f"{ch.worst['min_damping']:.5f} "
                                                        f"(margin {ch.margin['min_damping']:+.5f})"])
        if "ripple" in ch.worst:
            rows.append(["worst ripple over the band", f"{_ripple_mpa(ch.worst['ripple'])} "
                                                       f"(margin {to_mpa(ch.margin['max_ripple']):+.3g} MPa)"])
        rows.append(["worst point of the band", f"d_r2 = {to_mm(ch.worst_d_r2):.3f} mm at "
                                                f"{to_lpm(ch.worst_flow):.4g} L/min"])
        if ch.next_size is not None:
            what = ", ".join(f"worst damping {v:.5f}" if k == "min_damping" else f"worst ripple {_ripple_mpa(v)}"
                             for k, v in ch.next_worst.items())
            rows.append(["next larger size (fails)", f"{to_mm(ch.next_size):.2f} mm: {what} at "
                                                     f"d_r2 = {to_mm(ch.next_worst_d_r2):.3f} mm"])
        else:
            rows.append(["next larger size", "none: this is the largest available size"])
    elif ch.best:
        rows.append(["best worst-case over the sizes",
                     ", ".join(f"damping {v:.4f}" if k == "min_damping" else f"ripple {_ripple_mpa(v)}"
                               for k, v in ch.best.items() if k != "d_r2")
                     + f" at the size {to_mm(ch.best['d_r2']):.2f} mm"])
    if rec.feasible:
        rows.append(["exact boundary (largest d_r2 that meets it)", f"{to_mm(rec.d_r2):.3f} mm"
                     + (" (the top of the searched range)" if rec.limited_by == "search range" else "")])
        if rec.d_r2_above is not None:
            rows.append(["fails from", f"{to_mm(rec.d_r2_above):.3f} mm"])
        rows.append(["feasible intervals", ", ".join(f"{to_mm(a):.3f}-{to_mm(b):.3f} mm"
                                                     for a, b in rec.feasible_intervals)])
        rows.append(["boundary re-checked per design", "yes" if rec.verified else "NO"])
    elif rec.best:
        rows.append(["best worst-case over the range",
                     ", ".join(f"damping {v:.4f}" if k == "min_damping" else f"ripple {_ripple_mpa(v)}"
                               for k, v in rec.best.items() if k != "d_r2")
                     + f" at d_r2 = {to_mm(rec.best['d_r2']):.3f} mm"])
    emit_table(rows, ["quantity", "value"])
    return code


def _ripple_mpa(v):
    """A ripple [Pa] in MPa; below 1 kPa (decayed transients, numerical noise) as '< 0.001 MPa'."""
    return "< 0.001 MPa" if v < 1e3 else f"{to_mpa(v):.3g} MPa"


def _fraction(option, text):
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise CLIError(f"{option}: {text!r} is not a number (a fraction of p_s, e.g. 1e-4)") from None
    if not (math.isfinite(v) and 0 <= v < 1):
        raise CLIError(f"{option}: {text!r} must be a fraction in [0, 1)")
    return v


def _duration(option, text):
    v = to_si(option, text, "s")
    if not (math.isfinite(v) and 0 < v <= 100):
        raise CLIError(f"{option}: {text!r} must be a positive time up to 100 s (e.g. '0.2 s')")
    return v


def cmd_hysteresis(args):
    line_axes = _line_axes(args.param)
    params, flow = resolve(args, line_axes=line_axes)
    name, values = ("flow", None) if args.param is None else parse_axis("--param", args.param, args.allow_implausible)
    dwell = _duration("--dwell", args.dwell)
    max_dwell = None if args.max_dwell is None else _duration("--max-dwell", args.max_dwell)
    threshold = _fraction("--threshold", args.threshold)
    disturbance = _fraction("--disturbance", args.disturbance)
    check_png(args.png)
    from ..hysteresis import hysteresis_sweep
    with _executor(args) as kw:
        res = hysteresis_sweep(params, parameter=name, values=values, model=args.model, circuit=args.circuit,
                               flow=flow, dwell=dwell, max_dwell=max_dwell, threshold=threshold,
                               disturbance=disturbance, progress=False if args.quiet else None, **kw)
    if args.csv:
        res.to_csv(args.csv)
    if args.png:
        from ..plotting.design import save_hysteresis
        save_hysteresis(res, args.png)
    if args.json:
        emit_json(res.to_dict())
        return 0
    if name == "flow":
        head, shown = "flow [L/min]", [f"{to_lpm(v):.4g}" for v in res.values]
    else:
        from ..units import format_quantity
        from ..study import CIRCUIT_AXES, is_circuit_axis
        from ..parameters import parameter_info
        info = dict(CIRCUIT_AXES[name]) if is_circuit_axis(name) else parameter_info(name)
        du = info["table_unit"] or info["unit"]
        head, shown = f"{name} [{du}]", [format_quantity(v, info["unit"], du, digits=5).split(" ")[0]
                                         for v in res.values]
    rows = [[s, _fmt(a), "yes" if ou else "no", _fmt(b), "yes" if od else "no", _fmt(z)]
            for s, a, ou, b, od, z in zip(shown, to_mpa(res.amplitude_up), res.oscillating_up,
                                          to_mpa(res.amplitude_down), res.oscillating_down, res.min_damping)]
    where = "" if args.circuit is None else f" behind a {describe_circuit(args.circuit, line_axes)}"
    emit_table(rows, [head, "p-p forward [MPa]", "osc.", "p-p backward [MPa]", "osc.", "zeta_min"],
               title=f"Hysteresis sweep of {name}, {args.model} valve{where}; forward in the order shown, "
                     f"backward reversed")
    print(res.summary())
    return 0
