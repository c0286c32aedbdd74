# %% [markdown]
# # 04 — The interactive explorer
#
# Move the dynamic pressure feedback orifice d_r2, the flow, the volume of chamber A and the
# valve variant, and watch the poles (with their modes), the Bode plots of the main and pilot
# loops and of the coupled p_s/Q, the nonlinear step response and the one-line verdict follow.
# The widgets need the `explore` extra (`pip install 'reliefvalve_lti[explore]'`); the same page
# is served in the browser by `reliefvalve explore`.

# %%
import panel as pn

import reliefvalve_lti as rv
from reliefvalve_lti.explorer import explorer_app, linear_views, step_view
from reliefvalve_lti.units import from_mm

pn.extension()

# %% [markdown]
# ## The explorer (Table 3 at 90 L/min)
#
# Start it from your own valve with `explorer_app("myvalve.toml")` or
# `explorer_app(rv.ValveParameters.from_toml("myvalve.toml"))`.

# %%
app = explorer_app()
app

# %% [markdown]
# ## The same views without widgets
#
# Each view is a plain library call: what the explorer shows for d_r2 = 0.2 mm, below the
# d_r2 at which the coupled model becomes unstable.

# %%
views = linear_views(rv.ValveParameters(d_r2=from_mm(0.2)))
print(views.verdict.text)
for mode in views.modes:
    print(f"  {mode.name}: damping ratio {mode.zeta:.4f}")
print(step_view(rv.ValveParameters(d_r2=from_mm(0.2))).text)
