"""Benchmark: a 100 x 100 linear stability map (d_r2 x flow) and a 20 x 20 nonlinear ripple map.

Every point of the linear map is its own design: its own operating point (Eqs. 1-7)
and the poles of its full coupled linear model (Eqs. 19-27).  Timed in the same run:

* the toolkit: ``linear_stability_map`` (vectorised bisection, one lambdified call,
  stacked ``numpy.linalg.eigvals``; default executor = threads on all cores, and
  serial);
* a lean per-design loop: ``scipy.optimize.fsolve`` on the static Eqs. (1)-(7) for
  ``(p_s, p_c, x, y)``, the state matrix from the same symbolic expressions evaluated
  for that point, ``numpy.linalg.eigvals``;
* a loop of python-control calls per design: ``reliefvalve_lti.state_space`` (a
  ``control.StateSpace``) and ``control.poles``;
* for reference, the core benchmark's hand-assembled lean loop
  (``bench_core.one_design``), and a second map, pilot spring ``k_2`` x flow, in which
  every point is a distinct *static* design (the toolkit solves the operating point
  once per distinct static design: in the d_r2 x flow map, R2 carries no steady flow,
  so the 10^4 designs share 100 operating points).

The loops are timed on a random sample of the grid and scaled to the full map.  Each
timing is the median of repeated runs.  The lean loop's results are compared with the
map's (largest difference of the smallest damping ratio).

    python bench/bench_stability_map.py [--repeats 5] [--lean-sample 400] [--control-sample 150]
"""
import argparse
import os
import statistics
import time

import numpy as np
from scipy.optimize import fsolve

import control
from reliefvalve_lti import ValveParameters, linear_stability_map, nonlinear_stability_map, state_space
from reliefvalve_lti import symbolic
from reliefvalve_lti.linear_model import _flat_A
from reliefvalve_lti.steady_state import flow_force_coefficients

D_R2 = np.linspace(0.3e-3, 2.0e-3, 100)
FLOWS = np.linspace(10.0, 120.0, 100) / 60e3


class _Op:
    """The four operating-point values the symbolic expressions need."""

    def __init__(self, p_s, p_c, x, y):
        self.p_s, self.p_c, self.x, self.y = p_s, p_c, x, y


def lean_design(p, q):
    """fsolve on Eqs. (1)-(7), then the state matrix of that point and eigvals."""
    K_D, K_G = flow_force_coefficients(p)
    cy = p.C_d1 * np.pi * p.d_1 * np.sin(p.alpha) * np.sqrt(2 / p.rho)
    cx = p.C_d2 * np.pi * p.d_2 * np.sin(p.beta) * np.sqrt(2 / p.rho)
    cr = p.C_r1 * np.pi * p.d_r1 ** 2 / 4 * np.sqrt(2 / p.rho)

    def F(z):
        ps, pc, x, y = z[0] * 1e7, z[1] * 1e7, z[2] * 1e-4, z[3] * 1e-4
        Qx, Qy = cx * x * np.sqrt(abs(pc)), cy * y * np.sqrt(abs(ps))
        return [(q - Qx - Qy) / q,                                                    # Eq. (1)
                (p.A_1 * (ps - pc) - p.k_1 * (y + p.y_0) - K_D * y * ps) / 100,       # Eq. (2)
                (cr * np.sqrt(abs(ps - pc)) - Qx) / q,                                # Eq. (4)
                (p.A_2 * pc - p.k_2 * (x + p.x_0) - K_G * x * pc) / 100]              # Eq. (5)
    z = fsolve(F, [2.3, 2.05, 1.0, 4.5], xtol=1e-12)
    op = _Op(z[0] * 1e7, z[1] * 1e7, z[2] * 1e-4, z[3] * 1e-4)
    n, entries, _, exprs, _ = _flat_A("original")
    vals = symbolic.numeric(exprs[:len(entries)], p, op)
    A = np.zeros((n, n))
    for (i, j), v in zip(entries, vals):
        A[i, j] = v
    return np.linalg.eigvals(A)


def control_design(p, q):
    """One python-control model per design (its own operating point), then its poles."""
    return control.poles(state_space(p, flow=q))


def median_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--lean-sample", type=int, default=400)
    ap.add_argument("--control-sample", type=int, default=150)
    ap.add_argument("--skip-nonlinear", action="store_true")
    args = ap.parse_args(argv)
    base = ValveParameters()
    n_pts = D_R2.size * FLOWS.size
    print(f"cores: {os.cpu_count()}; linear map {FLOWS.size} x {D_R2.size} = {n_pts} designs (d_r2 x flow)")
    m = linear_stability_map(base, x=("d_r2", D_R2), y=("flow", FLOWS))  # warm-up: lambdify compile
    t_threads = median_time(lambda: linear_stability_map(base, x=("d_r2", D_R2), y=("flow", FLOWS)), args.repeats)
    t_serial = median_time(lambda: linear_stability_map(base, x=("d_r2", D_R2), y=("flow", FLOWS),
                                                        executor="serial"), args.repeats)
    rng = np.random.default_rng(1)
    flat = rng.choice(n_pts, size=args.lean_sample, replace=False)
    pts = [(base.replace(d_r2=D_R2[k % D_R2.size]), FLOWS[k // D_R2.size], k) for k in flat]
    lean_design(*pts[0][:2])                                                  # warm-up
    t0 = time.perf_counter()
    diffs = []
    for p, q, k in pts:
        ev = lean_design(p, q)
        diffs.append(abs(np.min(-ev.real / np.abs(ev)) - m.min_damping.ravel()[k]))
    t_lean = (time.perf_counter() - t0) / len(pts) * n_pts
    cpts = pts[: args.control_sample]
    control_design(*cpts[0][:2])
    t0 = time.perf_counter()
    cdiffs = []
    for p, q, k in cpts:
        ev = control_design(p, q)
        cdiffs.append(abs(np.min(-ev.real / np.abs(ev)) - m.min_damping.ravel()[k]))
    t_ctrl = (time.perf_counter() - t0) / len(cpts) * n_pts
    # the core benchmark's hand-assembled lean loop (no symbolic evaluation), if present
    t_leanest = None
    try:
        import sys
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        from bench_core import one_design as leanest
    except ImportError:
        leanest = None
    if leanest is not None:
        leanest(*pts[0][:2])
        t0 = time.perf_counter()
        for p, q, k in pts:
            leanest(p, q)
        t_leanest = (time.perf_counter() - t0) / len(pts) * n_pts
    # a map in which every point is also a distinct static design (pilot spring k_2 x flow)
    K2 = np.linspace(30e3, 50e3, 100)
    linear_stability_map(base, x=("k_2", K2), y=("flow", FLOWS))
    t_k2 = median_time(lambda: linear_stability_map(base, x=("k_2", K2), y=("flow", FLOWS)), args.repeats)
    kpts = [(base.replace(k_2=K2[k % K2.size]), FLOWS[k // K2.size], k) for k in flat[: args.lean_sample]]
    t0 = time.perf_counter()
    for p, q, k in kpts:
        lean_design(p, q)
    t_lean_k2 = (time.perf_counter() - t0) / len(kpts) * n_pts
    print(f"toolkit, linear_stability_map, threads (default): {t_threads:8.3f} s  (median of {args.repeats})")
    print(f"toolkit, linear_stability_map, serial:            {t_serial:8.3f} s")
    print(f"lean loop fsolve + eigvals (sample {len(pts)}, scaled): {t_lean:8.2f} s   ratio {t_lean / t_threads:6.1f}x "
          f"(target >= 10x); max |zeta_min difference| {max(diffs):.1e}")
    print(f"python-control loop (sample {len(cpts)}, scaled):   {t_ctrl:8.2f} s   ratio {t_ctrl / t_threads:6.1f}x "
          f"(target >= 50x); max |zeta_min difference| {max(cdiffs):.1e}")
    if t_leanest is not None:
        print(f"leanest loop (bench_core.one_design: fsolve + hand-assembled matrix + eigvals), scaled: "
              f"{t_leanest:6.2f} s   ratio {t_leanest / t_threads:6.1f}x")
    print(f"map k_2 x flow (10^4 distinct operating points): toolkit {t_k2:6.3f} s; lean loop {t_lean_k2:6.2f} s; "
          f"ratio {t_lean_k2 / t_k2:6.1f}x")
    ok = t_threads < 2.0 and t_lean / t_threads >= 10 and t_ctrl / t_threads >= 50
    print(f"100 x 100 map under 2 s: {'yes' if t_threads < 2.0 else 'NO'}; all targets met: {'yes' if ok else 'NO'}")
    if not args.skip_nonlinear:
        nl_x = ("d_r2", np.linspace(0.2e-3, 2.0e-3, 20))
        nl_y = ("V_A", np.geomspace(1e-6, 5e-3, 20))
        nonlinear_stability_map(base, x=("d_r2", [0.8e-3]), y=("V_A", [1.5e-3]))   # warm-up: load the compiled kernels
        t_nl = median_time(lambda: nonlinear_stability_map(base, x=nl_x, y=nl_y), max(1, args.repeats // 2))
        nl_y2 = ("flow", np.linspace(10.0, 120.0, 20) / 60e3)
        t_nl2 = median_time(lambda: nonlinear_stability_map(base, x=nl_x, y=nl_y2), max(1, args.repeats // 2))
        print(f"nonlinear ripple map 20 x 20 (d_r2 x V_A, 400 step simulations): {t_nl:6.2f} s (target < 60 s)")
        print(f"nonlinear ripple map 20 x 20 (d_r2 x flow 10-120 L/min):         {t_nl2:6.2f} s (target < 60 s)")


if __name__ == "__main__":
    main()
