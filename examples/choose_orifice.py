"""Design script: the largest dynamic pressure feedback orifice that keeps the valve damped.

A valve designer's question the paper leaves open: which d_r2, for *my* valve, over *my* flow
range? Here: the paper's valve (Table 3, or a parameter file given on the command line), a
required least damping ratio of the full coupled linear model, and 30-120 L/min.

    python examples/choose_orifice.py [PARAMS.toml] [MIN_DAMPING]

The recommendation is checked by direct evaluation at the recommended diameter and just
above it.
"""
import sys

import numpy as np

import reliefvalve_lti as rv

LPM = 1 / 60e3


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    params = rv.ValveParameters.from_toml(argv[0]) if argv else rv.ValveParameters()
    zeta_min = float(argv[1]) if len(argv) > 1 else 0.107
    flows = np.linspace(30, 120, 10) * LPM

    rec = rv.recommend(params, min_damping=zeta_min, flow_range=(flows[0], flows[-1]), n_flows=len(flows))
    print(rec.summary())
    if rec.d_r2 is None:
        return 1

    # check it directly: worst-case damping over the flow range at d_r2 and 5 % above it
    for d in (rec.d_r2, 1.05 * rec.d_r2):
        batch = rv.ValveParameters.batch(params, d_r2=np.full(flows.shape, d))
        worst = float(np.min(rv.min_damping(batch, flow=flows)))
        print(f"d_r2 = {d * 1e3:.3f} mm: least damping ratio over 30-120 L/min = {worst:.4f} "
              f"({'meets' if worst >= zeta_min else 'misses'} {zeta_min})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
