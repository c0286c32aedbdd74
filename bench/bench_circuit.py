"""Benchmark: a 100 x 100 map line length x d_r2 of the valve in its circuit, and one Nyquist verdict.

Every point is its own design: the valve (original, 100 mL inlet chamber, Table 3 otherwise,
90 L/min) fed through a rigid 16 mm line of its own length, the line's modal model of the
order that meets the accuracy target (2 % of A/(rho c) up to 8e3 rad/s; chosen per design).
Timed in the same run:

* the toolkit's map: ``linear_stability_map(p, x=("line_length", ...), y=("d_r2", ...), circuit=c)``,
  chunked by ``study.run_points`` on the local cores (threads, one BLAS thread each; the chunks
  share their lines' modal models, computed once; designs grouped by line order; one stacked
  ``eigvals`` per group), timed cold (the line-model cache cleared before every run);
* one serial call ``poles(batch, circuit=Circuit(line_length=array))`` of the whole map;
* a per-design python-control loop: ``state_space(p, circuit=c)`` (the valve and the line's
  modal model as ``control.StateSpace`` objects joined by ``control.interconnect``) and
  ``control.poles``, timed on a random sample of the grid and scaled to the full map; its least
  damping ratios are compared with the toolkit's;
* one Nyquist verdict on the exact line (``nyquist_verdict``), median of repeated runs.

    python bench/bench_circuit.py [--repeats 3] [--control-sample 60]
"""
import argparse
import os
import statistics
import time

import numpy as np

import control
from reliefvalve_lti import ValveParameters
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.circuit_stability import damping_ratio, nyquist_verdict
from reliefvalve_lti.linear_model import clear_line_cache, poles, state_space
from reliefvalve_lti.stability_map import linear_stability_map

LENGTHS = np.geomspace(0.3, 10.0, 100)
D_R2 = np.linspace(0.4e-3, 2.0e-3, 100)
V_A = 100e-6


def median_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def toolkit_poles(base):
    """The whole map in one serial ``poles`` call (cold line-model cache)."""
    clear_line_cache()
    b = ValveParameters.batch(base, d_r2=D_R2[:, None])
    pl = poles(b, circuit=Circuit(line_length=LENGTHS))
    return np.nanmin(np.where(np.isnan(pl), np.inf, damping_ratio(pl)), axis=-1)


def toolkit_map(base, executor="threads"):
    """The map through ``linear_stability_map`` (chunked, on the local cores; cold line-model cache)."""
    clear_line_cache()
    m = linear_stability_map(base, x=("line_length", LENGTHS), y=("d_r2", D_R2), circuit=Circuit(line_length=1.0),
                             executor=executor, progress=False)
    return m.min_damping


def control_design(p, L):
    ev = control.poles(state_space(p, circuit=Circuit(line_length=L)))
    return float(np.min(damping_ratio(ev)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--control-sample", type=int, default=60)
    args = ap.parse_args(argv)
    base = ValveParameters().replace(V_A=V_A)
    n_pts = LENGTHS.size * D_R2.size
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"cores: {os.cpu_count()} (load average {load:.1f} at start); map {D_R2.size} x {LENGTHS.size} = {n_pts} "
          f"designs (d_r2 x line length {LENGTHS[0]:.2g}-{LENGTHS[-1]:.2g} m), original valve, V_A = {V_A * 1e6:.0f} mL")
    t_first = median_time(lambda: toolkit_map(base), 1)
    zeta = toolkit_map(base)
    c0 = time.process_time()
    t_map = median_time(lambda: toolkit_map(base), args.repeats)
    cpu_map = (time.process_time() - c0) / args.repeats                 # CPU seconds of all threads, per run
    t_serial = median_time(lambda: toolkit_map(base, "serial"), 1)
    z_poles = toolkit_poles(base)
    t_poles = median_time(lambda: toolkit_poles(base), 1)
    from reliefvalve_lti.line import modal_line
    orders = modal_line(base, circuit=Circuit(line_length=LENGTHS)).orders
    print(f"line orders (modes) {orders.min()}-{orders.max()}, coupled states {7 + 2 * orders.min()}-{7 + 2 * orders.max()}")
    rng = np.random.default_rng(1)
    flat = rng.choice(n_pts, size=args.control_sample, replace=False)
    from threadpoolctl import threadpool_limits
    control_design(base, 1.0)                                               # warm-up
    with threadpool_limits(1, user_api="blas"):                             # same BLAS setting as the toolkit
        t0 = time.perf_counter()
        diffs = []
        for k in flat:
            i, j = divmod(int(k), LENGTHS.size)
            diffs.append(abs(control_design(base.replace(d_r2=D_R2[i]), LENGTHS[j]) - zeta[i, j]))
        t_ctrl = (time.perf_counter() - t0) / len(flat) * n_pts
    c = Circuit.equal_volume(1.5e-3)
    nyquist_verdict(ValveParameters(), circuit=c)
    ts = []
    for _ in range(max(7, args.repeats)):
        t0 = time.perf_counter()
        nyquist_verdict(ValveParameters(), circuit=c)
        ts.append(time.perf_counter() - t0)
    print(f"toolkit, linear_stability_map(circuit=...), 100 x 100 on {os.cpu_count()} cores (threads): "
          f"{t_map:8.2f} s  (median of {args.repeats}; first call {t_first:.2f} s; {cpu_map:.2f} CPU s per run); "
          f"serial executor {t_serial:.2f} s")
    print(f"toolkit, the whole map in one serial poles(batch, circuit=...) call: {t_poles:8.2f} s; "
          f"identical least damping: {'yes' if np.array_equal(z_poles, zeta) else 'NO'}")
    print(f"python-control loop, interconnect + poles (sample {len(flat)}, scaled): {t_ctrl:8.1f} s   "
          f"ratio {t_ctrl / t_map:6.1f}x (target >= 10x); max |zeta_min difference| {max(diffs):.1e}")
    print(f"one Nyquist verdict (exact line 7.46 m x 16 mm, Table 3): median {statistics.median(ts) * 1e3:.1f} ms, "
          f"best {min(ts) * 1e3:.1f} ms (target < 20 ms)")
    print(f"stable designs in the map: {int(np.sum(zeta > 0))} of {n_pts}")
    best = t_map
    ok = best < 10.0 and t_ctrl / best >= 10 and statistics.median(ts) < 0.020
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"map under 10 s: {'yes' if best < 10.0 else 'NO'}; all targets met: {'yes' if ok else 'NO'} "
          f"(load average {load:.1f} at the end)")


if __name__ == "__main__":
    main()
