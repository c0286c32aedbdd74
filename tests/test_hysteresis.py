"""The onset of the oscillation and its hysteresis (reliefvalve_lti.hysteresis): a supercritical
and a subcritical case of the simulated valve (Eqs. 8-18), measured against the linear boundary
(least damping ratio of the poles of Eqs. 19-27 crossing 0), the exports, the figure and the CLI.

Cases (found with the simulator, numbers in docs/design.md, "Onset and hysteresis of the oscillation"):

* supercritical: Table 3, original valve, 90 L/min, the orifice d_r2 swept down 0.2475 -> 0.2175 mm
  (linear boundary 0.2399 mm, the pilot mode at 1.45 kHz): the oscillation starts and stops at the
  same grid value and grows from zero (amplitude^2 roughly linear in the distance to the boundary);
* subcritical: Table 3 with the main seat diameter d_1 swept down 10.0 -> 9.4 mm (linear boundary
  9.705 mm, the pilot mode at 1.5 kHz): once oscillating (the pilot poppet hitting its seat every
  cycle) the valve keeps a 28 kPa peak-to-peak oscillation at d_1 = 9.8 mm, where the linear model
  is stable (zeta_min = +0.0073).
"""
import json

import numpy as np
import pytest

from reliefvalve_lti import hysteresis_sweep, HysteresisResult
from reliefvalve_lti.errors import ParameterError, ReliefValveError
from reliefvalve_lti.linear_model import poles
from reliefvalve_lti.lti import damping_ratio
from reliefvalve_lti.parameters import ValveParameters
from reliefvalve_lti.units import from_lpm

D_R2 = np.linspace(0.2475e-3, 0.2175e-3, 7)          # step 0.005 mm, no grid value at the boundary
D_1 = np.linspace(10.0e-3, 9.4e-3, 7)                # step 0.1 mm


@pytest.fixture(scope="module")
def supercritical():
    return hysteresis_sweep(parameter="d_r2", values=D_R2, model="original")


@pytest.fixture(scope="module")
def subcritical():
    return hysteresis_sweep(parameter="d_1", values=D_1, model="original")


def _zeta(**change):
    p = ValveParameters().replace(**change)
    return float(np.min(damping_ratio(poles(p, flow=from_lpm(90), model="original"))))


@pytest.mark.slow
def test_supercritical_onset_equals_offset_at_the_linear_boundary(supercritical):
    r = supercritical
    assert r.verdict == "supercritical"
    assert r.onset == r.offset == pytest.approx(0.2375e-3)
    assert r.width == 0.0
    # the linear boundary: zeta_min of the poles (Eqs. 19-27) changes sign there
    b = r.linear_boundary
    assert b == pytest.approx(0.2399e-3, abs=1e-7)
    assert _zeta(d_r2=b - 1e-8) < 0 < _zeta(d_r2=b + 1e-8)
    assert abs(r.onset - b) < r.step
    np.testing.assert_allclose(r.min_damping, [_zeta(d_r2=v) for v in D_R2], rtol=1e-9)
    # both branches agree at every value (no hysteresis), within 12 % where they oscillate
    np.testing.assert_array_equal(r.oscillating_up, r.oscillating_down)
    osc = r.oscillating_up
    np.testing.assert_allclose(r.amplitude_up[osc], r.amplitude_down[osc], rtol=0.12)


@pytest.mark.slow
def test_supercritical_amplitude_grows_from_zero(supercritical):
    """Soft onset (Hopf normal form: amplitude^2 proportional to the distance past the boundary):
    the line of amplitude^2 through the two oscillating values next to the boundary meets zero
    within a third of a grid step of the linear boundary (0.2408 against 0.2399 mm); the amplitude there is about half the
    largest (2.6 against 4.7 kPa), not the full cycle at once."""
    r = supercritical
    i = int(np.nonzero(r.oscillating_up)[0][0])
    v1, v2 = r.values[i], r.values[i + 1]
    a1, a2 = r.amplitude_up[i] ** 2, r.amplitude_up[i + 1] ** 2
    v0 = v1 + (v1 - v2) * a1 / (a2 - a1)             # amplitude^2 = 0
    assert abs(v0 - r.linear_boundary) < 0.3 * r.step
    assert 1.5e3 < r.amplitude_up[i] < 0.7 * np.max(r.amplitude_up)
    assert 3e3 < np.max(r.amplitude_up) < 6e3          # a few kPa at 23 MPa: the pilot mode, no seat impacts
    assert r.amplitude_at_offset < 0.7


@pytest.mark.slow
def test_subcritical_hysteresis_beyond_the_linear_boundary(subcritical):
    r = subcritical
    assert r.verdict == "subcritical"
    assert r.linear_boundary == pytest.approx(9.705e-3, abs=1e-6)
    assert r.onset == pytest.approx(9.7e-3)            # first value past the boundary (still growing there)
    assert r.offset == pytest.approx(9.8e-3)            # the oscillation survives where the equilibrium is stable
    assert r.width > r.step * 0.99 and r.width == pytest.approx(0.1e-3)
    j = int(np.argmin(np.abs(r.values - r.offset)))
    assert r.min_damping[j] == pytest.approx(_zeta(d_1=9.8e-3)) and r.min_damping[j] > 0.005
    assert not r.oscillating_up[j] and r.oscillating_down[j]
    assert r.amplitude_up[j] < 10.0 and r.amplitude_down[j] > 2e4   # kick decayed vs. a 28 kPa cycle
    # a hard onset: the cycle appears at (nearly) full size
    assert r.amplitude_at_offset > 0.9


def test_bifurcation_diagram_draws_both_branches_and_the_boundary(supercritical):
    d = supercritical.plot()
    np.testing.assert_allclose(d["up"].get_xdata(), D_R2 * 1e3)
    np.testing.assert_allclose(d["up"].get_ydata(), supercritical.amplitude_up / 1e6)
    np.testing.assert_allclose(d["down"].get_ydata(), supercritical.amplitude_down / 1e6)
    assert d["boundary"].get_xdata()[0] == pytest.approx(supercritical.linear_boundary * 1e3)
    assert "[mm]" in d["ax"].get_xlabel() and "MPa" in d["ax"].get_ylabel()
    assert "supercritical" in d["ax"].get_title()


def test_exports_and_summary(supercritical, tmp_path):
    r = supercritical
    d = json.loads(json.dumps(r.to_dict()))
    assert d["verdict"] == "supercritical" and d["onset"] == pytest.approx(0.2375e-3)
    assert d["linear_boundary"] == pytest.approx(r.linear_boundary)
    assert d["amplitude_up"] == pytest.approx(r.amplitude_up.tolist())
    text = r.to_csv(tmp_path / "h.csv")
    assert (tmp_path / "h.csv").read_text() == text
    lines = text.splitlines()
    assert lines[0].startswith("d_r2 [m],amplitude_up [Pa],amplitude_down [Pa]") and len(lines) == 8
    assert float(lines[3].split(",")[1]) == pytest.approx(r.amplitude_up[2])
    s = r.summary()
    assert s.startswith("d_r2: supercritical; onset 0.2375 mm, offset 0.2375 mm") and "0.2399 mm" in s


def test_stable_everywhere_and_bad_input():
    r = hysteresis_sweep(parameter="flow", values=["60 L/min", "90 L/min"], ramp=0.02, executor="serial")
    assert isinstance(r, HysteresisResult)
    assert r.verdict == "no oscillation" and np.isnan(r.onset) and r.linear_boundaries == ()
    assert np.all(r.min_damping > 0.1)                # Table 3 is well damped (zeta_min 0.107 at 90 L/min)
    assert np.all(r.amplitude_up < 50.0) and np.isnan(r.flow)
    with pytest.raises(ParameterError, match="give the values"):
        hysteresis_sweep(parameter="d_r2")
    with pytest.raises(ParameterError, match="at least 2 values"):
        hysteresis_sweep(parameter="d_r2", values=[0.8e-3])
    with pytest.raises(ReliefValveError, match="no orifice R2"):
        hysteresis_sweep(parameter="d_r2", values=[0.8e-3, 0.7e-3], model="contrast")
    with pytest.raises(ParameterError, match="line_length needs circuit"):
        hysteresis_sweep(parameter="line_length", values=[1.0, 2.0])
    with pytest.raises(ParameterError, match="dwell"):
        hysteresis_sweep(parameter="d_r2", values=[0.8e-3, 0.7e-3], dwell=-1.0)
    with pytest.raises(ParameterError, match="threshold"):
        hysteresis_sweep(parameter="d_r2", values=[0.8e-3, 0.7e-3], threshold=2.0)


def test_cli_table_verdict_json_csv_png(tmp_path, capsys):
    from reliefvalve_lti.cli import main
    argv = ["hysteresis", "--param", "d_r2=0.26mm:0.22mm:2", "--dwell", "0.1 s", "--executor", "serial"]
    assert main(argv + ["--csv", str(tmp_path / "h.csv"), "--png", str(tmp_path / "h.png")]) == 0
    out = capsys.readouterr().out
    assert "d_r2 [mm]" in out and out.strip().splitlines()[-1].startswith("d_r2: supercritical; onset 0.22 mm")
    assert (tmp_path / "h.csv").read_text().startswith("d_r2 [m],")
    assert (tmp_path / "h.png").read_bytes()[:4] == b"\x89PNG"
    assert main(argv + ["--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["verdict"] == "supercritical" and d["linear_boundary"] == pytest.approx(0.2399e-3, abs=1e-7)
    for bad, needle in ((["--dwell", "-1s"], "--dwell"), (["--threshold", "x"], "--threshold"),
                        (["--png", str(tmp_path / "h.txt")], "--png")):
        assert main(["hysteresis", "--param", "d_r2=0.26mm:0.22mm:2"] + bad) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err


@pytest.mark.slow
def test_subcritical_in_a_circuit_line_length():
    """The valve in its circuit (Table 3 with its own chamber V_A = 20 mL behind a 16 mm line,
    90 L/min): the line length 0.30 -> 0.35 m.  Once oscillating (2.3 MPa peak-to-peak, the pilot
    poppet hitting its seat) the valve keeps oscillating at 0.31 m, where the coupled valve + line
    poles are damped (zeta_min = +0.020, linear boundary 0.3245 m)."""
    from reliefvalve_lti.circuit import Circuit
    p = ValveParameters().replace(V_A="20 mL")
    r = hysteresis_sweep(p, parameter="line_length", values=np.linspace(0.30, 0.35, 6),
                         circuit=Circuit(line_length=1.0), dwell=0.1)
    assert r.verdict == "subcritical"
    assert r.linear_boundary == pytest.approx(0.3245, abs=5e-4)
    z = [float(np.nanmin(damping_ratio(poles(p, flow=from_lpm(90), circuit=Circuit(line_length=L)))))
         for L in (r.linear_boundary - 1e-4, r.linear_boundary + 1e-4)]
    assert z[0] > 0 > z[1]                            # stable below, unstable above (coupled poles)
    assert r.onset == pytest.approx(0.33) and r.offset == pytest.approx(0.31)
    assert r.width == pytest.approx(0.02) and r.width > r.step
    j = 1
    assert r.min_damping[j] == pytest.approx(0.0201, abs=5e-4) and not r.marginal[j]
    assert r.amplitude_down[j] > 2e6 and r.amplitude_up[j] < 100.0


def _result(up, down, zeta, wn=9000.0, **kw):
    n = len(up)
    a_up, a_dn = np.where(up, 3e4, 0.0), np.where(down, 3e4, 0.0)
    return HysteresisResult(parameter="d_1", values=np.linspace(10e-3, 9.4e-3, n), amplitude_up=a_up,
                            amplitude_down=a_dn, mean_up=np.full(n, 23e6), mean_down=np.full(n, 23e6),
                            converged_up=np.ones(n, bool), converged_down=np.ones(n, bool),
                            trend_up=np.ones(n), trend_down=np.ones(n), min_damping=np.asarray(zeta, float),
                            least_damped_frequency=np.full(n, wn), linear_boundaries=(9.7e-3,), **kw)


def test_verdict_rules():
    """Onset = first oscillating value forward, offset = last one backward; a hysteresis point
    counts only where the least damped pole's envelope would change by 2x or more within the
    longest dwell (zeta |p| max_dwell >= ln 2)."""
    zeta = [0.02, 0.01, 0.005, -0.005, -0.01]
    r = _result([0, 0, 0, 1, 1], [0, 0, 0, 1, 1], zeta)
    assert r.verdict == "supercritical" and r.width == 0.0 and r.onset == pytest.approx(9.55e-3)
    r = _result([0, 0, 0, 1, 1], [0, 1, 1, 1, 1], zeta)
    assert r.verdict == "subcritical" and r.offset == pytest.approx(9.85e-3) and r.width == pytest.approx(0.3e-3)
    # 5e-5 x 9000 rad/s x 0.8 s = 0.36 < ln 2: too close to the boundary to tell
    r = _result([0, 0, 0, 1, 1], [0, 0, 1, 1, 1], [0.02, 0.01, 5e-5, -0.005, -0.01])
    assert r.marginal.tolist() == [False, False, True, False, False] and r.verdict == "undetermined"
    assert _result([0] * 5, [0] * 5, zeta).verdict == "no oscillation"
    assert _result([1] * 5, [1] * 5, zeta).verdict == "always oscillating"
    # a decaying transient above the threshold is not an oscillation; a growing one below it is
    r = _result([0, 0, 0, 1, 1], [0, 0, 1, 1, 1], zeta)
    r.trend_down[2] = 0.8
    assert not r.oscillating_down[2] and r.verdict == "supercritical"
    r.amplitude_up[2], r.trend_up[2] = 50.0, 1.2
    assert r.oscillating_up[2] and r.onset == pytest.approx(9.7e-3)


def test_several_sweeps_in_one_batch_match_single_runs():
    from reliefvalve_lti import hysteresis_sweeps
    cases = [dict(parameter="d_r2", values=[0.26e-3, 0.22e-3], dwell=0.05),
             dict(parameter="flow", values=[from_lpm(60), from_lpm(90)], model="contrast", dwell=0.05)]
    both = hysteresis_sweeps(cases, executor="threads")
    for case, r in zip(cases, both):
        one = hysteresis_sweep(**case, executor="serial")
        np.testing.assert_array_equal(r.amplitude_up, one.amplitude_up)
        np.testing.assert_array_equal(r.amplitude_down, one.amplitude_down)
        assert r.verdict == one.verdict
    assert both[1].model == "contrast" and both[1].verdict == "no oscillation"
    # 50 ms dwells are too short at 0.22 mm: the 4 kPa oscillation is still settling after its
    # overshoot (trend < 1), which the verdict and the summary say instead of "no oscillation"
    assert both[0].unsettled[1] and both[0].verdict == "undetermined"
    assert "1 value(s) not settled within 0.2 s" in both[0].summary()
    with pytest.raises(ParameterError, match="unknown option 'dwel'"):
        hysteresis_sweeps([dict(parameter="d_r2", values=[1e-3, 0.9e-3], dwel=0.1)])


def test_a_dwell_too_short_for_the_slowest_mode_is_undetermined_not_subcritical():
    """Table 3 over 30, 75, 120 L/min is linearly stable (zeta_min about +0.11) but its slowest mode
    decays at about 350 1/s: after each change of the flow a 1 ms dwell (4 ms at most) still sees the
    transient, which used to read as a subcritical hysteresis.  exp(-350 x 4 ms) is far from the
    threshold's 5e-5, so every value is marginal and the verdict undetermined; a 50 ms dwell tells."""
    q = from_lpm(np.array([30.0, 75.0, 120.0]))
    short = hysteresis_sweep(parameter="flow", values=q, dwell=1e-3)
    assert np.all(short.min_damping > 0.1)
    assert np.all((short.slowest_rate > 300) & (short.slowest_rate < 400))
    assert short.marginal.all() and short.verdict == "undetermined"
    assert "3 value(s) marginal for a dwell of 0.004 s at most" in short.summary()
    d = short.to_dict()
    assert d["slowest_rate"] == pytest.approx(list(short.slowest_rate)) and d["units"]["slowest_rate"] == "1/s"
    long = hysteresis_sweep(parameter="flow", values=q, dwell=0.05)
    assert not long.marginal.any() and long.verdict == "no oscillation"


def test_slowest_rate_is_minus_the_largest_real_part_of_the_poles(supercritical):
    r = supercritical
    for v, rate in zip(r.values, r.slowest_rate):
        p = poles(ValveParameters().replace(d_r2=float(v)), flow=from_lpm(90), model="original")
        assert rate == pytest.approx(-float(np.max(p.real)), rel=1e-9)


def test_a_rated_flow_axis_is_shown_in_l_per_min():
    r = HysteresisResult(parameter="rated_flow", values=from_lpm(np.array([60.0, 90.0])),
                         amplitude_up=np.zeros(2), amplitude_down=np.zeros(2), mean_up=np.full(2, 2e7),
                         mean_down=np.full(2, 2e7), converged_up=np.ones(2, bool), converged_down=np.ones(2, bool),
                         trend_up=np.ones(2), trend_down=np.ones(2), min_damping=np.full(2, 0.1),
                         least_damped_frequency=np.full(2, 5e3), linear_boundaries=())
    assert r._fmt(from_lpm(30.0)) == "30 L/min" and "grid step 30 L/min" in r.summary()


def test_a_difference_only_at_unsettled_values_is_undetermined():
    """V_A = 20 mL, d_r2 0.3-0.5 mm with a 30 ms dwell: at 0.5 mm (zeta_min < 0) the forward branch
    is still building up (1.7 MPa, not settled within 0.12 s) when the backward one oscillates; that
    difference alone no longer reads as subcritical."""
    r = hysteresis_sweep(ValveParameters().replace(V_A="20 mL"), parameter="d_r2",
                         values=np.linspace(0.3e-3, 0.5e-3, 4), dwell=0.03)
    assert r.min_damping[-1] < 0 and r.unsettled[-1] and r.hysteresis_points[-1]
    assert not (r.hysteresis_points & ~r.unsettled & ~r.marginal).any()
    assert r.verdict == "undetermined" and "not settled within 0.12 s" in r.summary()
