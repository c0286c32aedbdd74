"""Benchmark: the nonlinear step simulation of the valve fed through an inlet line, toolkit vs plain solve_ivp.

One 0.15 s step (0 -> rated flow, 90 L/min, at 50 ms; original valve, Table 3) with a rigid
7.5 m line of 16 mm bore between the pump and the valve (dissipative line model, its modal
model of the order that meets the default accuracy target, linearised at the final flow).
Timed in the same run:

* toolkit: ``simulate_step(p, circuit=c)`` (compiled RODAS4 with the line's modal states, default
  tolerances), median of warm runs;
* baseline: ``scipy.integrate.solve_ivp(method="LSODA")`` on the plain-Python reference
  right-hand side of the same model (``nonlinear_model.PlainCircuitRHS``: the valve in plain
  floats, the same modal line as NumPy matrix-vector products; same order, same rtol and the
  same absolute tolerances per state), the seat contacts as terminal events as in the
  simulator's scipy route;
* for comparison, the isolated valve (``simulate_step(p)``, the paper's lumped 1.5 L).

Accuracy of each: the largest |p_s - p_s,ref| over the run [Pa] (and relative to the final
p_s) against a tight reference (compiled RODAS4 at rtol = atol = 1e-11, itself compared with
scipy Radau on the reference right-hand side at 1e-9).  Targets: toolkit < 20 ms, ratio >= 20x.

    python bench/bench_line_sim.py [--repeats 7]
"""
import argparse
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from reliefvalve_lti import ValveParameters, simulate_step
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.line import modal_line
from reliefvalve_lti.nonlinear_model import PlainCircuitRHS
from reliefvalve_lti.simulation import DEFAULT_ATOL, DEFAULT_RTOL, STATE_SCALE, warm_up
from reliefvalve_lti.simulation.profile import FlowProfile, output_times
from reliefvalve_lti.units import to_lpm

LENGTH, BORE = 7.5, 16e-3
TARGET_MS, TARGET_RATIO = 20.0, 20.0


def median_time(fun, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fun()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def line_scales(p, c, q):
    """Absolute-tolerance scales of the line's modal states, the simulator's own
    (``simulation.inlet_line.line_pack``: ``10 MPa / |lambda_k|`` for both states of mode k)."""
    from reliefvalve_lti.simulation.inlet_line import line_pack
    pack = line_pack(p, circuit=c, flow=q)
    return pack.scale[0, :int(pack.nl[0])]


def scipy_step(p, ml, profile, t_out, rtol, atol_v, method="LSODA"):
    """Hybrid integration of ``PlainCircuitRHS`` with ``solve_ivp``, seat contacts as terminal events
    (as ``simulation.solvers.run_scipy`` does for the isolated valve).  Returns p_s at ``t_out``, stats."""
    f = PlainCircuitRHS(p, ml)
    nl = ml.uniform().nstates
    z = np.zeros(7 + nl)
    f.seat_y = f.seat_x = True
    iy, ix = f.iy, f.ix
    out = np.zeros(len(t_out))
    ko = 0
    n_steps = n_events = 0

    def ev_y(t, z):
        return z[iy] + 1e-15

    def ev_fy(t, z):
        return f.force_y(z) - 1e-12

    def ev_x(t, z):
        return z[ix] + 1e-15

    def ev_fx(t, z):
        return f.force_x(z) - 1e-12

    for e, d in ((ev_y, -1), (ev_fy, 1), (ev_x, -1), (ev_fx, 1)):
        e.terminal, e.direction = True, d
    tk, qk = profile.times, profile.flows
    if t_out[0] <= tk[0]:
        out[0] = z[0]
        ko = 1
    for seg in range(len(tk) - 1):
        ta, tb = float(tk[seg]), float(tk[seg + 1])
        if tb <= ta:
            continue
        f.q0, f.t0, f.dq = float(qk[seg]), ta, (float(qk[seg + 1]) - float(qk[seg])) / (tb - ta)
        t = ta
        while t < tb:
            events = [ev_fy if f.seat_y else ev_y, ev_fx if f.seat_x else ev_x]
            sol = solve_ivp(f, (t, tb), z, method=method, rtol=rtol, atol=atol_v, events=events, dense_output=True)
            if sol.status == -1:
                raise RuntimeError(f"solve_ivp failed at t = {sol.t[-1]:g} s: {sol.message}")
            n_steps += len(sol.t) - 1
            t = float(sol.t[-1])
            k1 = int(np.searchsorted(t_out, t, side="right"))
            if k1 > ko:
                out[ko:k1] = sol.sol(t_out[ko:k1])[0]
                ko = k1
            z = sol.y[:, -1].copy()
            if sol.status == 1:
                n_events += 1
                if len(sol.t_events[0]):
                    if f.seat_y:
                        f.seat_y = False
                    else:
                        z[iy] = z[iy + 1] = 0.0
                        f.seat_y = f.force_y(z) <= 0.0
                if len(sol.t_events[1]):
                    if f.seat_x:
                        f.seat_x = False
                    else:
                        z[ix] = z[ix + 1] = 0.0
                        f.seat_x = f.force_x(z) <= 0.0
    return out, {"n_steps": n_steps, "n_fev": f.nfev, "n_events": n_events}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    p = ValveParameters()
    q = p.rated_flow
    c = Circuit(line_length=LENGTH, line_diameter=BORE)
    ml = modal_line(p, circuit=c, flow=q)
    print(f"case: step 0 -> {to_lpm(q):.0f} L/min at 50 ms, 0.15 s, original valve, Table 3, {c.describe()}; "
          f"modal line of {ml.order} modes ({2 * ml.order} states, error {float(ml.error):.3f} of A/(rho c) "
          f"up to {ml.band:g} rad/s)")
    warm_up()
    ref = simulate_step(p, circuit=c, rtol=1e-11, atol=1e-11)
    t_out = ref.t
    profile = FlowProfile.step(q)
    assert np.allclose(output_times(profile, 1e-5), t_out)
    sc = np.concatenate([[STATE_SCALE["p"]] * 3 + [STATE_SCALE["y"], STATE_SCALE["v"]] * 2, line_scales(p, c, q)])
    radau, _ = scipy_step(p, ml, profile, t_out, 1e-9, 1e-9 * sc, method="Radau")
    final = abs(ref.metrics["final_p_s"])
    print(f"reference: RODAS4 rtol=atol=1e-11 ({ref.solver['n_steps']} steps); scipy Radau at 1e-9 on the "
          f"reference right-hand side agrees to {np.max(np.abs(radau - ref.p_s)):.3g} Pa "
          f"({np.max(np.abs(radau - ref.p_s)) / final:.1e} of the final p_s)")

    t_tk, r_tk = median_time(lambda: simulate_step(p, circuit=c), args.repeats)
    e_tk = float(np.max(np.abs(r_tk.p_s - ref.p_s)))
    print(f"toolkit  RODAS4 with the line (rtol=atol={DEFAULT_RTOL:g}): median {t_tk * 1e3:8.2f} ms, "
          f"max |p_s error| {e_tk:.3g} Pa ({e_tk / final:.1e}), {r_tk.solver['n_steps']} steps")
    rt, at = DEFAULT_RTOL, DEFAULT_ATOL
    t_ls, (p_ls, st) = median_time(lambda: scipy_step(p, ml, profile, t_out, rt, at * sc), max(3, args.repeats // 2))
    e_ls = float(np.max(np.abs(p_ls - ref.p_s)))
    print(f"baseline solve_ivp LSODA on the plain-Python reference RHS (rtol={rt:g}, same atol per state): "
          f"median {t_ls * 1e3:8.1f} ms, max |p_s error| {e_ls:.3g} Pa ({e_ls / final:.1e}), "
          f"{st['n_steps']} steps, {st['n_fev']} RHS calls")
    ratio = t_ls / t_tk
    print(f"  ratio LSODA / toolkit = {ratio:.1f}x")
    t_iso, r_iso = median_time(lambda: simulate_step(p), args.repeats)
    print(f"isolated valve (lumped V_A, no line), toolkit: median {t_iso * 1e3:.2f} ms, {r_iso.solver['n_steps']} "
          f"steps; the line costs {t_tk / t_iso:.1f}x")
    print(f"targets: toolkit < {TARGET_MS:g} ms: {'met' if t_tk * 1e3 < TARGET_MS else 'NOT met'}; "
          f"ratio >= {TARGET_RATIO:g}x: {'met' if ratio >= TARGET_RATIO else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
