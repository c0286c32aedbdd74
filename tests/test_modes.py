"""Modes with names: participation factors of the coupled linear model (reliefvalve_lti.modes)."""
import numpy as np
import pytest

import reliefvalve_lti as rv
from reliefvalve_lti.linear_model import state_matrices, poles
from reliefvalve_lti.modes import modes, participation_factors, PARTS
from reliefvalve_lti.steady_state import operating_point, set_cracking_pressure
from reliefvalve_lti.units import from_lpm

LPM = from_lpm(1.0)


def small_valve():
    """Seats d_1, d_2 and volumes V_A, V_B, V_C of Table 3 halved, rated 40 L/min, pilot set
    to 16 MPa (the valve of examples/small_valve.toml)."""
    t = rv.ValveParameters()
    p = t.replace(d_1=t.d_1 / 2, d_2=t.d_2 / 2, V_A=t.V_A / 2, V_B=t.V_B / 2, V_C=t.V_C / 2,
                  rated_flow="40 L/min")
    return set_cracking_pressure(p, pressure="16 MPa")


@pytest.mark.parametrize("model", ["original", "contrast"])
def test_participation_factors_sum_to_one_per_mode(model):
    """sum_k p_ki = w_i v_i = 1 for every mode (complex factors, before any normalisation)."""
    m = modes(model=model)
    col = m.participation.sum(axis=0)
    assert np.allclose(col, 1.0, rtol=0, atol=1e-10)
    assert np.allclose(m.share.sum(axis=0), 1.0, atol=1e-12)


def test_participation_is_the_eigenvalue_sensitivity_to_the_diagonal():
    """Independent route: p_ki = d lambda_i / d a_kk (Perez-Arriaga et al. 1982), by finite
    differences with a step of 0.1 rad/s on each diagonal entry of the Table 3 matrix."""
    A = state_matrices(None, flow=90 * LPM).A
    lam, P = participation_factors(A)
    for k in range(A.shape[0]):
        h = 0.1
        Ap, Am = A.copy(), A.copy()
        Ap[k, k] += h
        Am[k, k] -= h
        lp, _ = participation_factors(Ap)
        lm, _ = participation_factors(Am)
        sens = (lp - lm) / (2 * h)
        assert np.max(np.abs(sens - P[k, :])) < 1e-6, (k, sens, P[k, :])


def test_poles_are_those_of_linear_model_in_the_same_order():
    for model in ("original", "contrast"):
        m = modes(model=model)
        ref = poles(None, flow=90 * LPM, model=model)
        assert np.allclose(m.poles, ref, rtol=1e-10)


def test_names_at_table3_make_physical_sense():
    """Table 3, 90 L/min (original valve): the slow pair is the pressure-regulation mode
    (chamber A and the main poppet), the least damped pair is the pilot poppet (zeta = 0.108,
    5616 rad/s), the fast pair is the main poppet on the hydraulic spring of chamber B
    (close to omega_h1 = sqrt(K_h1/m_1) = 18213 rad/s of the reconstructed Table 2), and the
    fastest real pole is chamber C."""
    m = modes()
    assert m.names == ["main poppet + chamber A"] * 2 + ["pilot poppet"] * 2 + \
        ["main poppet + R2 with chamber B"] * 2 + ["chamber C"]
    ps = m.part_share
    assert ps["chamber A"][0] == pytest.approx(0.485, abs=0.005)
    assert ps["main poppet"][0] == pytest.approx(0.488, abs=0.005)
    assert ps["pilot poppet"][2] == pytest.approx(0.883, abs=0.005)
    assert ps["chamber C"][6] == pytest.approx(0.835, abs=0.005)
    c = rv.coefficients(None, flow=90 * LPM)
    assert abs(m.poles[4]) == pytest.approx(c["omega_h1"], rel=0.05)
    i = m.least_damped()
    assert i in (2, 3) and m.damping_ratio[i] == pytest.approx(0.1076, abs=5e-4)
    assert m.verdict().startswith("stable: every pole in the left half-plane; least damping ratio 0.108 (pilot poppet")


def test_contrast_valve_has_no_chamber_b():
    m = modes(model="contrast")
    assert "R2 with chamber B" not in m.part_share
    assert m.names[4] == "main poppet + chamber C"      # without R2 the main poppet works on B+C merged


def test_slow_real_pole_is_chamber_a_drained_through_the_valve():
    """Small valve at 40 L/min: the slowest pole is real and chamber A's (share > 0.9); its value
    is close to the chamber's capacitance V_A/E discharged through the static conductance of the
    valve, -E / (V_A dp_s/dQ) (dp_s/dQ from the static Eqs. 1-7 by central differences)."""
    p = small_valve()
    m = modes(p)
    assert m.names[0] == "chamber A" and abs(m.poles[0].imag) == 0.0
    assert m.part_share["chamber A"][0] > 0.9
    q, h = p.rated_flow, p.rated_flow * 1e-6
    dps_dq = (operating_point(p, q + h).p_s - operating_point(p, q - h).p_s) / (2 * h)
    assert m.poles[0].real == pytest.approx(-p.E / (p.V_A * dps_dq), rel=0.05)
    assert m.poles[0].real == pytest.approx(-87.70, abs=0.05)       # regression value
    # omega_3 = E (K_A + K_C)/V_A (reconstructed Table 2) is chamber A's open-loop break, far below
    c = rv.coefficients(p, flow=q)
    assert c["omega_3"] < 0.2 * abs(m.poles[0])


def test_batched_modes_match_single_designs():
    d = np.array([0.5e-3, 0.8e-3, 1.6e-3])
    mb = modes(rv.ValveParameters.batch(d_r2=d), flow=90 * LPM)
    assert mb.poles.shape == (3, 7) and mb.participation.shape == (3, 7, 7)
    for k, dk in enumerate(d):
        ms = modes(rv.ValveParameters().replace(d_r2=dk))
        assert np.allclose(mb.poles[k], ms.poles, rtol=1e-12)
        assert mb.names[k] == ms.names
    assert mb.stable.tolist() == [bool(modes(rv.ValveParameters().replace(d_r2=dk)).stable) for dk in d]
    with pytest.raises(ValueError, match="takes one model"):
        mb.verdict()


def test_unstable_verdict_names_the_mode():
    """The small valve with its pilot seat kept at 3 mm (pilot again set to 16 MPa) is unstable
    at 40 L/min: a pilot poppet pair at +926 +/- 8888j rad/s; the verdict says so and names it."""
    p = set_cracking_pressure(small_valve().replace(d_2="3 mm"), pressure="16 MPa")
    m = modes(p)
    assert not bool(m.stable)
    i = m.least_damped()
    assert m.names[i] == "pilot poppet" and m.poles[i].real == pytest.approx(926.2, abs=0.5)
    assert m.damping_ratio[i] == pytest.approx(-0.104, abs=5e-4)
    assert m.verdict() == ("UNSTABLE: 2 pole(s) in the closed right half-plane; least damping ratio -0.104 "
                           "(pilot poppet, 8936 rad/s = 1415 Hz)")


def test_to_list_for_json():
    rows = modes().to_list()
    assert len(rows) == 7 and set(rows[0]) == {"pole", "name", "damping_ratio", "natural_frequency", "participation"}
    assert rows[2]["name"] == "pilot poppet" and rows[2]["damping_ratio"] == pytest.approx(0.1076, abs=5e-4)
    assert sum(rows[0]["participation"].values()) == pytest.approx(1.0, abs=1e-12)
    assert set(rows[0]["participation"]) == {s for states in PARTS.values() for s in states}
