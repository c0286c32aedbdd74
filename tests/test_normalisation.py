"""Normalisation analysis, Eqs. (35)-(49): exact roots, Eqs. (40)-(41), Conditions I / II."""
import numpy as np
import pytest
import sympy as sp

from reliefvalve_lti import ValveParameters, coefficients, ReliefValveError
from reliefvalve_lti.loops import loop_coefficients
from reliefvalve_lti.normalisation import (normalisation_roots, normalised_roots, eq40, eq41, symbolic_check,
                                           condition_errors, condition_thresholds, classify, dr2_ranges,
                                           dr2_for_ratio, normalisation_curves)
from reliefvalve_lti.paper_values import CONDITION_I_PRINTED
from reliefvalve_lti.symbolic import normalisation_equations


@pytest.fixture(scope="module")
def c():
    return coefficients()


@pytest.fixture(scope="module")
def roots():
    return normalisation_roots()


def test_symbolic_eq40_eq41_follow_from_eq37_39():
    """Eqs. (40) and (41) follow from Eqs. (37)-(39) with omega_10 = omega_c, omega_h1 = sqrt(K_h1/m_1)."""
    res = symbolic_check()
    assert res["eq40"] and res["eq41"] and res["omega_beta_relation"]


def test_symbolic_independent_route():
    """Independently: with omega_7 = K omega_c and omega_10 = omega_c, any (r, X) on Eq. (40) gives an
    omega_beta, zeta_beta that satisfy Eqs. (37)-(39) identically."""
    ne = normalisation_equations()
    wa, wb, zb, w1, w7, wc, K, r, qb = ne["symbols"]
    X = ne["eq40_squared"]                           # (omega_c/omega_1)^2 on Eq. (40)
    subs = {wa: r * wc, w7: K * wc, w1: wc / sp.sqrt(X)}
    wb_val = sp.sqrt((w7 * w1 ** 2 / wa).subs(subs))                      # from Eq. (37)
    zb_val = (wa * wb / 2 * (1 / w1 ** 2 - 1 / wb ** 2)).subs(subs).subs(wb, wb_val)   # from Eq. (38)
    e39 = (ne["eq39"].lhs - ne["eq39"].rhs).subs(subs).subs({zb: zb_val, wb: wb_val})
    assert sp.simplify(e39) == 0
    # and omega_h1^2 = K_h1/m_1 is K omega_1^2 with K = K_h1/K_m1 (the square root the text omits)
    from reliefvalve_lti.symbolic import table2
    t2 = table2()
    assert sp.simplify(t2["omega_h1"] ** 2 - t2["K_h1"] / t2["K_m1"] * t2["omega_1"] ** 2) == 0
    assert sp.simplify(t2["omega_7"] / t2["omega_c"] - t2["K_h1"] / t2["K_m1"]) == 0
    assert sp.simplify(t2["omega_10"] - t2["omega_c"]) == 0


def test_exact_roots_satisfy_eqs_37_39(roots):
    a, b, z = roots.omega_alpha, roots.omega_beta, roots.zeta_beta
    w1, w7, wc = roots.omega_1, roots.omega_7, roots.omega_c
    assert a * b ** 2 == pytest.approx(w7 * w1 ** 2, rel=1e-10)                          # Eq. (37)
    assert 2 * z / (b * a) + 1 / b ** 2 == pytest.approx(1 / w1 ** 2, rel=1e-10)          # Eq. (38)
    assert 1 / a + 2 * z / b == pytest.approx(1 / w7 + 1 / wc, rel=1e-10)                 # Eq. (39)
    # and they are roots of the cubic of Eq. (35)
    cubic = [1 / (w1 ** 2 * w7), 1 / w1 ** 2, 1 / w7 + 1 / wc, 1.0]
    for r in roots.roots:
        assert abs(np.polyval(cubic, r)) < 1e-10
    np.testing.assert_allclose(np.sort_complex(roots.roots), np.sort_complex(np.roots(cubic)), rtol=1e-10)


def test_full_denominator_roots_from_the_loop(roots):
    """With zeta_1 the factors are those of the exact denominator of Eq. (32): its roots are omega_3 and
    the roots of q1 (s/omega_7 + 1) + s/omega_c (independent route through the loop polynomials)."""
    full = normalisation_roots(include_zeta1=True)
    den = loop_coefficients()["main-original"][1]
    r = np.roots(den)
    c = coefficients()
    r = r[np.argsort(np.abs(r + c["omega_3"]))][1:]          # drop the chamber-A pole
    np.testing.assert_allclose(np.sort_complex(r), np.sort_complex(full.roots), rtol=1e-8)
    assert full.zeta_beta > roots.zeta_beta


def test_vectorised_over_batch():
    d = np.array([0.3e-3, 0.52e-3, 0.8e-3, 1.6e-3])
    b = normalisation_roots(ValveParameters.batch(d_r2=d))
    for i, di in enumerate(d):
        s = normalisation_roots(ValveParameters().replace(d_r2=di))
        assert b.omega_alpha[i] == pytest.approx(s.omega_alpha, rel=1e-10)
        assert b.omega_beta[i] == pytest.approx(s.omega_beta, rel=1e-10)
        assert b.zeta_beta[i] == pytest.approx(s.zeta_beta, rel=1e-10)
        assert bool(b.oscillatory[i]) == bool(s.oscillatory)
    assert list(b.oscillatory) == [True, False, True, True]     # 0.52 mm: three real roots


def test_ratios_at_table3(c, roots):
    p = ValveParameters()
    assert roots.ratio == pytest.approx(c["G_r"] * c["K_m1"] / p.A_1 ** 2 / np.sqrt(c["K_m1"] / p.m_1), rel=1e-12)
    assert roots.K == pytest.approx(p.E * p.A_1 ** 2 / p.V_B / c["K_m1"], rel=1e-12)


def test_exact_roots_lie_on_the_normalisation_curves(roots):
    K = roots.K
    assert eq40(roots.omega_alpha / roots.omega_c, K) == pytest.approx(roots.ratio, rel=1e-9)   # Eq. (40)
    assert eq41(roots.omega_beta / roots.omega_h1, K) == pytest.approx(roots.ratio, rel=1e-9)   # Eq. (41)
    curves = normalisation_curves()
    for i, R in enumerate(curves.exact_ratio):
        for r, q in zip(curves.exact_r[i], curves.exact_q[i]):
            if np.isfinite(r):
                assert eq40(r, K) == pytest.approx(R, rel=1e-7)
                assert eq41(q, K) == pytest.approx(R, rel=1e-7)
    assert np.isnan(eq40(0.5 * K / (K + 1), K)) and np.isnan(eq41(2.0, K))     # outside the domains


def test_limits_of_the_exact_roots():
    K = 17.13
    a, b, z, osc, _ = normalised_roots(np.array([1e-4, 1e4]), K)
    assert a[0] / 1e-4 == pytest.approx(K / (K + 1), rel=1e-3)           # omega_alpha -> omega_c K/(K+1)
    assert b[0] / np.sqrt(K) == pytest.approx(np.sqrt((K + 1) / K), rel=1e-3)
    assert z[0] < 1e-3                                                   # zeta_beta -> 0, not Eq. (48)
    assert a[1] / (K * 1e4) == pytest.approx(1, rel=1e-6) and b[1] == pytest.approx(1, rel=1e-6)  # Condition I


def test_table3_classification(roots):
    cl = classify()
    assert cl.condition == "I"
    assert cl.printed == ["I", "II"]                   # the printed conditions overlap
    th = cl.thresholds
    assert th.printed_II_max == pytest.approx(2 * np.sqrt(roots.K))
    assert th.printed_I_min == CONDITION_I_PRINTED
    assert th.printed_overlap == (0.5, th.printed_II_max)
    assert th.condition_II_max < th.condition_I_min      # the exact ranges do not overlap
    import json
    json.dumps(cl.to_dict())


@pytest.fixture(scope="module")
def thresholds(roots):
    return condition_thresholds(roots.K)


def _max_err(R, K, which):
    e = condition_errors(np.array([R]), K)[which]
    keys = ("omega_alpha", "omega_beta", "zeta_beta") if which == "I" else ("omega_alpha", "omega_beta")
    return max(abs(float(e[k][0])) for k in keys)


def test_thresholds_are_where_the_approximations_reach_the_tolerance(roots, thresholds):
    K, th = roots.K, thresholds
    assert _max_err(th.condition_I_min * (1 + 1e-6), K, "I") <= 0.1 < _max_err(th.condition_I_min * (1 - 1e-4), K, "I")
    assert _max_err(th.condition_II_max * (1 - 1e-6), K, "II") <= 0.1 < _max_err(th.condition_II_max * (1 + 1e-4), K, "II")
    # everything above / below holds on a grid
    for R in np.geomspace(th.condition_I_min * 1.001, 1e3, 200):
        assert _max_err(R, K, "I") <= 0.1
    for R in np.geomspace(1e-3, th.condition_II_max * 0.999, 200):
        assert _max_err(R, K, "II") <= 0.1
    lo, hi = th.three_real_roots
    assert lo > th.condition_II_max and hi < th.condition_I_min and lo < CONDITION_I_PRINTED < hi
    _, _, _, osc, r = normalised_roots(np.array([lo * 1.001, 0.5 * (lo + hi), hi * 0.999, lo * 0.99, hi * 1.01]), K)
    assert list(osc) == [False, False, False, True, True]
    assert np.all(np.abs(r[:3].imag) < 1e-9)


def test_eq48_holds_only_in_a_narrow_window(roots, thresholds):
    iv = thresholds.eq48_intervals
    assert len(iv) == 1
    a, b = iv[0]
    assert b / a < 1.2
    mid = np.sqrt(a * b)
    assert abs(condition_errors(np.array([mid]), roots.K)["II"]["zeta_beta"][0]) <= 0.1
    assert abs(condition_errors(np.array([0.05]), roots.K)["II"]["zeta_beta"][0]) > 1


def test_dr2_ranges_classify_consistently():
    r = dr2_ranges()
    base = ValveParameters()
    assert classify(base.replace(d_r2=r.condition_I_min * 1.001)).condition == "I"
    assert classify(base.replace(d_r2=r.condition_I_min * 0.999)).condition != "I"
    assert classify(base.replace(d_r2=r.condition_II_max * 0.999)).condition == "II"
    assert classify(base.replace(d_r2=r.condition_II_max * 1.001)).condition != "II"
    # omega_c/omega_1 scales with d_r2^4 (the operating point does not depend on d_r2)
    th = r.thresholds
    assert r.condition_I_min == pytest.approx(0.8e-3 * (th.condition_I_min / normalisation_roots().ratio) ** 0.25,
                                              rel=1e-9)
    assert r.printed_I_min < r.condition_I_min
    lo, hi = r.three_real_roots
    assert r.condition_II_max < lo < hi < r.condition_I_min


def test_bad_input():
    with pytest.raises(ReliefValveError, match="one parameter set"):
        classify(ValveParameters.batch(d_r2=np.array([1e-3, 2e-3])))
    with pytest.raises(ReliefValveError, match="K_h1/K_m1"):
        condition_thresholds(-1.0)


def test_dr2_for_ratio_inverts_the_ratio():
    """omega_c/omega_1 at the returned diameters equals the targets (each at its own operating point);
    Table 3's own ratio gives back its d_r2 = 0.8 mm; out-of-bracket targets give NaN."""
    targets = np.array([0.05, 0.5, float(normalisation_roots().ratio), 20.0])
    d = dr2_for_ratio(ratio=targets)
    assert d[2] == pytest.approx(0.8e-3, rel=1e-9)                       # Table 3
    for di, t in zip(d, targets):
        assert float(normalisation_roots(ValveParameters().replace(d_r2=float(di))).ratio) == pytest.approx(t, rel=1e-9)
    assert np.isnan(dr2_for_ratio(ratio=[1e9, -1.0])).all()
    r = dr2_ranges()
    assert dr2_for_ratio(ratio=r.thresholds.condition_I_min)[0] == r.condition_I_min


@pytest.mark.parametrize("which, eq", [("alpha", eq40), ("beta", eq41)])
def test_normalisation_curves_plot_which(which, eq):
    """One plot method: which="alpha" draws Eq. (40) (Fig. 9), which="beta" Eq. (41) (Fig. 10)."""
    import matplotlib.pyplot as plt
    curves = normalisation_curves(n=50)
    drawn = curves.plot(which=which)
    x, y = drawn["curve"].get_xdata(), drawn["curve"].get_ydata()
    ok = np.isfinite(y)
    np.testing.assert_allclose(y[ok], eq(x[ok], curves.K), rtol=1e-12)
    np.testing.assert_array_equal(x, curves.r if which == "alpha" else curves.q)
    plt.close(drawn["curve"].figure)
    with pytest.raises(ReliefValveError, match="which"):
        curves.plot(which="gamma")
