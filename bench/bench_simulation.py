"""Benchmark: the nonlinear step simulation (Eqs. 8-18), toolkit vs plain solve_ivp, same run.

1. One 0.15 s step simulation (0 -> 90 L/min at 50 ms, original valve, Table 3).
   Accuracy is the largest |p_s - p_s,ref| over the run relative to the final p_s,
   against a tight reference (compiled RODAS4 at rtol = atol = 1e-11, itself checked
   against scipy Radau at 1e-10).  Timed:
   * toolkit: ``simulate_step`` (compiled RODAS4, default tolerances);
   * baseline: ``scipy.integrate.solve_ivp(method="LSODA")`` on the plain-Python
     right-hand side (``nonlinear_model.PlainRHS``, seat contacts as terminal events),
     at the loosest tolerance of 1e-2 ... 1e-8 that meets the same 0.1 % accuracy;
   * the paper's approach (Sec. 5.1): fixed-step Dormand-Prince at 1e-6 s (compiled),
     at Table 3 (d_r2 = 0.8 mm) and at d_r2 = 1.6 mm (Fig. 18).
2. A batch of N (default 1000) step simulations with random d_r2, V_B, V_C, m_1:
   ``simulate_batch`` (metrics only, parallel over the cores) vs sequential plain
   ``solve_ivp`` LSODA runs, the baseline timed on a sample and scaled.
3. Compile time of the kernels (fresh numba cache in a temporary folder, in a
   subprocess) and the load time from the cache.

Medians of repeated runs; prints the ratios.  2-core machine, shared: noisy.

    python bench/bench_simulation.py [N] [--no-compile]
"""
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from reliefvalve_lti import ValveParameters, simulate_step, simulate_batch, SimulationError
from reliefvalve_lti.simulation import warm_up

ACCURACY = 1e-3


def median_time(fun, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fun()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def err(res, ref):
    return float(np.max(np.abs(res.p_s - ref.p_s)) / abs(ref.metrics["final_p_s"]))


def single(repeats=7):
    p = ValveParameters()
    warm_up()
    ref = simulate_step(p, rtol=1e-11, atol=1e-11)
    radau = simulate_step(p, method="Radau", rtol=1e-10, atol=1e-10)
    print(f"reference: RODAS4 rtol=1e-11 ({ref.solver['n_steps']} steps); scipy Radau at 1e-10 agrees to "
          f"{err(radau, ref):.1e} of the final p_s")
    t_tk, r_tk = median_time(lambda: simulate_step(p), repeats)
    e_tk = err(r_tk, ref)
    print(f"toolkit  RODAS4 (rtol=atol=1e-6):   median {t_tk * 1e3:8.2f} ms, error {e_tk:.1e}, "
          f"{r_tk.solver['n_steps']} steps")
    chosen = None
    for tol in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8):
        r = simulate_step(p, method="LSODA", rtol=tol, atol=tol)
        e = err(r, ref)
        print(f"  LSODA rtol=atol={tol:g}: error {e:.1e}")
        if e <= ACCURACY:
            chosen = tol
            break
    t_ls, r_ls = median_time(lambda: simulate_step(p, method="LSODA", rtol=chosen, atol=chosen), max(3, repeats // 2))
    print(f"baseline LSODA (rtol=atol={chosen:g}):   median {t_ls * 1e3:8.2f} ms, error {err(r_ls, ref):.1e}, "
          f"{r_ls.solver['n_steps']} steps, {r_ls.solver['n_fev']} RHS calls")
    print(f"  ratio LSODA / toolkit = {t_ls / t_tk:.1f}x  (target >= 5x at error <= {ACCURACY:g})")
    warm_up("fixed-rk")
    t_fx, r_fx = median_time(lambda: simulate_step(p, method="fixed-rk"), 3)
    print(f"paper's approach, fixed-step Dormand-Prince dt=1e-6 s (compiled), d_r2 = 0.8 mm: median "
          f"{t_fx * 1e3:.1f} ms, error {err(r_fx, ref):.1e} ({t_fx / t_tk:.1f}x the toolkit's time)")
    try:
        simulate_step(p.replace(d_r2=1.6e-3), method="fixed-rk")
        print("paper's approach at d_r2 = 1.6 mm: completes")
    except SimulationError as exc:
        print(f"paper's approach at d_r2 = 1.6 mm (Fig. 18): {exc}")
    return chosen, t_tk


def batch(n, tol, sample=12):
    rng = np.random.default_rng(1)
    base = ValveParameters()
    b = ValveParameters.batch(base, d_r2=rng.uniform(0.5e-3, 2.0e-3, n), V_B=base.V_B * rng.uniform(0.5, 2, n),
                              V_C=base.V_C * rng.uniform(0.5, 2, n), m_1=base.m_1 * rng.uniform(0.7, 1.3, n))
    warm_up()
    t_tk, res = median_time(lambda: simulate_batch(b, model="original"), 3)
    assert res.ok.all()
    idx = rng.choice(n, sample, replace=False)

    def baseline():
        for i in idx:
            simulate_step(b[int(i)], method="LSODA", rtol=tol, atol=tol)
    t_s, _ = median_time(baseline, 1)
    t_base = t_s / sample * n
    print(f"batch of {n}: toolkit simulate_batch (metrics only, parallel): median {t_tk:.2f} s "
          f"({t_tk / n * 1e3:.2f} ms per run)")
    print(f"  sequential plain solve_ivp LSODA (rtol=atol={tol:g}), {sample} sampled runs scaled to {n}: "
          f"{t_base:.1f} s")
    print(f"  ratio = {t_base / t_tk:.0f}x  (target >= 20x)")
    # check: the batch metrics equal single runs
    r0 = simulate_step(b[int(idx[0])])
    print(f"  batch vs single run, reach time: {res.metrics['reach_time'][idx[0]] * 1e3:.4f} ms vs "
          f"{r0.metrics['reach_time'] * 1e3:.4f} ms")


def compile_time():
    code = ("import time; t=time.perf_counter(); from reliefvalve_lti.simulation import warm_up; "
            "w=warm_up(); w2=warm_up('fixed-rk'); print(w, w2)")
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        for label in ("fresh compile", "load from cache"):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            w, w2 = (float(v) for v in out.stdout.split())
            print(f"kernels, {label}: RODAS4 {w:.1f} s, fixed-step RK {w2:.1f} s")


def main(argv):
    n = int(argv[0]) if argv and argv[0].isdigit() else 1000
    tol, _ = single()
    batch(n, tol)
    if "--no-compile" not in argv:
        compile_time()


if __name__ == "__main__":
    main(sys.argv[1:])
