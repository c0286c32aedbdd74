"""Benchmark: operating point + full linear model for 10^4 (parameter set, flow) pairs.

Times the vectorised toolkit call (operating_point + state_matrices + eigvals on a
ParameterBatch) against a lean per-design loop in the same run (scipy.optimize.fsolve
on Eqs. (1)-(7) + the state matrix assembled with NumPy + numpy.linalg.eigvals), the
loop timed on a sample and scaled.  Prints medians of repeated runs and the ratio.

    python bench/bench_core.py [N]
"""
import statistics
import sys
import time

import numpy as np
from scipy.optimize import fsolve

from reliefvalve_lti import ValveParameters, operating_point, state_matrices
from reliefvalve_lti.steady_state import flow_force_coefficients


def toolkit(batch, flows):
    op = operating_point(batch, flows, warn=False)
    m = state_matrices(batch, op=op)
    return np.linalg.eigvals(m.A)


def one_design(p, q):
    K_D, K_G = flow_force_coefficients(p)
    a1, a2 = p.A_1, p.A_2
    cy = p.C_d1 * np.pi * p.d_1 * np.sin(p.alpha) * np.sqrt(2 / p.rho)
    cx = p.C_d2 * np.pi * p.d_2 * np.sin(p.beta) * np.sqrt(2 / p.rho)
    cr = p.C_r1 * np.pi * p.d_r1 ** 2 / 4 * np.sqrt(2 / p.rho)

    def F(z):
        ps, pc, x, y = z[0] * 1e7, z[1] * 1e7, z[2] * 1e-4, z[3] * 1e-4
        Qx, Qy = cx * x * np.sqrt(pc), cy * y * np.sqrt(ps)
        return [(q - Qx - Qy) / q, (a1 * (ps - pc) - p.k_1 * (y + p.y_0) - K_D * y * ps) / 100,
                (cr * np.sqrt(abs(ps - pc)) - Qx) / q, (a2 * pc - p.k_2 * (x + p.x_0) - K_G * x * pc) / 100]
    z = fsolve(F, [2.3, 2.05, 1.0, 4.5], xtol=1e-12)
    ps, pc, x, y = z[0] * 1e7, z[1] * 1e7, z[2] * 1e-4, z[3] * 1e-4
    KA = cy * y / (2 * np.sqrt(ps)); KB = cy * np.sqrt(ps); KC = cr / (2 * np.sqrt(ps - pc))
    KE = cx * x / (2 * np.sqrt(pc)); KF = cx * np.sqrt(pc); Gr = p.G_r
    f1 = p.mu * p.A_m / p.delta_1 + p.C_d1 * np.pi * p.d_1 * p.l_1 * np.sin(p.alpha) * np.sqrt(2 * p.rho * ps)
    f2 = p.mu * p.A_p / p.delta_2 + p.C_d2 * np.pi * p.d_2 * p.l_2 * np.sin(p.beta) * np.sqrt(2 * p.rho * pc)
    E = p.E
    A = np.zeros((7, 7))
    A[0, [0, 2, 3, 4]] = np.array([-(KA + KC), KC, -KB, -a1]) * E / p.V_A
    A[1, [1, 2, 4]] = np.array([-Gr, Gr, a1]) * E / p.V_B
    A[2, [0, 1, 2, 5, 6]] = np.array([KC, Gr, -(KC + Gr + KE), -KF, -a2]) * E / p.V_C
    A[3, 4] = A[5, 6] = 1
    A[4, [0, 1, 3, 4]] = np.array([a1 - K_D * y, -a1, -(p.k_1 + K_D * ps), -f1]) / p.m_1
    A[6, [2, 5, 6]] = np.array([a2 - K_G * x, -(p.k_2 + K_G * pc), -f2]) / p.m_2
    return np.linalg.eigvals(A)


def main(n=10_000, repeats=5, sample=300):
    rng = np.random.default_rng(0)
    base = ValveParameters()
    d_r2 = rng.uniform(0.3e-3, 2.0e-3, n)
    V_B = base.V_B * rng.uniform(0.5, 2.0, n)
    flows = rng.uniform(20, 180, n) / 60e3
    batch = ValveParameters.batch(d_r2=d_r2, V_B=V_B)
    t0 = time.perf_counter(); toolkit(batch, flows); cold = time.perf_counter() - t0
    ours = []
    for _ in range(repeats):
        t0 = time.perf_counter(); ev = toolkit(batch, flows); ours.append(time.perf_counter() - t0)
    loop = []
    for _ in range(3):
        t0 = time.perf_counter()
        ref = [one_design(batch[i], flows[i]) for i in range(sample)]
        loop.append((time.perf_counter() - t0) * n / sample)
    # the two routes compute the same poles
    err = max(np.max(np.abs(np.sort_complex(ev[i]) - np.sort_complex(ref[i])) / np.abs(ref[i]).max()) for i in range(sample))
    t_ours, t_loop = statistics.median(ours), statistics.median(loop)
    print(f"designs: {n} (random d_r2, V_B, flow); repeats: {repeats}")
    print(f"toolkit, vectorised (operating point + state matrices + eigvals): median {t_ours:.3f} s "
          f"(first call, incl. loading the generated expressions: {cold:.2f} s)")
    print(f"per-design loop (fsolve + numpy matrix + eigvals), scaled from {sample}: median {t_loop:.2f} s")
    print(f"ratio loop / toolkit: {t_loop / t_ours:.0f}x; largest relative pole difference between routes: {err:.1e}")
    return t_ours, t_loop


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10_000)
