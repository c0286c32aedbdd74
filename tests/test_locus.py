"""Parameter locus: poles of the full coupled model along a sweep, each point at its own operating point."""
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from reliefvalve_lti import ValveParameters, state_space, poles, ReliefValveError, ParameterError
from reliefvalve_lti.locus import parameter_locus, track_branches


def matched(a, b):
    cost = np.abs(a[:, None] - b[None, :]) / np.abs(b)[None, :]
    i, j = linear_sum_assignment(cost)
    return float(np.max(cost[i, j]))


@pytest.fixture(scope="module")
def locus():
    return parameter_locus(name="d_r2", values=np.geomspace(0.1e-3, 2e-3, 300))


def test_points_equal_single_models(locus):
    """Each point equals the eigenvalues of the core state-space model built for that parameter set."""
    for i in (0, 77, 150, 299):
        p = ValveParameters().replace(d_r2=float(locus.values[i]))
        assert matched(locus.poles[i], np.linalg.eigvals(state_space(p).A)) < 1e-9


def test_each_point_at_its_own_operating_point():
    """Sweeping the flow (which moves the operating point) reproduces poles(flow=q) point by point;
    sweeping V_A reproduces single-model poles too."""
    q = np.linspace(10, 150, 15) / 60e3
    loc = parameter_locus(name="flow", values=q, model="contrast")
    for i in (0, 7, 14):
        assert matched(loc.poles[i], poles(flow=q[i], model="contrast")) < 1e-9
    v = np.geomspace(1e-5, 3e-3, 20)
    loc = parameter_locus(name="V_A", values=v)
    assert matched(loc.poles[3], poles(ValveParameters().replace(V_A=float(v[3])))) < 1e-9


def test_branches_are_continuous(locus):
    step = np.abs(np.diff(locus.poles, axis=0)) / np.abs(locus.poles[1:])
    assert np.max(step) < 0.2
    # conjugate branches stay conjugate
    P = locus.poles
    for j in range(P.shape[1]):
        k = np.argmin(np.abs(P[len(P) // 2] - np.conj(P[len(P) // 2, j])))
        assert np.max(np.abs(P[:, k] - np.conj(P[:, j])) / np.abs(P[:, j])) < 1e-9


def test_tracking_undoes_any_shuffle(locus):
    rng = np.random.default_rng(0)
    shuffled = np.array([row[rng.permutation(row.size)] for row in locus.poles])
    tracked = track_branches(shuffled)
    for j in range(tracked.shape[1]):     # each tracked branch is one of the original branches
        diffs = [np.max(np.abs(tracked[:, j] - locus.poles[:, k])) for k in range(locus.poles.shape[1])]
        assert min(diffs) == 0.0


def test_stability_boundary(locus):
    """The coupled original valve is unstable for small orifices (a computed finding, not a paper value)."""
    b = locus.stability_boundaries()
    assert len(b) == 1 and b[0]["direction"] == "stabilising"
    v = b[0]["value"]
    assert 0.1e-3 < v < 0.5e-3
    pa = poles(ValveParameters().replace(d_r2=v * (1 - 1e-6)))
    pb = poles(ValveParameters().replace(d_r2=v * (1 + 1e-6)))
    assert np.max(pa.real) > 0 > np.max(pb.real)
    assert b[0]["frequency"] == pytest.approx(abs(pb[np.argmax(pb.real)].imag), rel=1e-4)
    assert np.all(locus.max_real_part[locus.values > v] < 0) and np.all(locus.max_real_part[locus.values < v] > 0)
    assert locus.min_damping[-1] == pytest.approx(np.min(-poles(ValveParameters().replace(d_r2=2e-3)).real /
                                                         np.abs(poles(ValveParameters().replace(d_r2=2e-3)))))
    b[0]["value"] = -1.0                              # the caller's copy: the locus keeps its own
    again = locus.stability_boundaries()
    assert again[0]["value"] == v and again == locus._boundaries_of(50)   # computed once, the same numbers


def test_bad_input():
    with pytest.raises(ParameterError, match="did you mean"):
        parameter_locus(name="d_r3", values=[1e-3, 2e-3])
    with pytest.raises(ReliefValveError, match="contrast"):
        parameter_locus(name="d_r2", values=[1e-3, 2e-3], model="contrast")
    with pytest.raises(ReliefValveError, match="at least 2"):
        parameter_locus(name="V_B", values=[1e-6])
    with pytest.raises(ReliefValveError, match="give the values"):
        parameter_locus(name="V_B")
    with pytest.raises(ParameterError):
        parameter_locus(name="V_B", values=[1e-6, -1e-6])
    # the rating moves no pole at a fixed flow (it only sets the default flow): refused, not a flat locus
    assert np.array_equal(poles(ValveParameters(rated_flow=1e-3), flow=1.5e-3), poles(ValveParameters(), flow=1.5e-3))
    with pytest.raises(ReliefValveError, match="'rated_flow' is the valve's rating, not part of its model"):
        parameter_locus(name="rated_flow", values=[1e-3, 2e-3])


def test_export(locus, tmp_path):
    import json
    d = json.loads(json.dumps(d := locus.to_dict()))
    np.testing.assert_array_equal(d["values"], locus.values)
    np.testing.assert_array_equal(np.array(d["poles_real"]) + 1j * np.array(d["poles_imag"]), locus.poles)
    np.testing.assert_array_equal(d["min_damping"], locus.min_damping)
    text = locus.to_csv(tmp_path / "locus.csv")
    assert (tmp_path / "locus.csv").read_text() == text == locus.to_csv()       # path=None returns the text
    lines = text.splitlines()
    assert lines[0].split(",")[:3] == ["d_r2 [m]", "branch0 real [rad/s]", "branch0 imag [rad/s]"]
    table = np.array([[float(v) for v in r.split(",")] for r in lines[1:]])
    np.testing.assert_allclose(table[:, 0], locus.values, rtol=1e-12)
    np.testing.assert_allclose(table[:, 1::2] + 1j * table[:, 2::2], locus.poles, rtol=1e-9)


def test_min_damping_uses_the_one_convention(locus):
    """min_damping is lti.damping_ratio's: -Re p/|p| (Table 3 end of the sweep), never NaN."""
    from reliefvalve_lti.lti import damping_ratio
    np.testing.assert_array_equal(locus.min_damping, np.min(damping_ratio(locus.poles), axis=1))
    assert not np.isnan(locus.min_damping).any()
