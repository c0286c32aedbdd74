"""Steady state, Eqs. (1)-(7): Table 4, regimes, robustness."""
import warnings

import numpy as np
import pytest

from reliefvalve_lti import (ValveParameters, operating_point, cracking_pressures, static_characteristic,
                             SmallOpeningWarning, RATED_FLOW)
from reliefvalve_lti.errors import OperatingPointError, MainStageClosedError
from reliefvalve_lti.paper_values import TABLE4, TABLE4_ROUNDING
from reliefvalve_lti.steady_state import static_residuals, flow_force_coefficients

LPM = 1 / 60e3


def _residuals(p, op):
    r = static_residuals(p, op.flow, p_s=op.p_s, p_c=op.p_c, x=op.x, y=op.y)
    return r


def test_table4_pressures_and_openings(table3):
    """Table 4 (90 L/min): p_sx = 23.0 MPa, p_cx = 20.5 MPa, x_x = 0.10 mm, y_x = 0.45 mm.

    With the seat-area inference the solution differs from the printed values by
    +0.5 % (p_s), +1.1 % (p_c), +2.7 % (x, within the table's rounding) and -3.4 % (y);
    the residual differences are explained by the next test."""
    op = operating_point(table3, 90 * LPM)
    assert abs(op.x - TABLE4["x"]) <= TABLE4_ROUNDING["x"]               # 0.10 mm, to the printed digit
    assert op.p_s == pytest.approx(TABLE4["p_s"], rel=0.01)              # 23.0 MPa within 1 %
    assert op.p_c == pytest.approx(TABLE4["p_c"], rel=0.015)             # 20.5 MPa within 1.5 %
    assert op.y == pytest.approx(TABLE4["y"], rel=0.04)                  # 0.45 mm within 4 %
    # regression values of this model (not paper values)
    assert op.p_s == pytest.approx(23.1187e6, rel=1e-5)
    assert op.p_c == pytest.approx(20.7250e6, rel=1e-5)
    assert op.y == pytest.approx(0.434621e-3, rel=1e-5)
    assert op.main_open and op.pilot_open and op.p_b == op.p_c


def test_table4_is_not_an_exact_solution(table3):
    """Why Table 4 cannot be matched to its rounding: its own values violate Eq. (1)
    (they carry 92.8 L/min, not 90) and Eq. (5) gives p_c = 20.68 MPa at x = 0.10 mm."""
    r = static_residuals(table3, 90 * LPM, **TABLE4)
    assert r["implied_flow"] / LPM == pytest.approx(92.8, abs=0.05)
    assert r["p_c_eq5"] == pytest.approx(20.68e6, rel=1e-3)
    # areas that Eqs. (2) and (5) would need at Table 4 are the seat areas within rounding
    K_D, K_G = flow_force_coefficients(table3)
    A_1 = (table3.k_1 * (TABLE4["y"] + table3.y_0) + K_D * TABLE4["y"] * TABLE4["p_s"]) / (TABLE4["p_s"] - TABLE4["p_c"])
    A_2 = (table3.k_2 * (TABLE4["x"] + table3.x_0) + K_G * TABLE4["x"] * TABLE4["p_c"]) / TABLE4["p_c"]
    assert np.sqrt(4 * A_1 / np.pi) == pytest.approx(table3.d_1, rel=0.02)
    assert np.sqrt(4 * A_2 / np.pi) == pytest.approx(table3.d_2, rel=0.01)


def test_solution_satisfies_every_equation(table3):
    flows = np.geomspace(0.01, 200, 300) * LPM
    op = operating_point(table3, flows)
    r = _residuals(table3, op)
    assert np.max(np.abs(r["flow_eq1"]) / flows) < 1e-12
    assert np.max(np.abs(r["r1_eq4"]) / op.Q_x) < 1e-9   # cancellation in p_s - p_c at tiny flows
    assert np.max(np.abs(r["force_pilot_eq5"])) < 1e-8
    main = op.main_open
    assert np.max(np.abs(r["force_main_eq2"][main])) < 1e-7
    # seated main poppet: the spring preload holds it (net opening force negative)
    assert np.all(r["force_main_eq2"][~main] <= 1e-9)


def test_regimes_and_cracking(table3):
    c = cracking_pressures(table3)
    assert c.pilot == pytest.approx(table3.k_2 * table3.x_0 / table3.A_2)   # Eq. (5), x = 0
    below = operating_point(table3, 0.9 * c.main_flow)
    above = operating_point(table3, 1.1 * c.main_flow)
    assert not below.main_open and below.y == 0.0 and below.Q_y == 0.0 and below.Q_x == pytest.approx(below.flow)
    assert below.stage == "pilot open, main seated"
    assert above.main_open and above.y > 0
    assert c.pilot < below.p_s < c.main < above.p_s
    at = operating_point(table3, c.main_flow * (1 + 1e-9))
    assert at.p_s == pytest.approx(c.main, rel=1e-6)
    with pytest.raises(MainStageClosedError, match="main poppet is seated"):
        below.require_main_open()


@pytest.mark.parametrize("flow", [0.0, -1e-3, float("nan"), float("inf")])
def test_no_flow_raises(table3, flow):
    with pytest.raises(OperatingPointError, match="flow"):
        operating_point(table3, flow)


def test_converges_from_tiny_to_twice_rated(table3):
    flows = np.concatenate([np.geomspace(1e-9, 1e-5, 20)[:-1], np.linspace(1e-5, 2 * RATED_FLOW, 200)])
    op = operating_point(table3, flows)
    assert np.all(np.isfinite(op.p_s)) and np.all(np.diff(op.p_s) > 0)
    assert np.all(np.diff(op.y) >= 0)


def test_small_opening_warning(table3):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        operating_point(table3, 2 * RATED_FLOW)       # y/d_1 still small at twice rated
    with pytest.warns(SmallOpeningWarning, match="y << d_1"):
        operating_point(table3, 600 * LPM)


def test_vectorised_over_batch_and_flow(table3):
    b = ValveParameters.batch(d_r2=np.linspace(0.3e-3, 2e-3, 7), V_A=np.full(7, 1e-3))
    op = operating_point(b, np.linspace(20, 120, 7) * LPM)
    for i in range(7):
        one = operating_point(b[i], float(op.flow[i]))
        assert op.p_s[i] == pytest.approx(one.p_s, rel=1e-13)
        assert op.y[i] == pytest.approx(one.y, rel=1e-12)
    # the orifice R2 carries no steady flow: the operating point does not depend on d_r2
    assert np.ptp(operating_point(b, RATED_FLOW).p_s) == 0


def test_static_characteristic(table3):
    ch = static_characteristic(table3)
    assert ch.flow.shape == ch.p_s.shape == (200,)
    assert np.all(np.diff(ch.p_s) > 0)
    assert ch.p_s[-1] < 1.1 * ch.p_s[len(ch.p_s) // 2]  # flat override characteristic


def test_csv_export_roundtrip(table3, tmp_path):
    import csv
    flows = np.array([0.5, 30, 90]) * LPM
    ch = static_characteristic(table3, flows)
    f = tmp_path / "s.csv"
    text = ch.to_csv(f)
    assert f.read_text() == text
    rows = list(csv.DictReader(text.splitlines()))
    assert [float(r["p_s [Pa]"]) for r in rows] == list(ch.p_s)          # full precision
    assert [int(r["main_open"]) for r in rows] == [0, 1, 1]
    one = operating_point(table3).to_csv().splitlines()
    assert len(one) == 2 and float(one[1].split(",")[1]) == operating_point(table3).p_s


# -- rated conditions -------------------------------------------------------------------------
def test_default_flow_is_the_rating(table3):
    """operating_point(p) solves at p.rated_flow (Table 3: 90 L/min, Table 4)."""
    from reliefvalve_lti.steady_state import resolve_flow
    assert operating_point(table3).p_s == operating_point(table3, 90 * LPM).p_s
    small = table3.replace(rated_flow="40 L/min")
    assert operating_point(small).flow == pytest.approx(40 * LPM, rel=1e-12)
    assert operating_point(small).p_s == operating_point(table3, resolve_flow(small)).p_s


def test_default_flow_range_rule(table3):
    """One rule, 1/9 to 4/3 of the rating: exactly the paper's 10-120 L/min for Table 3."""
    from reliefvalve_lti.steady_state import default_flow_range
    assert default_flow_range(table3) == (10 / 60e3, 120 / 60e3)      # bit for bit the paper's range
    assert default_flow_range() == (10 / 60e3, 120 / 60e3)
    lo, hi = default_flow_range(table3.replace(rated_flow="40 L/min"))
    assert lo == pytest.approx(40 / 9 * LPM, rel=1e-12) and hi == pytest.approx(160 / 3 * LPM, rel=1e-12)


def test_static_characteristic_default_flows_scale_with_the_rating(table3):
    from reliefvalve_lti.steady_state import static_flows
    assert np.array_equal(static_characteristic(table3).flow, np.linspace(0.1, 120.0, 200) / 60e3)
    f = static_flows(table3.replace(rated_flow="45 L/min"), n=3)
    assert f == pytest.approx(np.array([0.05, 30.025, 60.0]) * LPM, rel=1e-12)


# -- plausibility of combinations -------------------------------------------------------------
def test_plausibility_limits(table3):
    """Flow above 4 x rated, p_s above 63 MPa and openings with a neglected area term above 5 %
    are refused, each naming the quantity, its value and the limit."""
    from reliefvalve_lti.steady_state import check_plausible, plausibility_problems
    assert plausibility_problems(table3) == []
    assert plausibility_problems(table3, flow=360 * LPM) == []          # 4 x rated, y-term 4.8 %
    (msg,) = plausibility_problems(table3, flow=370 * LPM)
    assert msg.startswith("flow 370 L/min is 4.11 times the rated flow 90 L/min")
    probs = plausibility_problems(table3, flow=5400 * LPM)              # the 90 l/s of a unit slip
    assert len(probs) == 4 and probs[1].startswith("p_s = 489.7 MPa at 5400 L/min is above 63 MPa")
    assert "the main opening y = 5.775 mm" in probs[2] and "17.9 % (limit 5 %)" in probs[2]
    assert "the pilot opening x = 0.9805 mm" in probs[3]
    with pytest.raises(OperatingPointError, match=r"p_s = 295 MPa at 90 L/min is above 63 MPa.*allow_implausible=True"):
        check_plausible(table3.replace(x_0="50 mm"))
    op = check_plausible(table3.replace(x_0="50 mm"), allow_implausible=True)
    assert op.p_s == pytest.approx(295e6, rel=0.01)
    # a batch of flows: the worst one is named
    (msg,) = plausibility_problems(table3, flow=np.array([90, 400, 500]) * LPM, openings=False)
    assert msg.startswith("flow 500 L/min is 5.56 times")


# -- setting the valve's pressure -------------------------------------------------------------
@pytest.mark.parametrize("by, changed", [("preload", "x_0"), ("stiffness", "k_2")])
@pytest.mark.parametrize("pressure", [5e6, 16e6, 31.5e6])
def test_set_cracking_pressure_round_trip(table3, by, changed, pressure):
    """The cracking pressure computed back (cracking_pressures, k_2 x_0 / A_2) is the one asked for,
    and only the chosen spring quantity changed."""
    from reliefvalve_lti.steady_state import set_cracking_pressure
    p = set_cracking_pressure(table3, pressure=pressure, by=by)
    assert cracking_pressures(p).pilot == pytest.approx(pressure, rel=1e-12)
    assert set(p.differences(table3)) == {changed}
    # the operating point moves up with the setting: p_s at the rating is above the cracking pressure
    assert operating_point(p).p_s > pressure


def test_set_cracking_pressure_bad_input(table3):
    from reliefvalve_lti.errors import ParameterError
    from reliefvalve_lti.steady_state import set_cracking_pressure
    with pytest.raises(ParameterError, match="pressure: value -1.0 must be a positive"):
        set_cracking_pressure(table3, pressure=-1.0)
    with pytest.raises(ParameterError, match="pressure: unit 'mm'"):
        set_cracking_pressure(table3, pressure="16 mm")
    with pytest.raises(ParameterError, match="by: 'spring' is not one of"):
        set_cracking_pressure(table3, pressure="16 MPa", by="spring")
    with pytest.raises(ParameterError, match="x_0: value .* is implausible"):
        set_cracking_pressure(table3, pressure="2000 MPa")           # x_0 = 0.35 m


def test_operating_point_bisection_is_one_halving_per_call_to_the_bit():
    """operating_point bisects the pilot opening with several halvings per evaluation of the flow
    balance (lti.bisect levels="auto"); the opening is the same float as with one halving per
    evaluation, for a scalar, 12 flows and a batch of other valves (pilot stage changed)."""
    from reliefvalve_lti import lti
    from reliefvalve_lti.steady_state import _total_flow, _x_max
    p = ValveParameters()
    cases = [(p, 1.5e-3), (p, np.linspace(0.2e-3, 2e-3, 12)),
             (ValveParameters.batch(d_2=[1.6e-3, 2.5e-3], k_2=[2.0e4, 4.0e4]), 1.0e-3)]
    for params, q in cases:
        op = operating_point(params, flow=q)
        shape = np.broadcast_shapes(np.shape(q), np.shape(_x_max(params)))
        qb = np.broadcast_to(np.asarray(q, dtype=float), shape)
        lo, hi = lti.bisect(lambda x: _total_flow(params, x) - qb < 0, np.zeros(shape),
                            np.broadcast_to(_x_max(params), shape) * (1 - 1e-12), n=200, at_lo=True,
                            until_resolution=True, levels=1)
        assert np.array_equal(np.asarray(op.x), 0.5 * (lo + hi))
