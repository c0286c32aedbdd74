"""Benchmark: the nonlinear step simulation of the valve fed through an inlet line, toolkit vs plain solve_ivp.

One 0.15 s step (0 -> rated flow, 90 L/min, at 50 ms; original valve, Table 3) with a rigid
7.5 m line of 16 mm bore between the pump and the valve (dissipative line model, its modal
model of the order that meets the default accuracy target, linearised at the final flow).
Timed in the same run:

* toolkit: ``simulate_step(p, circuit=c)`` (compiled RODAS4 with the line's modal states, default
  tolerances), median of warm runs;
* baseline: ``scipy.integrate.solve_ivp(method="LSODA")`` on the plain-Python reference
  right-hand side of the same model: ``simulate_step(p, circuit=c, method="LSODA")``
  (``simulation.solvers.PlainCircuitRHS``: the valve in plain floats, the same modal line as
  NumPy matrix-vector products; the same modal order, rtol and absolute tolerance per state,
  the seat contacts as terminal events; tested equal to the NumPy reference
  ``nonlinear_model.rhs_circuit`` and to the compiled kernel in tests/test_line_dynamics.py);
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

from reliefvalve_lti import ValveParameters, simulate_step
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.line import modal_line
from reliefvalve_lti.simulation import DEFAULT_RTOL, warm_up
from reliefvalve_lti.units import to_lpm

LENGTH, BORE = 7.5, 16e-3
TARGET_MS, TARGET_RATIO = 20.0, 20.0


CPU = {}


def median_time(fun, repeats, key=None):
    """Median wall time of ``repeats`` runs [s] and the last result; the median CPU time in ``CPU[key]``."""
    times, cpus, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fun()
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    CPU[key] = statistics.median(cpus)
    return statistics.median(times), out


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
    radau = simulate_step(p, circuit=c, method="Radau", rtol=1e-9, atol=1e-9)
    final = abs(ref.metrics["final_p_s"])
    d_radau = float(np.max(np.abs(radau.p_s - ref.p_s)))
    print(f"reference: RODAS4 rtol=atol=1e-11 ({ref.solver['n_steps']} steps); scipy Radau at 1e-9 on the "
          f"plain-Python reference right-hand side agrees to {d_radau:.3g} Pa ({d_radau / final:.1e} of the final p_s)")

    t_tk, r_tk = median_time(lambda: simulate_step(p, circuit=c), args.repeats, "tk")
    e_tk = float(np.max(np.abs(r_tk.p_s - ref.p_s)))
    print(f"toolkit  RODAS4 with the line (rtol=atol={DEFAULT_RTOL:g}): median {t_tk * 1e3:8.2f} ms "
          f"({CPU['tk'] * 1e3:.2f} CPU ms), "
          f"max |p_s error| {e_tk:.3g} Pa ({e_tk / final:.1e}), {r_tk.solver['n_steps']} steps")
    t_ls, r_ls = median_time(lambda: simulate_step(p, circuit=c, method="LSODA"), max(3, args.repeats // 2), "ls")
    e_ls = float(np.max(np.abs(r_ls.p_s - ref.p_s)))
    assert r_ls.solver["line_order"] == r_tk.solver["line_order"] == ml.order
    print(f"baseline solve_ivp LSODA on the plain-Python reference RHS (same order, tolerances): "
          f"median {t_ls * 1e3:8.1f} ms ({CPU['ls'] * 1e3:.1f} CPU ms), "
          f"max |p_s error| {e_ls:.3g} Pa ({e_ls / final:.1e}), "
          f"{r_ls.solver['n_steps']} steps, {r_ls.solver['n_fev']} RHS calls")
    ratio = t_ls / t_tk
    print(f"  ratio LSODA / toolkit = {ratio:.1f}x (CPU times: {CPU['ls'] / CPU['tk']:.1f}x)")
    t_iso, r_iso = median_time(lambda: simulate_step(p), args.repeats, "iso")
    print(f"isolated valve (lumped V_A, no line), toolkit: median {t_iso * 1e3:.2f} ms "
          f"({CPU['iso'] * 1e3:.2f} CPU ms), {r_iso.solver['n_steps']} steps; the line costs {t_tk / t_iso:.1f}x")
    print(f"targets: toolkit < {TARGET_MS:g} ms: {'met' if t_tk * 1e3 < TARGET_MS else 'NOT met'}; "
          f"ratio >= {TARGET_RATIO:g}x: {'met' if ratio >= TARGET_RATIO else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
