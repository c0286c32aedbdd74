# %% [markdown]
# # 02 — Choosing the dynamic pressure feedback orifice d_r2
#
# The paper's design rule: make R2 small enough for stability but as large as possible for speed.
# This notebook turns the rule into numbers for a valve: the trade-off of stability, rapidity and
# immunity over d_r2 and flow, a recommendation against a stated requirement, a stability map over
# two parameters, and how sure the answer is when the coefficients are uncertain.

# %%
import numpy as np

import reliefvalve_lti as rv
from reliefvalve_lti.units import from_lpm

p = rv.ValveParameters()      # the paper's valve (Table 3); use rv.ValveParameters.from_toml(...) for yours

# %% [markdown]
# ## Trade-off over d_r2 (linear: damping, bandwidth, immunity)

# %%
trade = rv.orifice_tradeoff(p, d_r2=np.linspace(0.2e-3, 2.0e-3, 19), flows=from_lpm(np.array([30, 60, 90, 120])))
trade.plot();

# %% [markdown]
# ## Recommendation: the largest d_r2 that keeps a minimum damping ratio over 30-120 L/min

# %%
rec = rv.recommend(p, min_damping=0.10, flow_range=(from_lpm(30), from_lpm(120)))
print(rec.summary())

# %% [markdown]
# ## Where does R2 matter? A linear stability map over d_r2 and flow

# %%
m = rv.linear_stability_map(p, x=("d_r2", np.geomspace(0.15e-3, 2e-3, 40)), y=("flow", from_lpm(np.linspace(10, 150, 30))))
m.plot();
print("unstable fraction of the map:", float(np.mean(m.max_real_part > 0)))

# %% [markdown]
# ## Uncertainty: probability of stability for candidate orifices
#
# Discharge and velocity coefficients, damping, bulk modulus and volumes are uncertain (the paper
# says damping and friction cannot be calculated accurately). A seeded Latin-hypercube study:

# %%
u = rv.uncertainty_study(p, d_r2=np.array([0.3e-3, 0.5e-3, 0.8e-3, 1.2e-3]), samples=64, seed=1)
u.plot();
prob, low, high = u.probability_stable()
for d, pr, lo, hi in zip(u.d_r2, prob, low, high):
    print(f"d_r2 = {d * 1e3:.2f} mm: P(stable) = {pr:.2f}  (95 % interval {lo:.2f}-{hi:.2f})")
print("what matters most for the damping at d_r2 = 0.5 mm:", u.sensitivity("min_damping", d_r2=0.5e-3)[:3])
