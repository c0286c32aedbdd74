# %% [markdown]
# # 01 — Reproducing the paper with `reliefvalve_lti`
#
# Yin et al. analyse a cartridge-type pilot-operated relief valve and argue that a small
# *dynamic pressure feedback orifice* R2 stabilises it. This notebook follows the paper's
# argument with the toolkit: steady state (Table 4), linearisation (Tables 1-2), the loop-by-loop
# frequency analysis (Eqs. 28-49, Figs. 7-12), the full coupled model, and the nonlinear
# step responses (Figs. 17-21). Every number is computed here; the paper's numbers are quoted
# next to them.

# %%
import matplotlib.pyplot as plt
import numpy as np

import reliefvalve_lti as rv
from reliefvalve_lti.paper_values import TABLE4, RESPONSE_TIMES

p = rv.ValveParameters()      # exactly Table 3
LPM = 1 / 60e3                # one L/min in m^3/s

# %% [markdown]
# ## Steady state at 90 L/min (Table 4)

# %%
op = rv.operating_point(p, 90 * LPM)
for k in ("p_s", "p_c", "x", "y"):
    scale, unit = (1e6, "MPa") if k.startswith("p") else (1e-3, "mm")
    print(f"{k}: toolkit {getattr(op, k) / scale:.4g} {unit}   Table 4 {TABLE4[k] / scale:.3g} {unit}")
rv.static_characteristic(p).plot();

# %% [markdown]
# ## Linearised coefficients and the reconstructed Table 2

# %%
c = rv.coefficients(p)
print({k: float(f"{c[k]:.4g}") for k in ("omega_1", "omega_2", "omega_3", "omega_7", "omega_a", "omega_c", "omega_h1")})
print("omega_c/omega_1 =", round(c["omega_c"] / c["omega_1"], 3), "  K_h1/K_m1 =", round(c["K_h1"] / c["K_m1"], 2))

# %% [markdown]
# ## The block diagram of Fig. 5 as a python-control interconnection
#
# The closed loop from the flow to p_s equals the state-space model of Eqs. (19)-(27).

# %%
bd = rv.block_diagram(p, model="original")
for line in bd.summary():
    print(line)
H_bd = bd.closed_loop("p_s")
H_ss = rv.state_space(p)[0, 0]
w = np.logspace(0, 6, 7)
print("max relative difference:", np.max(np.abs(H_bd(1j * w) / H_ss(1j * w) - 1)))

# %% [markdown]
# ## Loop transfer functions and Bode plots (Figs. 7 and 8)

# %%
loops = rv.loop_transfer_functions(p)
fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
rv.bode_data({"original": loops["main-original"], "contrast": loops["main-contrast"]},
             title="main loops (Fig. 8)").plot(ax=axes);

# %% [markdown]
# ## Stability, rapidity and immunity: the loop view against the coupled view

# %%
sa = rv.stability_analysis(p)
for s in sa.statements():
    print("-", s)

# %% [markdown]
# ## Conditions I and II (Eqs. 35-49)

# %%
print(rv.classify(p))
print(rv.dr2_ranges(p))

# %% [markdown]
# ## The parameter locus: poles of the full model as d_r2 varies

# %%
locus = rv.parameter_locus(p, name="d_r2", values=np.geomspace(0.15e-3, 2e-3, 80))
locus.plot();
print("stability boundaries:", locus.stability_boundaries())

# %% [markdown]
# ## Nonlinear step responses 0 -> 90 L/min at 50 ms (Figs. 17, 18, 21)

# %%
runs = {"contrast": rv.simulate_step(p, model="contrast"),
        "d_r2=1.6mm": rv.simulate_step(p.replace(d_r2="1.6 mm")),
        "d_r2=0.8mm": rv.simulate_step(p)}
for name, r in runs.items():
    print(f"{name:12s} reach time {r.metrics['reach_time'] * 1e3:6.2f} ms (paper {RESPONSE_TIMES[name] * 1e3} ms), "
          f"ripple {r.metrics['ripple'] / 1e6:.3f} MPa")
runs["d_r2=0.8mm"].plot();
