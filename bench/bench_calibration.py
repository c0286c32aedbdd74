"""Benchmark: a 2-parameter fit (V_A, E) of a 0.15 s step trace, compiled solver vs scipy, same run.

The trace: the toolkit's simulation of the original valve with V_A = 300 mL, E = 1.2 GPa
(others Table 3), 0 -> 90 L/min at 50 ms, p_s, x and y sampled at 100 kHz, 0.5 % Gaussian
noise.  Every fit starts at Table 3 (1500 mL, 800 MPa) with the default global stage
(12 Sobol points) and bounds (a factor of 10 each side).

* toolkit: ``calibrate`` with the compiled RODAS4 solver (median of repeats);
* baseline: the same fit with every simulation by ``solve_ivp(method="LSODA")`` on the
  plain-Python right-hand side (``solver={"method": "LSODA"}``), run once.

Prints wall time, simulations, time per simulation, the estimates and the ratio.
2-core machine, shared with other jobs: noisy.

    python bench/bench_calibration.py [--repeats N] [--no-baseline]
"""
import argparse
import statistics
import time
import warnings

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.calibration import calibrate, CalibrationWarning
from reliefvalve_lti.simulation import simulate_step, warm_up
from reliefvalve_lti.traces import Trace

TRUE = {"V_A": 0.3e-3, "E": 1.2e9}
SCENARIO = {"kind": "step", "t_step": 0.05}
LIMIT = 10.0
"""The target: a 2-parameter fit of a 0.15 s step in under 10 s on 2 cores [s]."""


def fit(trace, solver=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        t0 = time.perf_counter()
        res = calibrate(ValveParameters(), trace, free=("V_A", "E"), scenario=SCENARIO, solver=solver)
        return time.perf_counter() - t0, res


def describe(name, wall, res):
    est = ", ".join(e.format(4) for e in res.estimates.values())
    print(f"{name}: {wall:.2f} s, {res.n_simulations} simulations ({1e3 * wall / res.n_simulations:.1f} ms each); "
          f"{est}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-baseline", action="store_true")
    args = ap.parse_args()
    warm_up()
    true = ValveParameters().replace(**TRUE)
    r = simulate_step(true, model="original", t_end=0.15)
    trace = Trace.from_simulation(r, ("p_s", "x", "y"), noise=0.005, seed=11)
    print(f"trace: {len(trace)} samples of {', '.join(trace.names)}, 0.15 s step, 0.5 % noise; "
          f"true V_A = {TRUE['V_A'] * 1e6:.0f} mL, E = {TRUE['E'] / 1e6:.0f} MPa")
    runs = [fit(trace) for _ in range(max(1, args.repeats))]
    wall = statistics.median(w for w, _ in runs)
    res = runs[0][1]
    describe(f"toolkit (compiled RODAS4, median of {len(runs)})", wall, res)
    print(f"  target < {LIMIT:.0f} s: {'met' if wall < LIMIT else 'NOT met'}")
    if not args.no_baseline:
        wall_b, res_b = fit(trace, solver={"method": "LSODA"})
        describe("baseline (scipy LSODA on the plain right-hand side, 1 run)", wall_b, res_b)
        print(f"  ratio baseline / toolkit: {wall_b / wall:.1f} x in wall time, "
              f"{(wall_b / res_b.n_simulations) / (wall / res.n_simulations):.1f} x per simulation")


if __name__ == "__main__":
    main()
