"""Exact loops (Eqs. 28, 31, 32, 34), approximate forms (Eqs. 29-30, 35, 45, 49), their errors and
the text's assumptions."""
import numpy as np
import pytest
import control

from reliefvalve_lti import ValveParameters, coefficients, operating_point, ReliefValveError, MainStageClosedError
from reliefvalve_lti.lti import frequency_response as freqresp
from reliefvalve_lti.loops import (LOOP_NAMES, loop_coefficients, loop_transfer_functions, approximate_loops,
                                   approximation_errors, assumption_checks, bode_data)


@pytest.fixture(scope="module")
def c():
    return coefficients()


@pytest.fixture(scope="module")
def op():
    return operating_point()


def test_loops_are_transfer_functions_with_monic_denominators():
    L = loop_transfer_functions()
    assert list(L) == list(LOOP_NAMES)
    for name, tf in L.items():
        assert isinstance(tf, control.TransferFunction)
        assert tf.den[0][0][0] == pytest.approx(1.0)
        assert np.all(tf.poles().real < 0), name                 # every open loop is stable
    orders = {n: (len(t.num[0][0]) - 1, len(t.den[0][0]) - 1) for n, t in L.items()}
    assert orders == {"pilot-original": (2, 4), "pilot-contrast": (1, 3), "main-original": (2, 4),
                      "main-contrast": (1, 3)}


def test_dc_gains_from_table2(c, op):
    """At s = 0 Eqs. (28) and (32) reduce to their printed static gains (independent of the loop
    polynomials): K_F (A_2 - K_G x_x)/(K_m2 (K_C + K_E)) and K_B (A_1 - K_D y_x)/(K_m1 (K_A + K_C))."""
    p = ValveParameters()
    L = loop_transfer_functions()
    g_pilot = c["K_F"] * (p.A_2 - c["K_G"] * op.x) / (c["K_m2"] * (c["K_C"] + c["K_E"]))
    g_main = c["K_B"] * (p.A_1 - c["K_D"] * op.y) / (c["K_m1"] * (c["K_A"] + c["K_C"]))
    for n in ("pilot-original", "pilot-contrast"):
        assert float(L[n].dcgain()) == pytest.approx(g_pilot, rel=1e-10)
    for n in ("main-original", "main-contrast"):
        assert float(L[n].dcgain()) == pytest.approx(g_main, rel=1e-10)


def test_zeros_are_the_printed_break_frequencies(c):
    """Numerator factors (s/omega_6 + 1)(s/omega_7 + 1) of Eq. (28) and (s/omega_5 + 1)(s/omega_7 + 1) of Eq. (32)."""
    L = loop_transfer_functions()
    np.testing.assert_allclose(np.sort(-L["pilot-original"].zeros().real), sorted([c["omega_6"], c["omega_7"]]), rtol=1e-9)
    np.testing.assert_allclose(-L["pilot-contrast"].zeros().real, [c["omega_6"]], rtol=1e-9)
    np.testing.assert_allclose(np.sort(-L["main-original"].zeros().real), sorted([c["omega_5"], c["omega_7"]]), rtol=1e-9)
    np.testing.assert_allclose(-L["main-contrast"].zeros().real, [c["omega_5"]], rtol=1e-9)
    # the chamber-A pole omega_3 is a pole of both main loops (Eq. 32, 34)
    for n in ("main-original", "main-contrast"):
        assert np.min(np.abs(L[n].poles() + c["omega_3"])) < 1e-9 * c["omega_3"]


def test_loop_coefficients_vectorised():
    d = np.array([0.4e-3, 0.8e-3, 1.5e-3])
    batch = ValveParameters.batch(d_r2=d)
    co = loop_coefficients(batch)
    for i, di in enumerate(d):
        single = loop_coefficients(ValveParameters().replace(d_r2=di))
        for name in LOOP_NAMES:
            np.testing.assert_allclose(co[name][0][i], single[name][0], rtol=1e-12)
            np.testing.assert_allclose(co[name][1][i], single[name][1], rtol=1e-12)
    with pytest.raises(ReliefValveError, match="batches"):
        loop_transfer_functions(batch)


def test_eq30_omega_a_equals_the_derivation_step(c):
    """Eq. (30) is the last step of the derivation of Eq. (29): omega_a = 1/(V_B/(E G_r) + V_B/(E (K_C + K_E)))."""
    p = ValveParameters()
    step = 1 / (p.V_B / (p.E * c["G_r"]) + p.V_B / (p.E * (c["K_C"] + c["K_E"])))
    assert c["omega_a"] == pytest.approx(step, rel=1e-12)
    L29 = approximate_loops()["eq29"]
    assert np.min(np.abs(L29.poles() + c["omega_a"])) < 1e-9 * c["omega_a"]


def test_approximate_forms_equal_their_printed_factors(c, op):
    """Each approximate form evaluated from its printed factors at a few frequencies."""
    p = ValveParameters()
    A = approximate_loops()
    s = 1j * np.array([10.0, 3e3, 2e4])
    K_main = c["K_B"] * (p.A_1 - c["K_D"] * op.y) / ((c["K_A"] + c["K_C"]) * c["K_m1"])
    K_pilot = c["K_F"] * (p.A_2 - c["K_G"] * op.x) / (c["K_m2"] * (c["K_C"] + c["K_E"]))
    f = lambda w: s / w + 1  # noqa: E731
    q2 = s ** 2 / c["omega_2"] ** 2 + 2 * c["zeta_2"] * s / c["omega_2"] + 1
    eq29 = K_pilot * f(c["omega_6"]) * f(c["omega_7"]) / (f(c["omega_a"]) * q2)                           # Eq. (29)
    eq45 = K_main * f(c["omega_5"]) / (f(c["omega_3"]) * (s ** 2 / c["omega_1"] ** 2 + s / c["omega_c"] + 1))  # Eq. (45)
    eq49 = K_main * f(c["omega_5"]) * f(c["omega_7"]) / (f(c["omega_3"]) * (s ** 2 / c["omega_h1"] ** 2 + s / c["omega_7"] + 1)
                                                        * f(c["omega_c"]))                                 # Eq. (49)
    cubic = s ** 3 / (c["omega_1"] ** 2 * c["omega_7"]) + s ** 2 / c["omega_1"] ** 2 + s / c["omega_7"] + s / c["omega_c"] + 1
    eq35 = K_main * f(c["omega_5"]) * f(c["omega_7"]) / (f(c["omega_3"]) * cubic)                         # Eq. (35)
    for key, ref in (("eq29", eq29), ("eq45", eq45), ("eq49", eq49), ("eq35", eq35)):
        np.testing.assert_allclose(freqresp(A[key], s.imag), ref, rtol=1e-10, err_msg=key)


def test_approximation_errors_are_measured(op):
    L = loop_transfer_functions()
    A = approximate_loops()
    errs = approximation_errors()
    assert set(errs) == {"eq29", "eq35", "eq45", "eq49"}
    rng = np.random.default_rng(3)
    for key, e in errs.items():
        ex = L[e.exact]
        # the reported maximum is the value at the reported frequency ...
        v = 20 * np.log10(abs(freqresp(A[key], [e.omega_max_db])[0] / freqresp(ex, [e.omega_max_db])[0]))
        assert abs(v) == pytest.approx(e.max_db, rel=1e-9)
        # ... and nothing on an independent random grid exceeds it noticeably
        w = 10 ** rng.uniform(0, 6, 4000)
        r = freqresp(A[key], w) / freqresp(ex, w)
        assert np.max(np.abs(20 * np.log10(np.abs(r)))) <= e.max_db * (1 + 1e-3) + 1e-9
        assert np.max(np.abs(np.degrees(np.angle(r)))) <= e.max_deg * (1 + 1e-3) + 1e-9


def test_eq35_error_vanishes_when_zeta1_does():
    """The only approximation in Eq. (35) is zeta_1 = 0: with f_1 made ~1e3 times smaller the error
    all but disappears, at Table 3 it does not (8 dB)."""
    e3 = approximation_errors(keys=["eq35"])["eq35"]
    assert e3.max_db > 5
    p = ValveParameters().replace(A_m=1e-9, l_1=1e-5)
    assert float(coefficients(p)["zeta_1"]) < 1e-3
    e = approximation_errors(p, keys=["eq35"])["eq35"]
    assert e.max_db < 0.02 and e.max_deg < 0.1


def test_condition_I_factorisation_is_accurate_against_eq35():
    """Deep in Condition I Eq. (45) reproduces the Eq. (35) form; its error against the exact loop
    comes from the neglected zeta_1."""
    p = ValveParameters().replace(d_r2="1.6 mm")
    e = approximation_errors(p, band=(1, 4.5e4), keys=["eq45"], reference="eq35")["eq45"]
    assert e.exact == "eq35" and e.max_db < 0.05 and e.max_deg < 0.5
    assert approximation_errors(p, band=(1, 4.5e4), keys=["eq45"])["eq45"].max_db > 10
    with pytest.raises(ReliefValveError, match="eq35"):
        approximation_errors(keys=["eq29"], reference="eq35")
    with pytest.raises(ReliefValveError, match="band"):
        approximation_errors(band=(10, 1))


def test_assumption_checks(c):
    p = ValveParameters()
    ch = assumption_checks()
    assert set(ch) == {"VB_VC", "w4_w7", "Kh1_Km1", "w7_high", "zeta1"}
    assert ch["VB_VC"].value == pytest.approx(1.905 / 0.388, rel=1e-12)            # Table 3
    assert ch["w4_w7"].value == pytest.approx((c["K_C"] + c["K_E"]) * p.V_B / (p.V_C * c["G_r"]), rel=1e-10)
    # K_h1/K_m1 = omega_7/omega_c identically (the identity behind Eqs. 40-42)
    assert ch["Kh1_Km1"].value == pytest.approx(c["omega_7"] / c["omega_c"], rel=1e-12)
    assert ch["zeta1"].value == pytest.approx((1 / c["omega_7"] + 1 / c["omega_c"]) / (2 * c["zeta_1"] / c["omega_1"]),
                                              rel=1e-12)
    holds = {k: v.holds for k, v in ch.items()}
    assert holds == {"VB_VC": False, "w4_w7": False, "Kh1_Km1": True, "w7_high": True, "zeta1": False}
    assert assumption_checks(factor=4).get("VB_VC").holds


def test_main_stage_closed_raises():
    with pytest.raises(MainStageClosedError, match="main poppet is seated"):
        loop_transfer_functions(flow=0.5e-3 / 60)


def test_bode_data(tmp_path):
    L = loop_transfer_functions()
    w = np.logspace(0, 6, 400)
    bd = bode_data({k: L[k] for k in ("main-original", "main-contrast")}, w)
    mag, ph = bd.magnitude_db, bd.phase_deg
    for k in ("main-original", "main-contrast"):
        m, phase, _ = control.frequency_response(L[k], w)
        np.testing.assert_allclose(mag[k], 20 * np.log10(m), rtol=1e-10)
        diff = np.mod(ph[k] - np.degrees(phase) + 180, 360) - 180        # equal modulo 360 ...
        assert np.max(np.abs(diff)) < 1e-8
        assert np.max(np.abs(np.diff(ph[k]))) < 30                        # ... and continuous (unwrapped)
        assert -180 < ph[k][0] <= 180
    text = bd.to_csv(tmp_path / "bode.csv")
    assert (tmp_path / "bode.csv").read_text() == text == bd.to_csv()        # path=None returns the same text
    rows = text.splitlines()
    assert rows[0].split(",") == ["omega_rad_s", "main-original magnitude_dB", "main-original phase_deg",
                                  "main-contrast magnitude_dB", "main-contrast phase_deg"]
    table = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    np.testing.assert_allclose(table[:, 0], w, rtol=1e-12)
    np.testing.assert_allclose(table[:, 1], mag["main-original"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(table[:, 4], ph["main-contrast"], rtol=1e-9, atol=1e-9)
    d = bd.to_dict()
    np.testing.assert_allclose(d["magnitude_db"]["main-contrast"], mag["main-contrast"], rtol=0)
    # every response is python-control's FrequencyResponseData on the same grid
    for k in ("main-original", "main-contrast"):
        assert isinstance(bd.frd[k], control.FrequencyResponseData)
        np.testing.assert_array_equal(bd.response[k], freqresp(L[k], w))
    np.testing.assert_array_equal(bd.omega, w)


def test_bode_data_first_order_and_plot():
    """1/(s/100 + 1): -3.01 dB and -45 deg at 100 rad/s (textbook); the plot draws those numbers."""
    bd = bode_data({"lag": control.tf([1.0], [0.01, 1.0])}, [1.0, 100.0, 1e4], title="lag")
    assert bd.magnitude_db["lag"][1] == pytest.approx(-10 * np.log10(2), rel=1e-12)
    assert bd.phase_deg["lag"][1] == pytest.approx(-45.0, abs=1e-12)
    drawn = bd.plot()
    l_mag, l_ph = drawn["lag"]
    np.testing.assert_allclose(l_mag.get_ydata(), bd.magnitude_db["lag"], rtol=0)
    np.testing.assert_allclose(l_ph.get_ydata(), bd.phase_deg["lag"], rtol=0)
    with pytest.raises(ReliefValveError, match="increasing"):
        bode_data({"lag": control.tf([1.0], [0.01, 1.0])}, [10.0, 1.0])
