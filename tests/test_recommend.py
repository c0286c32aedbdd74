"""The d_r2 recommendation (reliefvalve_lti.recommend), checked by direct per-design evaluation
(one poles() call per flow, or a direct simulation) at and just above the answer."""
import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, recommend, batch
from reliefvalve_lti.errors import ReliefValveError, OperatingPointError
from reliefvalve_lti.linear_model import poles

FR = (10 / 60e3, 120 / 60e3)


def _direct_worst_damping(p, d, flows):
    """Independent per-design route: one poles() call per flow."""
    q = p.replace(d_r2=d, allow_implausible=True)
    return min(float(np.min(-pl.real / np.abs(pl))) for pl in (poles(q, flow=f) for f in flows))


def test_recommendation_checked_at_and_just_above():
    z_req = 0.107
    r = recommend(min_damping=z_req, flow_range=FR)
    assert r.feasible and r.limited_by == "requirement" and r.verified
    flows = np.linspace(*FR, 12)
    np.testing.assert_allclose(r.flows, flows)
    at = _direct_worst_damping(ValveParameters(), r.d_r2, flows)
    above = _direct_worst_damping(ValveParameters(), r.d_r2_above, flows)
    assert at >= z_req > above
    assert 0 < r.d_r2_above - r.d_r2 <= r.tol
    assert r.margin["min_damping"] == pytest.approx(at - z_req, rel=1e-9)
    assert 0.0 <= r.margin["min_damping"] < 1e-4          # the largest diameter meets it with a thin margin
    # the answer is a local property: a little larger also fails, a little smaller holds
    assert _direct_worst_damping(ValveParameters(), r.d_r2 + 5e-6, flows) < z_req
    assert _direct_worst_damping(ValveParameters(), r.d_r2 - 5e-6, flows) >= z_req
    (lo, hi), = r.feasible_intervals
    assert hi == r.d_r2 and _direct_worst_damping(ValveParameters(), lo, flows) >= z_req
    assert _direct_worst_damping(ValveParameters(), lo - 2e-6, flows) < z_req


def test_recommendation_limited_by_the_search_range():
    r = recommend(min_damping=0.10, flow_range=FR)
    assert r.limited_by == "search range" and r.d_r2 == pytest.approx(2.0e-3) and r.d_r2_above is None
    assert r.margin["min_damping"] == pytest.approx(
        _direct_worst_damping(ValveParameters(), 2.0e-3, r.flows) - 0.10, rel=1e-9)
    lo = r.feasible_intervals[0][0]
    assert 0.3e-3 < lo < 0.6e-3                           # the binding edge at Table 3 is the lower one
    assert "holds up to the top of the searched range" in r.summary()


def test_recommendation_for_a_small_chamber_follows_the_paper_rule():
    p = ValveParameters().replace(V_A="30 mL")
    r = recommend(p, min_damping=0.0, flow_range=FR)
    assert r.limited_by == "requirement" and r.verified
    assert _direct_worst_damping(p, r.d_r2, r.flows) >= 0 > _direct_worst_damping(p, r.d_r2_above, r.flows)


def test_infeasible_requirement():
    r = recommend(min_damping=0.2, flow_range=FR, n_grid=9)
    assert not r.feasible and r.d_r2 is None and r.limited_by == "infeasible"
    assert "no d_r2" in r.summary()
    assert r.to_dict()["feasible"] is False


def test_recommend_input_errors():
    with pytest.raises(ReliefValveError, match="min_damping and/or max_ripple"):
        recommend()
    with pytest.raises(ReliefValveError, match="min_damping"):
        recommend(min_damping=3.0)
    with pytest.raises(OperatingPointError, match="main poppet is seated"):
        recommend(min_damping=0.1, flow_range=(0.5 / 60e3, 90 / 60e3))
    with pytest.raises(ReliefValveError, match="flow range"):
        recommend(min_damping=0.1, flow_range=(90 / 60e3, 10 / 60e3))


@pytest.mark.slow
def test_recommendation_with_a_ripple_requirement():
    """Ripple limit (nonlinear): checked by direct simulation of the step at and just above."""
    from reliefvalve_lti.simulation import simulate_step
    p = ValveParameters().replace(V_A="20 mL")
    r = recommend(p, max_ripple=0.5e6, flow_range=(90 / 60e3, 90 / 60e3), d_r2_range=(0.3e-3, 1.0e-3),
                  n_grid=8, ripple_flows=1)
    assert r.feasible and r.limited_by == "requirement"
    te = batch.simulation_end_time(p.replace(d_r2=r.d_r2), flow=90 / 60e3)
    at = simulate_step(p.replace(d_r2=r.d_r2), flow=90 / 60e3, t_end=te).metrics["ripple"]
    ab = simulate_step(p.replace(d_r2=r.d_r2_above), flow=90 / 60e3, t_end=te).metrics["ripple"]
    assert at <= 0.5e6 < ab
    assert r.margin["max_ripple"] == pytest.approx(0.5e6 - r.achieved["ripple"])


def test_recommendation_plot():
    r = recommend(min_damping=0.107, flow_range=FR)
    drawn = r.plot()
    np.testing.assert_allclose(drawn[0].get_ydata(), r.grid["min_damping"])
    import matplotlib.pyplot as plt
    plt.close("all")
