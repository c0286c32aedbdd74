"""Design script: the dynamic pressure feedback orifice to drill so that the valve stays damped.

A valve designer's question the paper leaves open: which d_r2, for *my* valve, over *my* flow
range, and which size can I actually drill? Here: the paper's valve (Table 3, or a parameter file
given on the command line), a required least damping ratio of the full coupled linear model,
30-120 L/min, the 0.05 mm drill series and a tolerance of +/- 0.01 mm on the drilled diameter.

    python examples/choose_orifice.py [PARAMS.toml] [MIN_DAMPING]

The size to drill is checked by direct evaluation at both ends of its tolerance band, and the next
larger size at the upper end of its band.  Exit status 0 when a size meets the requirement, 1 when
none does (as ``reliefvalve recommend``).
"""
import sys

import numpy as np

import reliefvalve_lti as rv
from reliefvalve_lti.units import from_lpm, to_mm


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    params = rv.ValveParameters.from_toml(argv[0]) if argv else rv.ValveParameters()
    zeta_min = float(argv[1]) if len(argv) > 1 else 0.107
    flows = from_lpm(np.linspace(30, 120, 10))

    rec = rv.recommend(params, min_damping=zeta_min, flow_range=(flows[0], flows[-1]), n_flows=len(flows),
                       tolerance="0.01 mm")
    print(rec.choice.summary())
    if not rec.manufacturable:
        return 1

    # check it directly: worst-case damping over the flow range at both ends of the band, and at
    # the upper end of the next larger size's band
    ends = [rec.choice.d_r2 - rec.choice.tolerance, rec.choice.d_r2 + rec.choice.tolerance]
    if rec.choice.next_size is not None:
        ends.append(rec.choice.next_size + rec.choice.tolerance)
    for d in ends:
        batch = rv.ValveParameters.batch(params, d_r2=np.full(flows.shape, d))
        worst = float(np.min(rv.min_damping(batch, flow=flows)))
        print(f"d_r2 = {to_mm(d):.3f} mm: least damping ratio over 30-120 L/min = {worst:.5f} "
              f"({'meets' if worst >= zeta_min else 'misses'} {zeta_min})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
