"""Benchmark: the nonlinear step simulation of the valve fed through an inlet line, toolkit vs plain solve_ivp.

One 0.15 s step (0 -> rated flow, 90 L/min, at 50 ms; original valve, Table 3) with a rigid
7.5 m line of 16 mm bore between the pump and the valve (dissipative line model, its modal
model of the order that meets the default accuracy target, linearised at the final flow).

Accuracy target of the simulation: the largest |p_s - p_s,ref| over the run within 1e-3 of the
final p_s (the isolated valve's target, bench/bench_simulation.py), and the same for the pump-end
pressure p_pump, against a tight reference (compiled RODAS4 at rtol = atol = 1e-11, itself
compared with scipy Radau on the plain-Python reference right-hand side at 1e-9).  The toolkit
meets it at its default tolerances (rtol = atol = 1e-6, the line's modal states scaled by their
effect on the port pressures, ``simulation.inlet_line.port_scales``); the table of errors and
times over rtol = atol in 1e-6 ... 1e-3 shows why no looser default is used.  Timed in the same run:

* toolkit: ``simulate_step(p, circuit=c)`` (compiled RODAS4 with the line's modal states, default
  tolerances), median of warm runs, wall and CPU time; the kernel's own time (``solver["wall_time"]``)
  apart from building the modal line model;
* baseline: ``scipy.integrate.solve_ivp(method="LSODA")`` on the plain-Python reference
  right-hand side of the same model at the same tolerances: ``simulate_step(p, circuit=c,
  method="LSODA")`` (``simulation.solvers.PlainCircuitRHS``: the valve in plain floats, the same
  modal line as NumPy matrix-vector products; the same modal order, rtol and absolute tolerance per
  state, the seat contacts as terminal events; tested equal to the NumPy reference
  ``nonlinear_model.rhs_circuit`` and to the compiled kernel in tests/test_line_dynamics.py);
* for comparison, the isolated valve (``simulate_step(p)``, the paper's lumped 1.5 L).

Targets: toolkit < 20 ms at the accuracy target, ratio >= 20x.  The machine is shared (2 cores):
the load average is printed, and the CPU times are the better measure under load.

    python bench/bench_line_sim.py [--repeats 7] [--no-sweep]
"""
import argparse
import os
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
ACCURACY = 1e-3
SWEEP = (1e-6, 1e-5, 1e-4, 1e-3)


CPU = {}
KERNEL = {}


def median_time(fun, repeats, key=None):
    """Median wall time of ``repeats`` runs [s] and the last result; the median CPU time in ``CPU[key]``, the
    median time in the compiled kernel (``solver["wall_time"]``) in ``KERNEL[key]``."""
    times, cpus, kernel, out = [], [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fun()
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        kernel.append(out.solver["wall_time"])
    CPU[key] = statistics.median(cpus)
    KERNEL[key] = statistics.median(kernel)
    return statistics.median(times), out


def errors(r, ref):
    """Largest |p_s - ref| and |p_pump - ref| relative to the reference's final values [-]."""
    return (float(np.max(np.abs(r.p_s - ref.p_s)) / abs(ref.p_s[-1])),
            float(np.max(np.abs(r.p_pump - ref.p_pump)) / abs(ref.p_pump[-1])))


def load():
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-sweep", action="store_true", help="skip the table of errors over the tolerances")
    args = ap.parse_args(argv)
    p = ValveParameters()
    q = p.rated_flow
    c = Circuit(line_length=LENGTH, line_diameter=BORE)
    ml = modal_line(p, circuit=c, flow=q)
    print(f"case: step 0 -> {to_lpm(q):.0f} L/min at 50 ms, 0.15 s, original valve, Table 3, {c.describe()}; "
          f"modal line of {ml.order} modes ({2 * ml.order} states, error {float(ml.error):.3f} of A/(rho c) "
          f"up to {ml.band:g} rad/s)")
    print(f"machine: {os.cpu_count()} cores, {load()}")
    warm_up()
    ref = simulate_step(p, circuit=c, rtol=1e-11, atol=1e-11)
    radau = simulate_step(p, circuit=c, method="Radau", rtol=1e-9, atol=1e-9)
    e_ra = errors(radau, ref)
    print(f"reference: RODAS4 rtol=atol=1e-11 ({ref.solver['n_steps']} steps); scipy Radau at 1e-9 on the "
          f"plain-Python reference right-hand side agrees to {e_ra[0]:.1e} (p_s), {e_ra[1]:.1e} (p_pump) "
          f"of the final values")
    print(f"accuracy target: max |p_s error| and max |p_pump error| <= {ACCURACY:g} of the final p_s, p_pump")
    if not args.no_sweep:
        print("toolkit over the tolerances (rtol = atol):")
        for tol in SWEEP:
            t, r = median_time(lambda: simulate_step(p, circuit=c, rtol=tol, atol=tol), max(3, args.repeats // 2),
                               "sw")
            e = errors(r, ref)
            ok = "meets" if max(e) <= ACCURACY else "misses"
            print(f"  {tol:7.0e}: {r.solver['n_steps']:5d} steps, median {t * 1e3:7.2f} ms "
                  f"({CPU['sw'] * 1e3:6.2f} CPU ms, kernel {KERNEL['sw'] * 1e3:6.2f} ms), "
                  f"p_s error {e[0]:.1e}, p_pump error {e[1]:.1e}: {ok} the target")

    t_tk, r_tk = median_time(lambda: simulate_step(p, circuit=c), args.repeats, "tk")
    e_tk = errors(r_tk, ref)
    acc_ok = max(e_tk) <= ACCURACY
    k_tk = KERNEL["tk"]
    print(f"toolkit  RODAS4 with the line (default rtol=atol={DEFAULT_RTOL:g}): median {t_tk * 1e3:8.2f} ms "
          f"({CPU['tk'] * 1e3:.2f} CPU ms; kernel {k_tk * 1e3:.2f} ms, {k_tk / r_tk.solver['n_steps'] * 1e6:.2f} "
          f"us/step), {r_tk.solver['n_steps']} steps; p_s error {e_tk[0]:.1e}, p_pump error {e_tk[1]:.1e} "
          f"({'within' if acc_ok else 'NOT within'} the {ACCURACY:g} target)")
    t_ls, r_ls = median_time(lambda: simulate_step(p, circuit=c, method="LSODA"), max(3, args.repeats // 2), "ls")
    e_ls = errors(r_ls, ref)
    assert r_ls.solver["line_order"] == r_tk.solver["line_order"] == ml.order
    print(f"baseline solve_ivp LSODA on the plain-Python reference RHS (same order, rtol=atol={DEFAULT_RTOL:g}, "
          f"same state scales): median {t_ls * 1e3:8.1f} ms ({CPU['ls'] * 1e3:.1f} CPU ms), "
          f"p_s error {e_ls[0]:.1e}, p_pump error {e_ls[1]:.1e}, "
          f"{r_ls.solver['n_steps']} steps, {r_ls.solver['n_fev']} RHS calls")
    ratio = t_ls / t_tk
    print(f"  ratio LSODA / toolkit at the same tolerances = {ratio:.1f}x (CPU times: {CPU['ls'] / CPU['tk']:.1f}x)")
    if max(e_ls) > ACCURACY:             # LSODA misses the target there: the loosest tolerance that meets it
        for tol in (DEFAULT_RTOL / 10, DEFAULT_RTOL / 100):
            t_la, r_la = median_time(lambda: simulate_step(p, circuit=c, method="LSODA", rtol=tol, atol=tol), 3, "la")
            e_la = errors(r_la, ref)
            print(f"baseline LSODA at rtol=atol={tol:g}: median {t_la * 1e3:8.1f} ms ({CPU['la'] * 1e3:.1f} CPU ms), "
                  f"p_s error {e_la[0]:.1e}, p_pump error {e_la[1]:.1e}, {r_la.solver['n_steps']} steps")
            if max(e_la) <= ACCURACY:
                print(f"  ratio LSODA / toolkit, both at the accuracy target = {t_la / t_tk:.1f}x "
                      f"(CPU times: {CPU['la'] / CPU['tk']:.1f}x)")
                break
    t_iso, r_iso = median_time(lambda: simulate_step(p), args.repeats, "iso")
    print(f"isolated valve (lumped V_A, no line), toolkit: median {t_iso * 1e3:.2f} ms "
          f"({CPU['iso'] * 1e3:.2f} CPU ms), {r_iso.solver['n_steps']} steps; the line costs {t_tk / t_iso:.1f}x")
    print(f"{load()}")
    def verdict(ms):
        return "met" if ms < TARGET_MS and acc_ok else "NOT met"
    print(f"toolkit time: kernel {k_tk * 1e3:.1f} ms of {t_tk * 1e3:.1f} ms; the rest is building the modal line "
          f"model (line.modal_line, its order search) and the result")
    print(f"targets: toolkit < {TARGET_MS:g} ms at the accuracy target: wall time {verdict(t_tk * 1e3)} "
          f"({t_tk * 1e3:.1f} ms), CPU time {verdict(CPU['tk'] * 1e3)} ({CPU['tk'] * 1e3:.1f} ms; the wall time "
          f"includes waiting for a core at this load); ratio >= {TARGET_RATIO:g}x: "
          f"{'met' if ratio >= TARGET_RATIO else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
