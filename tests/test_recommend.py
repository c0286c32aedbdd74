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


# -- the size to drill: available sizes, tolerance band ------------------------------------------
def _batch_worst_damping(p, d, flows):
    """The batch route (independent of recommend's band evaluation): every flow of the range at once."""
    res = batch.evaluate_linear(ValveParameters.batch(p, d_r2=np.full(len(flows), d)), flow=np.asarray(flows))
    return float(np.min(res["min_damping"]))


def test_drilled_size_meets_at_both_band_ends_and_the_next_size_does_not():
    """Acceptance: the recommended size meets the requirement at both ends of its tolerance band,
    evaluated directly (one poles() call per flow and the batch route), the next larger size does not."""
    z_req = 0.107
    r = recommend(min_damping=z_req, flow_range=FR)
    c = r.choice
    assert r.manufacturable and c.tolerance == pytest.approx(0.01e-3) and c.band_points == 5
    # the default series: 0.05 mm steps over the searched 0.2-2 mm
    np.testing.assert_allclose(c.sizes, np.arange(37) * 0.05e-3 + 0.2e-3, rtol=0, atol=1e-15)
    assert c.d_r2 == pytest.approx(0.65e-3) and c.next_size == pytest.approx(0.70e-3)
    lo, hi = c.band
    for d in (lo, hi):
        assert _direct_worst_damping(ValveParameters(), d, r.flows) >= z_req
        assert _batch_worst_damping(ValveParameters(), d, r.flows) >= z_req
    # the next larger size fails at the upper end of its band (its boundary 0.708 mm lies inside it)
    assert _direct_worst_damping(ValveParameters(), c.next_size + c.tolerance, r.flows) < z_req
    assert c.next_worst["min_damping"] < z_req
    # the margin is the one at the band's worst point, and that point is no better than either end
    at_worst = _direct_worst_damping(ValveParameters(), c.worst_d_r2, r.flows)
    assert c.margin["min_damping"] == pytest.approx(at_worst - z_req, abs=1e-12)
    assert lo <= c.worst_d_r2 <= hi
    assert at_worst <= min(_direct_worst_damping(ValveParameters(), d, r.flows) for d in (lo, hi)) + 1e-12
    assert c.margin["min_damping"] > r.margin["min_damping"]       # a drilled size keeps a real margin
    # the continuous answer is unchanged beside it (the exact boundary, 0.70781 mm in REPORT.md)
    assert to_mm_round(r.d_r2, 5) == 0.70781
    assert c.worst_flow in r.flows
    assert c.summary().startswith("drill d_r2 = 0.65 mm +/- 0.01 mm")


def to_mm_round(d, n):
    return round(d * 1e3, n)


def test_band_worst_point_is_found_where_damping_is_not_monotonic():
    """A wide band over the peak of worst-case damping vs d_r2 (near 0.58 mm at Table 3): the
    worst is at an end, not at the centre, although the centre is sampled."""
    r = recommend(min_damping=0.0, flow_range=FR, sizes=[0.6e-3], tolerance=0.3e-3, band_points=7)
    c = r.choice
    ends = {d: _direct_worst_damping(ValveParameters(), d, r.flows) for d in (0.3e-3, 0.9e-3)}
    centre = _direct_worst_damping(ValveParameters(), 0.6e-3, r.flows)
    assert centre > max(ends.values())                    # the band straddles the peak
    d_worst = min(ends, key=ends.get)
    assert c.worst["min_damping"] == pytest.approx(ends[d_worst], abs=1e-9) and c.worst_d_r2 == pytest.approx(d_worst)


def test_custom_sizes_and_tolerance_with_units():
    r = recommend(min_damping=0.107, flow_range=FR, sizes=["0.5 mm", "0.6 mm", "0.7 mm", "0.8 mm"],
                  tolerance="0.02 mm")
    c = r.choice
    assert c.d_r2 == pytest.approx(0.6e-3) and c.tolerance == pytest.approx(0.02e-3)
    assert _direct_worst_damping(ValveParameters(), 0.62e-3, r.flows) >= 0.107
    assert _direct_worst_damping(ValveParameters(), 0.72e-3, r.flows) < 0.107       # 0.7 mm +/- 0.02 fails
    # zero tolerance: the nominal size itself; 0.70 mm lies below the exact boundary 0.7078 mm
    r0 = recommend(min_damping=0.107, flow_range=FR, sizes=[0.6e-3, 0.7e-3, 0.8e-3], tolerance=0.0)
    assert r0.choice.d_r2 == pytest.approx(0.7e-3) and r0.choice.band_points == 1


def test_no_size_meets_the_requirement():
    r = recommend(min_damping=0.2, flow_range=FR, n_grid=9)
    c = r.choice
    assert not r.manufacturable and c.d_r2 is None and c.band is None
    # the best worst-case value over the sizes and where: equal to a direct evaluation of that size's band
    d_best = c.best["d_r2"]
    band = np.linspace(d_best - c.tolerance, d_best + c.tolerance, 5)
    assert c.best["min_damping"] == pytest.approx(min(_direct_worst_damping(ValveParameters(), d, r.flows)
                                                      for d in band), abs=1e-9)
    assert 0.5e-3 < d_best < 0.7e-3 and c.best["min_damping"] < 0.2
    assert "no available size" in c.summary() and f"at d_r2 = {d_best * 1e3:.3f} mm" in c.summary()
    # the continuous search also says where its best worst-case damping was found
    assert r.best["min_damping"] == pytest.approx(_direct_worst_damping(ValveParameters(), r.best["d_r2"], r.flows),
                                                  abs=1e-9)
    assert r.best["min_damping"] >= np.nanmax(r.grid["min_damping"])
    assert f"at d_r2 = {r.best['d_r2'] * 1e3:.3f} mm" in r.summary()


def test_size_input_errors():
    with pytest.raises(ReliefValveError, match="tolerance"):
        recommend(min_damping=0.1, flow_range=FR, tolerance=-1e-5)
    with pytest.raises(ReliefValveError, match="tolerance"):
        recommend(min_damping=0.1, flow_range=FR, sizes=[0.3e-3], tolerance=0.3e-3)
    with pytest.raises(ReliefValveError, match="sizes"):
        recommend(min_damping=0.1, flow_range=FR, sizes=[])
    with pytest.raises(ReliefValveError, match="sizes"):
        recommend(min_damping=0.1, flow_range=FR, sizes=[0.5e-3, -1e-3])
    with pytest.raises(ReliefValveError, match="band_points"):
        recommend(min_damping=0.1, flow_range=FR, band_points=1)


def test_speculative_search_and_shared_scans_change_no_number(monkeypatch):
    """The bisection that evaluates the midpoints of several halvings at once, and the session's
    shared damping evaluations, give the same recommendation to the last bit as one halving per
    evaluation with nothing shared; a repeated recommendation evaluates nothing new."""
    import sys
    rec_mod = sys.modules["reliefvalve_lti.recommend"]
    kw = dict(min_damping=0.107, flow_range=(10 / 60e3, 120 / 60e3))
    small = ValveParameters(V_A=30e-6)
    rec_mod._LINEAR_CACHE.clear()
    fast = [recommend(**kw), recommend(small, min_damping=0.05, flow_range=kw["flow_range"])]
    calls = []
    real = rec_mod._worst_linear_eval
    monkeypatch.setattr(rec_mod, "_worst_linear_eval", lambda *a: calls.append(1) or real(*a))
    again = recommend(**kw)
    assert calls == [] and again.d_r2 == fast[0].d_r2          # all from the session's evaluations
    monkeypatch.setattr(rec_mod, "auto_levels", lambda n: 1)   # one halving per evaluation ...
    monkeypatch.setattr(rec_mod, "_worst_linear", lambda p, d, q, model="original", circuit=None,
                        line_lengths=None: real(p, d, q, model, circuit, line_lengths))   # ... nothing shared
    slow = [recommend(**kw), recommend(small, min_damping=0.05, flow_range=kw["flow_range"])]
    for f, s in zip(fast, slow):
        assert f.d_r2 == s.d_r2 and f.d_r2_above == s.d_r2_above and f.achieved == s.achieved
        assert f.feasible_intervals == s.feasible_intervals and f.best == s.best
        assert f.choice.d_r2 == s.choice.d_r2 and f.choice.worst == s.choice.worst
    assert fast[0].limited_by == "requirement" and 0.7e-3 < fast[0].d_r2 < 0.72e-3   # docstring: 0.7078 mm
