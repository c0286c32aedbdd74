# %% [markdown]
# # 03 — The symbolic derivation: Tables 1 and 2, Eqs. (28)-(41)
#
# The paper linearises its valve model and prints the coefficients (Table 1), but its Table 2
# (the break frequencies $\omega_1 \dots \omega_{10}$ and damping ratios) is missing from the text.
# `reliefvalve_lti.symbolic` derives everything with sympy; this notebook walks through it.

# %%
import sympy as sp
from IPython.display import Markdown, display

import reliefvalve_lti as rv
from reliefvalve_lti import symbolic
from reliefvalve_lti.symbolic import S

sp.init_printing()

# %% [markdown]
# ## The flow laws and flow forces (Eqs. 2-7)

# %%
laws = symbolic.flow_laws()
for name, expr in laws.items():
    display(sp.Eq(sp.Symbol(name), expr))

# %% [markdown]
# ## Table 1 by differentiation
#
# Each coefficient is a partial derivative at the operating point $(p_{sx}, p_{cx}, x_x, y_x)$;
# $K_D$ and $K_G$ are the mixed second derivatives of the flow forces.

# %%
t1 = symbolic.table1()
printed = symbolic.table1_printed()
dp = sp.Symbol("dp", positive=True)
for k, expr in t1.items():
    same = sp.simplify((expr - printed[k]).subs(S.p_sx, S.p_cx + dp)) == 0
    display(Markdown(f"**{k}** — {'equals the printed Table 1' if same else '**differs from the printed Table 1 (misprint)**'}"))
    display(sp.Eq(sp.Symbol(k), expr))

# %% [markdown]
# ## The loop transfer functions and the reconstruction of Table 2
#
# Solving the linearised Eqs. (19)-(27) for each loop and comparing with the factored forms of
# Eqs. (28), (31), (32) and (34) defines the missing symbols. The difference is identically zero:

# %%
exact = symbolic.loop_transfer_functions()
paper = symbolic.paper_loop_forms()
for name in exact:
    print(name, "exact - factored form =", sp.simplify(sp.together(exact[name] - paper[name])))

# %%
display(Markdown(symbolic.table2_markdown(rv.coefficients().to_dict())))

# %% [markdown]
# ## Eqs. (40) and (41) follow from Eqs. (37)-(39)
#
# With $\omega_7 = K\,\omega_c$ ($K = K_{h1}/K_{m1}$), $\omega_{10} = \omega_c$ and
# $\omega_{h1}^2 = K\,\omega_1^2$:

# %%
n = symbolic.normalisation_equations()
wa, wb, zb, w1, w7, wc, K, r, q = n["symbols"]
wb2 = w7 * w1 ** 2 / wa                                           # Eq. (37)
zb_sol = sp.solve(n["eq38"].subs(wb, sp.sqrt(wb2)), zb)[0]        # Eq. (38)
e39 = n["eq39"].subs({zb: zb_sol, wb: sp.sqrt(wb2)}).subs(w7, K * wc)
ratio_sq = sp.simplify(wc ** 2 / sp.solve(e39.subs(wa, r * wc), w1 ** 2)[0])
display(sp.Eq(sp.Symbol("(omega_c/omega_1)^2"), sp.factor(ratio_sq)))
print("equals Eq. (40) squared:", sp.simplify(ratio_sq - n["eq40_squared"]) == 0)
print("Eq. (41) is Eq. (40) with r = 1/q^2:", sp.simplify(n["eq40_squared"].subs(r, 1 / q ** 2) - n["eq41_squared"]) == 0)

# %% [markdown]
# ## The full coupled state matrix of the original valve

# %%
A, B, C, D = symbolic.state_matrices("original")
A
