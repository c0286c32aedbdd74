"""Symbolic layer: Table 1 by differentiation, reconstructed Table 2, Eqs. (28)-(41)."""
import numpy as np
import pytest
import sympy as sp

from reliefvalve_lti import symbolic, coefficients, operating_point, ValveParameters
from reliefvalve_lti.symbolic import S


def _zero(expr):
    dp = sp.Symbol("dp", positive=True)  # p_sx - p_cx > 0 at any operating point
    return sp.simplify(sp.expand(expr.subs(S.p_sx, S.p_cx + dp))) == 0


@pytest.mark.parametrize("name", ["K_A", "K_B", "K_C", "K_D", "K_E", "K_F", "K_G"])
def test_table1_derivatives_equal_printed_table1(name):
    """Table 1: each K_n, obtained by differentiating Eqs. (2)-(7), equals its printed expression."""
    assert _zero(symbolic.table1()[name] - symbolic.table1_printed()[name])


def test_table1_G_r_misprint():
    """Table 1 prints G_r = pi d_r^2/(128 mu l_2); differentiating Eq. (6) gives pi d_r2^4/(128 mu l_r2)."""
    derived = symbolic.table1()["G_r"]
    assert sp.simplify(derived - sp.pi * S.d_r2 ** 4 / (128 * S.mu * S.l_r2)) == 0
    assert sp.simplify(derived - symbolic.table1_printed()["G_r"]) != 0


@pytest.mark.parametrize("loop", ["pilot-original", "pilot-contrast", "main-original", "main-contrast"])
def test_loops_equal_factored_forms(loop):
    """Eqs. (28), (31), (32) and (34) (denominator corrected) hold identically with the
    reconstructed Table 2, for the loops solved from Eqs. (19)-(27)."""
    exact = symbolic.loop_transfer_functions()[loop]
    printed = symbolic.paper_loop_forms()[loop]
    assert sp.simplify(sp.together(exact - printed)) == 0


def test_main_contrast_loop_is_strictly_proper():
    """Eq. (34) is printed as a product, which would have numerator degree 4 over a constant;
    the loop solved from Eqs. (19)-(27) has relative degree 2: the second factor belongs
    in the denominator."""
    s = S.s
    exact = symbolic.loop_transfer_functions()["main-contrast"]
    num, den = sp.fraction(sp.together(exact))
    assert sp.degree(num, s) == 1 and sp.degree(den, s) == 3


def test_table2_relations():
    t = symbolic.table2()
    # omega_7 / omega_c = K_h1 / K_m1 (used in Eq. 42)
    assert sp.simplify(t["omega_7"] / t["omega_c"] - t["K_h1"] / t["K_m1"]) == 0
    # omega_h1^2 = K_h1/m_1 (the square root missing in the text) and = (K_h1/K_m1) omega_1^2
    assert sp.simplify(t["omega_h1"] ** 2 - t["K_h1"] / S.m_1) == 0
    assert sp.simplify(t["omega_h1"] ** 2 - t["K_h1"] / t["K_m1"] * t["omega_1"] ** 2) == 0
    # Eq. (30) is the series combination of R2 (omega_7) and omega_9 (K_C + K_E)
    K = symbolic.table1()
    assert sp.simplify(1 / t["omega_a"] - (1 / t["omega_7"] + 1 / (t["omega_9"] * (K["K_C"] + K["K_E"])))) == 0
    assert t["omega_10"] == t["omega_c"]


def test_eq40_eq41_follow_from_eqs_37_to_39():
    """Eqs. (40)-(41) follow from Eqs. (37)-(39) with omega_7 = K omega_c (K = K_h1/K_m1),
    omega_10 = omega_c and omega_h1^2 = K omega_1^2."""
    n = symbolic.normalisation_equations()
    wa, wb, zb, w1, w7, wc, K, r, q = n["symbols"]
    wb2 = w7 * w1 ** 2 / wa                                 # Eq. (37)
    assert sp.simplify(n["eq37"].lhs.subs(wb, sp.sqrt(wb2)) - n["eq37"].rhs) == 0
    zb_sol = sp.solve(n["eq38"].subs(wb, sp.sqrt(wb2)), zb)[0]
    e39 = n["eq39"].subs({zb: zb_sol, wb: sp.sqrt(wb2)}).subs(w7, K * wc)
    sol = sp.solve(e39.subs(wa, r * wc), w1 ** 2)          # r = omega_alpha / omega_10
    ratio_sq = sp.simplify(wc ** 2 / sol[0])
    assert sp.simplify(ratio_sq - n["eq40_squared"]) == 0   # Eq. (40)
    # Eq. (41): q = omega_beta / omega_h1, omega_h1^2 = K omega_1^2, omega_alpha = omega_c / q^2
    r_of_q = sp.simplify((w7 * w1 ** 2 / (q ** 2 * K * w1 ** 2)).subs(w7, K * wc) / wc)
    assert sp.simplify(r_of_q - 1 / q ** 2) == 0
    assert sp.simplify(n["eq40_squared"].subs(r, 1 / q ** 2) - n["eq41_squared"]) == 0


def test_cubic35_real_root_satisfies_39(table3):
    """The real root of the cubic of Eq. (35) (with zeta_1 dropped) satisfies Eqs. (37)-(39)."""
    c = coefficients(table3)
    w1, w7, wc = c["omega_1"], c["omega_7"], c["omega_c"]
    roots = np.roots([1 / (w1 ** 2 * w7), 1 / w1 ** 2, 1 / w7 + 1 / wc, 1])
    wa = -roots[np.abs(roots.imag) < 1e-9 * np.abs(roots)].real[0]
    wb = np.sqrt(w7 * w1 ** 2 / wa)                                    # Eq. (37)
    zb = wb * wa / 2 * (1 / w1 ** 2 - 1 / wb ** 2)                     # Eq. (38)
    assert 1 / wa + 2 * zb / wb == pytest.approx(1 / w7 + 1 / wc, rel=1e-9)  # Eq. (39)


def test_numeric_is_vectorised(table3):
    b = ValveParameters.batch(d_r2=np.array([0.6e-3, 0.8e-3, 1.6e-3]))
    flows = np.array([30, 90, 150]) / 60e3
    cb = coefficients(b, flow=flows)
    for i in range(3):
        ci = coefficients(b[i], flow=float(flows[i]))
        for k in ("K_A", "G_r", "omega_a", "omega_c", "zeta_1", "f_1"):
            assert cb[k][i] == pytest.approx(ci[k], rel=1e-13)


def test_coefficients_against_hand_formulas(table3):
    """Independent route: Table 2 values from the plain formulas at the operating point."""
    op = operating_point(table3)
    c = coefficients(table3)
    p = table3
    K_m1 = p.k_1 + c["K_D"] * op.p_s
    assert c["K_m1"] == pytest.approx(K_m1, rel=1e-14)
    assert c["omega_1"] == pytest.approx(np.sqrt(K_m1 / p.m_1), rel=1e-14)
    assert c["omega_7"] == pytest.approx(p.E * p.G_r / p.V_B, rel=1e-14)
    assert c["omega_c"] == pytest.approx(p.G_r * K_m1 / p.A_1 ** 2, rel=1e-14)        # Eq. (33)
    assert c["omega_a"] == pytest.approx(p.E * p.G_r * (c["K_C"] + c["K_E"]) /
                                         (p.V_B * (p.G_r + c["K_C"] + c["K_E"])), rel=1e-14)  # Eq. (30)
    f_1 = p.mu * p.A_m / p.delta_1 + p.C_d1 * np.pi * p.d_1 * p.l_1 * np.sin(p.alpha) * np.sqrt(2 * p.rho * op.p_s)
    assert c["f_1"] == pytest.approx(f_1, rel=1e-14)                                   # Eqs. (10)-(12)
    # K_C from the flow through R1 at the operating point: Q_r1 / (2 (p_s - p_c))
    assert c["K_C"] == pytest.approx(op.Q_r1 / (2 * (op.p_s - op.p_c)), rel=1e-12)
    assert c["K_E"] == pytest.approx(op.Q_x / (2 * op.p_c), rel=1e-12)


def test_table2_exports():
    c = coefficients()
    md = symbolic.table2_markdown(c.to_dict())
    tex = symbolic.table2_latex(c.to_dict())
    for k in ("omega_1", "omega_7", "omega_a", "omega_c", "omega_h1", "zeta_2", "K_h1"):
        assert f"`{k}`" in md
    assert tex.startswith("\\begin{tabular}") and tex.count("\\\\") >= 20
    assert "4400.5" in md  # omega_1 at Table 3 [rad/s], regression


# -- the generated module: the run-time face of the symbolic layer ------------------------------

def test_generated_module_is_regenerated_from_the_expressions():
    """reliefvalve_lti/generated_expressions.py is exactly what the symbolic layer generates now
    (if this fails: python -m reliefvalve_lti.symbolic --write)."""
    import reliefvalve_lti.generated_expressions as gen
    with open(gen.__file__, encoding="utf-8") as fh:
        committed = fh.read()
    assert committed == symbolic.generated_source()
    assert symbolic._main(["--check"]) == 0


@pytest.mark.parametrize("group", list(symbolic.numeric_groups()))
def test_generated_functions_equal_lambdify_bit_for_bit(group, table3):
    """Each generated function gives the numbers of symbolic.numeric on its expressions, exactly,
    for Table 3 at 90 L/min and for a batch of designs at several flows."""
    from reliefvalve_lti import generated_expressions as gen
    exprs, _ = symbolic.numeric_groups()[group]
    batch = ValveParameters.batch(d_r2=np.array([0.5e-3, 0.8e-3, 1.6e-3]), V_B=np.array([1e-6, 1.905e-6, 3e-6]))
    for params, flow in ((table3, 90 / 60e3), (batch, np.array([30, 90, 150]) / 60e3)):
        op = operating_point(params, flow)
        new = gen.evaluate(group, params, op)
        old = symbolic.numeric(exprs, params, op)
        assert len(new) == len(old) == len(exprs)
        for a, b in zip(new, old):
            np.testing.assert_array_equal(a, b)


def test_generated_layouts_match_the_symbolic_model():
    """Names, units and layouts written into the generated module agree with the sympy layer
    and with the loop order of the loops module."""
    from reliefvalve_lti import generated_expressions as gen
    from reliefvalve_lti.loops import LOOP_NAMES
    assert gen.COEFFICIENT_NAMES == tuple(symbolic.coefficient_expressions())
    assert gen.TABLE2_UNITS == {k: e.unit for k, e in symbolic.table2_entries().items()}
    assert tuple(gen.LOOP_INDEX) == LOOP_NAMES
    assert gen.PARAMETER_ARGUMENTS == tuple(str(s) for s in symbolic.PARAM_SYMBOLS)
    for model, n_states in (("original", 7), ("contrast", 6)):
        n, a_entries, b_entries, c_rows = gen.STATE_MATRIX_LAYOUT[model]
        A, B, C, _ = symbolic.state_matrices(model)
        assert n == n_states == A.shape[0]
        assert a_entries == tuple((i, j) for i in range(n) for j in range(n) if A[i, j] != 0)
        assert b_entries == ((0, 0),)  # the flow enters chamber A only, Eq. (23)
        assert np.array_equal(np.array(c_rows), np.array(C.tolist(), dtype=float))
