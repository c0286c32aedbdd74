"""Simulation subcommands: ``reliefvalve simulate step|ramp`` (nonlinear Eqs. 8-18).

``simulate step`` steps the flow from ``--flow-initial`` (default 0, i.e. from rest) to
``--flow`` at ``--t-step`` (Figs. 17-21); ``simulate ramp`` ramps it over ``--t-ramp``
(Fig. 15).  Times may carry units (``50ms``); a bare number is seconds.  Output: a
metrics table (one display unit per quantity: ms, MPa, %, Hz), or with ``--json`` the
metrics, solver statistics and traces (SI); ``--csv FILE`` also writes the traces and
``--png FILE`` draws the response (``SimulationResult.plot``).  The first run after
installation compiles the simulator: a one-line warning on stderr says so first.

With a line (``--line-length`` ...) the valve is fed through it: ``--flow`` is the pump's
flow, ``V_A`` the valve's own inlet chamber; the table adds the final pump pressure
``p_pump`` beside ``final_p_s``, the CSV and JSON traces carry ``p_pump`` and the plot draws
both pressures.  A line needs ``--method rodas4``.
"""
from __future__ import annotations

import math

from .common import resolve, emit_json, emit_table, CLIError, parse_flow, check_png
from ..units import to_si, to_lpm, to_mpa, to_ms


def _time(text, name):
    v = to_si(name, text, "s")
    if not math.isfinite(v) or v < 0:
        raise CLIError(f"{name}: value {text!r} must be a non-negative time (e.g. '50 ms')")
    return v


def _positive(text, name):
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise CLIError(f"{name}: value {text!r} is not a number") from None
    if not math.isfinite(v) or v <= 0:
        raise CLIError(f"{name}: value {text!r} must be a positive number")
    return v


def register(sub, common):
    p = sub.add_parser("simulate", help="nonlinear time-domain simulation (Eqs. 8-18): step or ramp",
                       description="Simulate the nonlinear model of Eqs. (8)-(18) with seat contact.")
    ssub = p.add_subparsers(dest="scenario", metavar="SCENARIO")
    ssub.required = True
    solver = _solver_parser()
    s = ssub.add_parser("step", parents=[common, solver],
                        help="flow step --flow-initial -> --flow at --t-step (Figs. 17-21)",
                        description="Flow step from --flow-initial (default 0: start at rest, poppets seated) to "
                                    "--flow at --t-step; metrics: reach_time (98 % of the final p_s), "
                                    "settling_time (+-2 %), overshoot, final_p_s, ripple (peak-to-peak of p_s over "
                                    "the last 20 ms), oscillation_frequency, dominant_frequency (FFT peak), the seat and "
                                    "stop impacts of both poppets and chatter (3 or more seat impacts of a poppet "
                                    "in the last 20 ms while p_s oscillates).")
    s.add_argument("--t-step", metavar="T", default="50 ms", help="time of the step (default 50 ms)")
    s.add_argument("--t-end", metavar="T", default="150 ms", help="end of the run (default 150 ms)")
    s.set_defaults(func=cmd_step, circuit_ok=True)
    r = ssub.add_parser("ramp", parents=[common, solver],
                        help="flow ramp --flow-initial -> --flow over --t-ramp (Fig. 15)",
                        description="Flow ramp from --flow-initial (default 0) to --flow over --t-ramp, held for "
                                    "--t-hold; the ripple of the last 20 ms is the fluctuation amplitude at the "
                                    "final flow.")
    r.add_argument("--t-ramp", metavar="T", default="1 s", help="duration of the ramp (default 1 s)")
    r.add_argument("--t-hold", metavar="T", default="50 ms", help="hold at the final flow (default 50 ms)")
    r.set_defaults(func=cmd_ramp, circuit_ok=True)


def _solver_parser():
    import argparse
    from ..solver_defaults import METHODS, DEFAULT_RTOL, DEFAULT_ATOL   # not the simulator: --help stays light
    sp = argparse.ArgumentParser(add_help=False)
    g = sp.add_argument_group("simulation options")
    g.add_argument("--model", choices=["original", "contrast"], default="original",
                   help="original (with R2) or contrast (no R2) valve (default: original)")
    g.add_argument("--flow-initial", metavar="Q", default=None,
                   help="flow before the step / at the start of the ramp (default 0: from rest); "
                        "a positive flow starts from its equilibrium")
    g.add_argument("--method", choices=list(METHODS), default="rodas4",
                   help="integrator: rodas4 (compiled, default), LSODA/Radau/BDF (scipy), fixed-rk (the paper's "
                        "fixed-step Runge-Kutta)")
    g.add_argument("--rtol", metavar="R", default=str(DEFAULT_RTOL), help=f"relative tolerance (default {DEFAULT_RTOL:g})")
    g.add_argument("--atol", metavar="A", default=str(DEFAULT_ATOL),
                   help=f"absolute tolerance relative to 10 MPa / 1 mm / 1 m/s (default {DEFAULT_ATOL:g})")
    g.add_argument("--dt", metavar="T", default="1 us", help="step of --method fixed-rk (default 1 us, the paper's)")
    g.add_argument("--dt-out", metavar="T", default="10 us", help="output sampling interval (default 10 us)")
    g.add_argument("--csv", metavar="FILE", default=None, help="also write the traces as CSV (SI units)")
    g.add_argument("--png", metavar="FILE.png", default=None,
                   help="also draw the response (p_s, pilot and main openings against time) as a PNG")
    return sp


def _solver_kwargs(args):
    rtol = _positive(args.rtol, "--rtol")
    if rtol >= 1.0:
        raise CLIError(f"--rtol: value {args.rtol!r} is a relative error of 100 % or more (e.g. 1e-6)")
    return dict(method=args.method, rtol=rtol, atol=_positive(args.atol, "--atol"),
                dt=_time(args.dt, "--dt") or _bad_zero("--dt"), dt_out=_time(args.dt_out, "--dt-out") or _bad_zero("--dt-out"))


def _bad_zero(name):
    raise CLIError(f"{name}: must be a positive time")


def _flow_initial(args):
    if args.flow_initial is None:
        return 0.0
    q = to_si("--flow-initial", args.flow_initial, "m**3/s")
    if q == 0:
        return 0.0
    return parse_flow(args.flow_initial, "--flow-initial")


def _circuit_kwargs(args):
    """``circuit=`` for the simulator (empty without a line); a line needs the compiled solver."""
    if args.circuit is None:
        return {}
    if args.method != "rodas4":
        raise CLIError(f"--method: {args.method} simulates the isolated valve; a line needs --method rodas4")
    return {"circuit": args.circuit}


def _where(args):
    return "" if args.circuit is None else f" behind a {args.circuit.describe()}"


def cmd_step(args):
    from ..simulation import simulate_step
    check_png(args.png)
    params, flow = resolve(args)
    res = simulate_step(params, model=args.model, flow=flow, t_step=_time(args.t_step, "--t-step"),
                        t_end=_time(args.t_end, "--t-end"), flow_initial=_flow_initial(args), **_solver_kwargs(args),
                        **_circuit_kwargs(args))
    return _emit(args, res, f"Step {to_lpm(_flow_initial(args)):.4g} -> {to_lpm(flow):.4g} L/min at "
                            f"{to_ms(res.t_step):.4g} ms, {args.model} valve{_where(args)}")


def cmd_ramp(args):
    from ..simulation import simulate_ramp
    from ..simulation.scenarios import check_hold
    check_png(args.png)
    params, flow = resolve(args)
    t_hold = _time(args.t_hold, "--t-hold")
    check_hold(t_hold, "--t-hold")
    res = simulate_ramp(params, model=args.model, flow=flow, t_ramp=_time(args.t_ramp, "--t-ramp") or _bad_zero("--t-ramp"),
                        t_hold=t_hold, flow_initial=_flow_initial(args),
                        **_solver_kwargs(args), **_circuit_kwargs(args))
    return _emit(args, res, f"Ramp {to_lpm(_flow_initial(args)):.4g} -> {to_lpm(flow):.4g} L/min over "
                            f"{to_ms(res.profile.times[2] - res.profile.times[1]):.4g} ms, {args.model} valve"
                            f"{_where(args)}")


_DISPLAY = {"Pa": (to_mpa, "MPa"), "s": (to_ms, "ms"), "-": (lambda v: 100.0 * v, "%"),
            "rad/s": (lambda v: v / (2 * math.pi), "Hz"), "count": (lambda v: v, "")}
"""Display of a metric by its SI unit (the units come from the library's METRIC_UNITS): times in ms,
pressures in MPa, the overshoot in %, the frequencies in Hz, the impact counts as numbers (the
chatter flag is shown as yes/no)."""

_MISSING = {"reach_time": "not reached", "settling_time": "not settled", "oscillation_frequency": "no oscillation",
            "dominant_frequency": "no oscillation", "overshoot": "none"}
"""What a NaN metric means, in words (the definitions in reliefvalve_lti.simulation.metrics)."""


def _emit(args, res, title):
    from ..simulation import METRIC_UNITS
    if args.csv:
        res.to_csv(args.csv)
    if args.png:
        _draw(res, args.png)
    if args.json:
        emit_json(res.to_dict())
        return 0
    rows = []
    for k, v in res.metrics.items():
        si = METRIC_UNITS.get(k, "")
        conv, u = _DISPLAY.get(si, (lambda x: x, si))
        if si == "flag" and math.isfinite(v):
            rows.append([k, "yes" if v else "no", ""])
            continue
        rows.append([k, f"{conv(v):.4g}", u] if math.isfinite(v) else [k, _MISSING.get(k, "not defined"), ""])
        if k == "final_p_s" and res.circuit is not None:          # the pump's side of the line, same window
            rows.append(["final_p_pump", f"{to_mpa(_final_pump(res)):.4g}", "MPa"])
    emit_table(rows, ["metric", "value", "unit"], title=title)
    s = res.solver
    tol = f"dt = {to_ms(s['dt']):g} ms" if "dt" in s else f"rtol = {s['rtol']:g}, atol = {s['atol']:g}"
    print(f"solver: {s['method']} ({tol}), {s['n_steps']} steps, {s['n_events']} seat events, "
          f"{to_ms(s['wall_time']):.1f} ms")
    if args.png:
        print(f"wrote {args.png}")
    return 0


def _final_pump(res):
    """Mean pump pressure over the metrics window (the last 20 ms, as ``final_p_s``) [Pa]."""
    from ..simulation import WINDOW
    tail = res.t >= res.t[-1] - WINDOW
    return float(res.p_pump[tail].mean())


def _draw(res, path):
    """Draw ``res`` (its ``.plot()``) into ``path`` as a PNG, atomically."""
    from ..plotting import write_image
    lines = res.plot()
    write_image(next(iter(lines.values())).figure, path)
