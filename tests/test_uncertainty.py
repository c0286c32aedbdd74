"""Uncertainty study: seeded reproducible Latin hypercube, the damping scale factors, probability
of stability against direct per-sample evaluation, the sensitivity ranking, errors."""
import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, uncertainty_study, coefficients, operating_point
from reliefvalve_lti.errors import ParameterError, ReliefValveError
from reliefvalve_lti.linear_model import poles
from reliefvalve_lti.uncertainty import (Uniform, LogUniform, Normal, apply_factors, sample_factors,
                                         DEFAULT_DISTRIBUTIONS, _wilson)

CANDS = [0.2e-3, 0.3e-3, 0.8e-3]


@pytest.fixture(scope="module")
def study():
    return uncertainty_study(d_r2=CANDS, samples=64, seed=7, flows=[20 / 60e3, 90 / 60e3], executor="serial")


def test_same_seed_same_result_other_seed_other_samples(study):
    again = uncertainty_study(d_r2=CANDS, samples=64, seed=7, flows=[20 / 60e3, 90 / 60e3])
    np.testing.assert_array_equal(again.factors, study.factors)
    np.testing.assert_array_equal(again.metrics["min_damping"], study.metrics["min_damping"])
    other = uncertainty_study(d_r2=CANDS, samples=64, seed=8, flows=[20 / 60e3, 90 / 60e3])
    assert not np.array_equal(other.factors, study.factors)


def test_latin_hypercube_stratifies_every_factor():
    d = {"E": Uniform(0.75, 1.25), "f_2": LogUniform(0.5, 2.0)}
    f = sample_factors(d, 50, seed=3)
    u_E = (f[:, 0] - 0.75) / 0.5
    u_f = np.log(f[:, 1] / 0.5) / np.log(4.0)
    for u in (u_E, u_f):
        np.testing.assert_array_equal(np.sort(np.floor(u * 50)), np.arange(50))   # one sample per stratum
    assert Normal(1.0, 0.05).ppf(0.5) == pytest.approx(1.0)


def test_damping_factors_scale_f1_f2_exactly_and_nothing_else():
    base = ValveParameters()
    b = apply_factors(base, ["f_1", "f_2"], np.array([[2.0, 1.0], [1.0, 0.5]]))
    c0 = coefficients(base)
    c = coefficients(b)
    assert c["f_1"][0] == pytest.approx(2.0 * c0["f_1"], rel=1e-12)
    assert c["f_2"][0] == pytest.approx(c0["f_2"], rel=1e-12)
    assert c["f_2"][1] == pytest.approx(0.5 * c0["f_2"], rel=1e-12)
    op0, op = operating_point(base), operating_point(b)
    np.testing.assert_allclose(op.p_s, op0.p_s, rtol=1e-14)          # the static state is untouched
    for k in ("K_A", "K_B", "K_C", "K_D", "K_E", "K_F", "K_G"):
        np.testing.assert_allclose(c[k], c0[k], rtol=1e-14)


def test_probability_of_stability_matches_direct_evaluation(study):
    b = apply_factors(ValveParameters(), study.names, study.factors)
    for k, d in enumerate(CANDS):
        direct = []
        for i in range(study.n_samples):
            p = b[i].replace(d_r2=d, allow_implausible=True)
            direct.append(all(poles(p, flow=q).real.max() < 0 for q in study.flows))
        assert study.stable[k].tolist() == direct
    p, lo, hi = study.probability_stable()
    assert p[0] < 0.5 < p[2]                  # 0.2 mm mostly unstable, 0.8 mm stable
    assert np.all(lo <= p) and np.all(p <= hi)


def test_worst_case_over_flows(study):
    b = apply_factors(ValveParameters(), study.names, study.factors[:3])
    for i in range(3):
        p = b[i].replace(d_r2=CANDS[2], allow_implausible=True)
        z = min(float(np.min(-pl.real / np.abs(pl))) for pl in (poles(p, flow=q) for q in study.flows))
        assert study.metrics["min_damping"][2, i] == pytest.approx(z, rel=1e-9)


def test_wilson_interval():
    lo, hi = _wilson(np.array([1.0, 0.0, 0.5]), 100, 1.959964)
    assert hi[0] == pytest.approx(1.0) and lo[1] == pytest.approx(0.0)
    assert lo[2] == pytest.approx(0.4038, abs=1e-3) and hi[2] == pytest.approx(0.5962, abs=1e-3)


def test_sensitivity_ranks_the_dominant_factor_first():
    d = {"f_2": LogUniform(0.5, 2.0), "V_C": Uniform(0.999, 1.001)}
    s = uncertainty_study(d_r2=[0.8e-3], samples=48, seed=1, distributions=d)
    ranking = s.sensitivity()
    assert ranking[0][0] == "f_2" and ranking[0][1] > 0.9 and abs(ranking[1][1]) < 0.5


def test_default_study_names_and_ranking(study):
    """Each rho is the Spearman rank correlation of the factor's samples with zeta_min at the
    candidate (recomputed with scipy); at 0.8 mm the pilot damping factor f_2 leads (regression
    values of this seeded study)."""
    from scipy.stats import spearmanr
    assert study.names == list(DEFAULT_DISTRIBUTIONS)
    ranking = study.sensitivity(d_r2=0.8e-3)
    rho = dict(ranking)
    assert set(rho) == set(DEFAULT_DISTRIBUTIONS)
    y = study.metrics["min_damping"][2]
    for i, name in enumerate(study.names):
        assert rho[name] == pytest.approx(spearmanr(study.factors[:, i], y).statistic, abs=1e-12), name
    assert [n for n, _ in ranking[:3]] == ["f_2", "f_1", "V_B"]
    assert rho["f_2"] == pytest.approx(0.8365, abs=1e-4) and rho["V_B"] == pytest.approx(-0.3279, abs=1e-4)


def test_errors_name_the_culprit():
    with pytest.raises(ParameterError, match="> 1"):
        uncertainty_study(samples=8, distributions={"C_v1": Uniform(1.0, 1.1)})
    with pytest.raises(ParameterError, match="did you mean"):
        uncertainty_study(samples=8, distributions={"Cd1": Uniform(0.9, 1.1)})
    with pytest.raises(ParameterError, match="design variable"):
        uncertainty_study(samples=8, distributions={"d_r2": Uniform(0.9, 1.1)})
    with pytest.raises(ReliefValveError, match="samples"):
        uncertainty_study(samples=1)


def test_nonlinear_distributions_and_exports(tmp_path):
    s = uncertainty_study(d_r2=[0.8e-3], samples=6, seed=2, nonlinear=True)
    assert s.metrics["ripple"].shape == (1, 6) and np.all(np.isfinite(s.metrics["reach_time"]))
    assert np.all(s.metrics["reach_time"] > 0.01)
    d = s.to_dict()
    assert d["n_samples"] == 6 and d["units"]["ripple"] == "Pa"
    np.testing.assert_array_equal(np.array(d["metrics"]["ripple"], dtype=float), s.metrics["ripple"])
    text = s.to_csv(tmp_path / "u.csv")
    lines = text.splitlines()
    header = lines[0].split(",")
    assert len(lines) == 1 + 6 and "factor_f_2" in header
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    np.testing.assert_allclose(rows[:, header.index("factor_f_2")], s.factors[:, s.names.index("f_2")], rtol=1e-12)
    np.testing.assert_allclose(rows[:, header.index("reach_time")], s.metrics["reach_time"][0], rtol=1e-12)
    axes, drawn = s.plot()
    p, _, _ = s.probability_stable()
    np.testing.assert_allclose(drawn["probability"].lines[0].get_ydata(), p)
    assert len(axes) == 6
    import matplotlib.pyplot as plt
    plt.close("all")


def test_plot_of_a_linear_study_has_no_empty_panel(study):
    """Probability, damping distribution and ranking: three panels in one row, each with its data."""
    import matplotlib.pyplot as plt
    axes, drawn = study.plot()
    assert len(axes) == 3 and len(axes[0].figure.axes) == 3
    assert all(a.lines or a.patches or a.collections for a in axes)
    plt.close("all")
