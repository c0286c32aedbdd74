"""Calibration: fits to synthetic traces with known parameters (own and independent solver), fits to
reported metrics checked against the chamber-A charging bound of Eq. (8), the CLI and the report section."""
import math
import warnings

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.calibration import (calibrate, fit_metrics, MetricTarget, CalibrationWarning, noise_level,
                                         default_bounds)
from reliefvalve_lti.cli import main
from reliefvalve_lti.errors import ParameterError
from reliefvalve_lti.simulation import simulate_step, charging_time_bound
from reliefvalve_lti.traces import Trace, read_trace

TRUE = {"V_A": 0.3e-3, "E": 1.2e9}
"""The known parameters of the synthetic traces: 300 mL, 1.2 GPa (start of every fit: Table 3, 1500 mL, 0.8 GPa)."""

STEP = {"kind": "step", "t_step": 0.05}


@pytest.fixture(scope="module")
def true_params():
    return ValveParameters().replace(**TRUE)


@pytest.fixture(scope="module")
def own_trace(true_params):
    """0.15 s step by the toolkit's compiled solver, p_s, x, y at 100 kHz, 0.5 % Gaussian noise."""
    r = simulate_step(true_params, model="original", t_end=0.15)
    return Trace.from_simulation(r, ("p_s", "x", "y"), noise=0.005, seed=11)


@pytest.fixture(scope="module")
def two_parameter_fit(own_trace):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = calibrate(ValveParameters(), own_trace, free=("V_A", "E"), scenario=STEP)
    return res, w


@pytest.mark.slow
def test_synthetic_trace_gives_back_V_A_and_E(two_parameter_fit):
    """Known V_A, E + 0.5 % noise: both inside their 95 % intervals, intervals narrower than 5 %."""
    res, _ = two_parameter_fit
    for name, value in TRUE.items():
        est = res.estimates[name]
        assert est.contains(value), (name, est)
        assert est.rel_width < 0.05, (name, est.rel_width)
        assert est.initial == getattr(ValveParameters(), name)
    # the fit explains the data down to the noise: rms residual / estimated noise within 3 % of 1
    for c, d in res.residuals.items():
        assert abs(d["rms"] / d["noise"] - 1.0) < 0.03, (c, d)
        assert d["rms_initial"] > 20 * d["rms"]
    assert res.success and res.cost < 1e-3 * res.cost_initial
    # the estimated noise is the 0.5 % that was added (of max|channel|)
    assert abs(res.residuals["p_s"]["noise"] / (0.005 * np.max(np.abs(res.fitted["p_s"]))) - 1) < 0.05


def test_two_parameter_fit_is_cheap_in_simulations(two_parameter_fit):
    """Global stage (12 points) + one local fit + 4 runs of the final central-difference Jacobian."""
    res, _ = two_parameter_fit
    assert res.n_starts == 13
    assert res.n_simulations <= 150


def test_V_A_and_E_correlation_is_reported(two_parameter_fit):
    """p_s is charged at E Q / V_A (Eq. 8): the data mainly see V_A / E, corr(ln V_A, ln E) near +1."""
    res, w = two_parameter_fit
    assert res.correlation[0, 1] > 0.99 and res.correlation[0, 1] == res.correlation[1, 0]
    assert any("V_A and E are strongly correlated" in str(x.message) for x in w if x.category is CalibrationWarning)
    # standard error and interval are consistent: the interval is exp(ln v +- t se/v)
    e = res.estimates["V_A"]
    assert math.isclose(math.log(e.high / e.value), -math.log(e.low / e.value), rel_tol=1e-9)
    assert math.isclose(math.log(e.high / e.value), 1.96 * e.std_error / e.value, rel_tol=1e-3)


@pytest.mark.slow
def test_three_parameters_one_poorly_identifiable_warns(own_trace):
    """V_C (chamber C, microsecond time constants) barely shows in p_s, x, y: the fit warns that it
    correlates with E, and its interval is wide."""
    with pytest.warns(CalibrationWarning) as w:
        res = calibrate(ValveParameters(), own_trace, free=("V_A", "E", "V_C"), scenario=STEP)
    msgs = [str(x.message) for x in w]
    assert any("E and V_C are strongly correlated" in m for m in msgs), msgs
    assert abs(res.correlation[1, 2]) > 0.95
    assert res.estimates["V_C"].rel_width > 0.5
    assert all(m in res.warnings for m in msgs)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::reliefvalve_lti.calibration.CalibrationWarning")
def test_trace_from_scipy_stiff_solver_is_fitted_as_well(true_params):
    """Independent route: LSODA on the plain right-hand side, the flow column driving the fit
    (profile from samples, no scenario given)."""
    r = simulate_step(true_params, model="original", t_end=0.15, method="LSODA", rtol=1e-8, atol=1e-9)
    tr = Trace.from_simulation(r, ("p_s", "x", "y"), noise=0.005, seed=5, with_flow=True)
    res = calibrate(ValveParameters(), tr, free=("V_A", "E"))
    for name, value in TRUE.items():
        est = res.estimates[name]
        assert est.contains(value), (name, est)
        assert est.rel_width < 0.05
    for d in res.residuals.values():
        assert abs(d["rms"] / d["noise"] - 1.0) < 0.03


def test_reach_time_target_matches_the_charging_bound():
    """One reach time, V_A free: the fitted V_A is within 3 % of the Eq. (8) bound V_A = E Q t / (0.98 p_s)
    (the bound is nearly attained: chamber A charges at almost the whole pump flow)."""
    target = MetricTarget("reach_time", 9.9e-3, 0.05e-3, case="contrast")
    res = fit_metrics(None, [target], free=("V_A",), cases={"contrast": {"model": "contrast"}},
                      bounds={"V_A": (1e-5, 5e-3)})
    assert res.reproduced and abs(res.achieved[0] - 9.9e-3) < 0.05e-3
    v = res.estimates["V_A"].value
    p = ValveParameters()
    v_bound = p.V_A * 9.9e-3 / charging_time_bound(p)
    assert 0.97 < v / v_bound <= 1.0
    # with as many targets as parameters the interval follows the target's sigma: 0.05 ms of 9.9 ms
    assert 0.5 * 0.0101 < res.estimates["V_A"].rel_width < 2 * 0.0101 * 1.96


def test_static_target_does_not_determine_a_volume():
    """The final pressure is the static operating point (Eqs. 1-7), where V_A does not appear: the
    fit warns that the data hardly determine V_A, and its interval is unbounded."""
    with pytest.warns(CalibrationWarning) as w:
        res = fit_metrics(None, [MetricTarget("final_p_s", 23.0e6, 0.05e6)], free=("V_A",), starts=0)
    msgs = [str(x.message) for x in w]
    assert any(m.startswith("the data hardly determine V_A") for m in msgs), msgs
    assert any(m.startswith("the targets are not met within their sigma (largest |residual| 2.37") for m in msgs)
    est = res.estimates["V_A"]
    assert est.high / est.value > 1e6 and est.low / est.value < 1e-6
    assert abs(res.achieved[0] - 23.118699e6) < 1e3          # the Table 3 operating point at 90 L/min


@pytest.mark.filterwarnings("ignore::reliefvalve_lti.calibration.CalibrationWarning")
def test_metric_targets_of_a_known_set_give_it_back(true_params):
    """Reach time and overshoot simulated at the known set, two valves: V_A and E recovered."""
    cases = {"o": {"model": "original"}, "c": {"model": "contrast"}}
    m = {k: simulate_step(true_params, model=c["model"]).metrics for k, c in cases.items()}
    targets = [MetricTarget(metric, m[k][metric], sig, case=k) for k in cases
               for metric, sig in (("reach_time", 1e-6), ("overshoot", 1e-4))]
    res = fit_metrics(None, targets, free=("V_A", "E"), cases=cases)
    assert res.reproduced
    for name, value in TRUE.items():
        assert abs(res.estimates[name].value / value - 1) < 0.02


def test_result_file_reads_back_and_plots(two_parameter_fit, tmp_path):
    res, _ = two_parameter_fit
    text = res.to_toml()
    assert text.startswith("# fitted by reliefvalve_lti calibration")
    assert "# V_A = " in text and "(95 %)" in text and "# correlation(V_A, E)" in text
    f = tmp_path / "fitted.toml"
    f.write_text(text)
    back = ValveParameters.from_toml(f)
    assert math.isclose(back.V_A, res.params.V_A, rel_tol=1e-9)
    assert math.isclose(back.E, res.params.E, rel_tol=1e-9)
    axs = res.plot()
    assert len(axs) == 6                          # response + residual panel per channel
    fitted_line = [ln for ln in axs[0].get_lines() if ln.get_label() == "fitted"][0]
    np.testing.assert_allclose(fitted_line.get_ydata(), res.fitted["p_s"] / 1e6)


@pytest.mark.parametrize("kwargs, needle", [
    ({"free": ("V_a",)}, "unknown parameter 'V_a'"),
    ({"free": ()}, "no parameter to fit"),
    ({"free": ("V_A", "V_A")}, "names a parameter twice"),
    ({"bounds": {"V_A": (1e-3, 2e-3)}}, "starting value V_A = 0.0015 lies outside"),   # Table 3 is 1.5 L: inside
    ({"bounds": {"d_r2": (1e-4, 1e-3)}}, "'d_r2' is not a free parameter"),
    ({"bounds": {"E": (2e9, 1e9)}}, "must satisfy 0 < low < high"),
    ({"circuit": object()}, "circuit: expected a Circuit or None, got object"),
    ({"weights": {"q": 1}}, "'q' is not a channel"),
    ({"weights": {"y": 1}}, "the trace has no channel 'y'"),
    ({"weights": {"p_s": 0}}, "every channel has weight 0"),
    ({"scenario": None}, "the trace has no flow column"),
    ({"scenario": {"kind": "pulse"}}, "kind 'pulse' is not 'step' or 'ramp'"),
    ({"scenario": {"kind": "step", "t_rise": 1}}, "unknown option(s) ['t_rise']"),
    ({"model": "contra"}, "model: 'contra' is not 'original' or 'contrast'"),
])
def test_bad_arguments_raise_one_line_errors(kwargs, needle):
    t = np.linspace(0, 0.1, 101)
    tr = Trace(t=t, channels={"p_s": np.full(101, 2e7)})
    kw = {"scenario": STEP, **kwargs}
    if "bounds" in kwargs and "V_A" in kwargs["bounds"] and kwargs["bounds"]["V_A"] == (1e-3, 2e-3):
        kw["bounds"] = {"V_A": (2e-3, 3e-3)}
    with pytest.raises(ParameterError) as exc:
        calibrate(ValveParameters(), tr, **kw)
    assert needle.replace("0.0015 lies", "0.0015 lies") in str(exc.value) and "\n" not in str(exc.value)


def test_bad_solver_option_is_reported_not_fitted_around():
    from reliefvalve_lti.errors import SimulationError
    tr = Trace(t=np.linspace(0, 0.1, 101), channels={"p_s": np.full(101, 2e7)})
    with pytest.raises(SimulationError, match="method: 'euler' is not one of"):
        calibrate(ValveParameters(), tr, scenario=STEP, solver={"method": "euler"})


def test_default_bounds_and_noise_level():
    """Factor 10 each side, coefficients capped at 1; noise of white noise on a smooth signal."""
    b = default_bounds(ValveParameters(), ("V_A", "C_d1"))
    assert b["V_A"] == pytest.approx((1.5e-4, 1.5e-2))
    assert b["C_d1"] == pytest.approx((0.065, 1.0))
    rng = np.random.default_rng(3)
    t = np.linspace(0, 0.15, 15001)
    y = 2e7 * (1 - np.exp(-t / 0.01)) + 1e5 * rng.standard_normal(t.size)
    assert abs(noise_level(y) / 1e5 - 1) < 0.03


@pytest.fixture(scope="module")
def cli_trace(tmp_path_factory, true_params):
    d = tmp_path_factory.mktemp("fit")
    r = simulate_step(true_params, model="original", t_end=0.1)
    Trace.from_simulation(r, ("p_s", "x"), every=5, noise=0.005, seed=2, with_flow=True).to_csv(d / "trace.csv")
    return d


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::reliefvalve_lti.calibration.CalibrationWarning")
def test_cli_fit_writes_the_parameter_file(cli_trace, capsys):
    d = cli_trace
    rc = main(["fit", str(d / "trace.csv"), "--free", "V_A,E", "--bounds", "V_A=0.1:3L", "--out",
               str(d / "fitted.toml"), "--png", str(d / "fit.png")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "V_A" in out and "95 % low" in out and "wrote" in out
    back = ValveParameters.from_toml(d / "fitted.toml")
    assert abs(back.V_A / TRUE["V_A"] - 1) < 0.05 and abs(back.E / TRUE["E"] - 1) < 0.05
    assert (d / "fit.png").stat().st_size > 10_000
    assert "strongly correlated" in err                      # the warning, on stderr
    assert read_trace(d / "trace.csv").flow is not None


@pytest.mark.parametrize("argv, needle", [
    (["--bounds", "V_A=3L:0.1L"], "--bounds: 'V_A=3L:0.1L' must give 0 < LO < HI"),
    (["--bounds", "V_A"], "is not NAME=LO:HI"),
    (["--bounds", "d_r2=1mm:2mm"], "'d_r2' is not a free parameter"),
    (["--bounds", "V_A=0.1kg:3kg"], "unit 'kg' in '0.1kg' has the wrong dimension"),
    (["--free", "V_x"], "unknown parameter 'V_x'"),
    (["--starts", "many"], "--starts: 'many' is not a whole number"),
])
def test_cli_bad_input_exit_2_one_line_nothing_written(cli_trace, capsys, argv, needle):
    out_file = cli_trace / "bad.toml"
    rc = main(["fit", str(cli_trace / "trace.csv"), "--out", str(out_file)] + argv)
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1 and needle in err, err
    assert not out_file.exists()


def test_cli_bad_trace_file(tmp_path, capsys):
    (tmp_path / "t.csv").write_text("t [s],p_s [MPa]\n0,1\n1,2\n1,3\n2,4\n")
    rc = main(["fit", str(tmp_path / "t.csv"), "--out", str(tmp_path / "f.toml")])
    _, err = capsys.readouterr()
    assert rc == 2 and err.count("\n") == 1 and "line 4: time 1 s does not increase" in err
    assert not (tmp_path / "f.toml").exists()


@pytest.mark.slow
def test_report_section_numbers_come_from_the_code(tmp_path):
    """The section on a reduced map: every V_A in its table is the fit's, the verdict follows the fit,
    and an independent fit_metrics call reproduces a table entry."""
    from reliefvalve_lti.reproduction import Context
    from reliefvalve_lti.reproduction import calibration as sec
    ctx = Context(tmp_path, quiet=True)
    s = sec.build(ctx, grid=(8, 5))
    c = ctx.cache["calibration"]
    assert (tmp_path / "calibration_paper_numbers.png").stat().st_size > 10_000
    for key in sec.CASES:
        for E in sec.E_PROBES:
            est = c["per_case"][key][E].estimates["V_A"]
            assert f"{est.value * 1e6:.4g} mL [{est.low * 1e6:.4g} mL, {est.high * 1e6:.4g} mL]" in s.body
    joint = c["joint"]
    assert ("No parameter set of the box reproduces the three reach times at once" in s.body) == (not joint.reproduced)
    assert f"differ by at most {100 * c['max_spread']:.1f} %" in s.body
    # an independent call gives the same V_A for the d_r2 = 0.8 mm valve at E = 0.8 GPa
    target = MetricTarget("reach_time", 31.6e-3, sec.TIME_SIGMA, case="d_r2=0.8mm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        again = fit_metrics(ValveParameters().replace(E=0.8e9), [target], free=("V_A",),
                            cases={"d_r2=0.8mm": sec.CASES["d_r2=0.8mm"]}, bounds={"V_A": sec.V_A_RANGE}, starts=4)
    assert math.isclose(again.values["V_A"], c["per_case"]["d_r2=0.8mm"][0.8e9].values["V_A"], rel_tol=1e-9)
    # the paper's 31.6 ms needs about the Table 3 volume at 0.8 GPa (charging bound 1674 mL, Eq. 8)
    assert 1.5e-3 < again.values["V_A"] < 1.7e-3
    amp = c["amplitude"]
    assert f"{amp.achieved[1] / 1e6:.3g} MPa for the contrast valve" in s.body


@pytest.mark.slow
def test_intervals_cover_the_true_value_at_their_level(true_params):
    """20 noise realisations, V_A free (E known): the 95 % interval holds the true V_A in at least 16
    (binomial(20, 0.95): P(<= 15) = 0.3 %), and the scatter of the estimates matches the standard error."""
    r = simulate_step(true_params, model="original", t_end=0.1)
    start = true_params.replace(V_A=1.3 * TRUE["V_A"])
    values, errors, covered = [], [], 0
    for seed in range(20):
        tr = Trace.from_simulation(r, ("p_s",), every=10, noise=0.005, seed=100 + seed)
        res = calibrate(start, tr, free=("V_A",), scenario=STEP, starts=0)
        est = res.estimates["V_A"]
        values.append(est.value)
        errors.append(est.std_error)
        covered += est.contains(TRUE["V_A"])
    assert covered >= 16, covered
    ratio = np.std(values, ddof=1) / np.mean(errors)
    assert 0.6 < ratio < 1.5, ratio


def test_ramp_trace_of_the_contrast_valve(true_params):
    """The ramp scenario (Fig. 15 type, 0 -> 90 L/min in 0.1 s) and the contrast valve: V_A recovered."""
    from reliefvalve_lti.simulation import simulate_ramp
    r = simulate_ramp(true_params, model="contrast", t_ramp=0.1, t_hold=0.03)
    tr = Trace.from_simulation(r, ("p_s",), every=5, noise=0.005, seed=3)
    res = calibrate(ValveParameters().replace(E=TRUE["E"]), tr, free=("V_A",), model="contrast",
                    scenario={"kind": "ramp", "t_ramp": 0.1, "t_hold": 0.03})
    est = res.estimates["V_A"]
    assert est.contains(TRUE["V_A"]) and est.rel_width < 0.01
    assert res.model == "contrast" and not res.warnings


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::reliefvalve_lti.calibration.CalibrationWarning")
def test_limit_cycle_is_fitted_by_its_metrics():
    """A valve ringing in a limit cycle (V_A = 30 mL, E = 1.2 GPa: ~2 MPa at ~0.8 kHz) is fitted by its
    ripple, oscillation frequency and reach time (the route the calibrate Notes recommend)."""
    true = ValveParameters().replace(V_A=0.03e-3, E=1.2e9)
    m = simulate_step(true, model="original").metrics
    assert m["ripple"] > 1e6 and 4e3 < m["oscillation_frequency"] < 6e3
    targets = [MetricTarget(k, m[k], 0.01 * m[k]) for k in ("ripple", "oscillation_frequency", "reach_time")]
    res = fit_metrics(None, targets, free=("V_A", "E"), bounds={"V_A": (5e-6, 3e-3), "E": (0.2e9, 3e9)})
    assert res.reproduced
    assert abs(res.values["V_A"] / 0.03e-3 - 1) < 0.01 and abs(res.values["E"] / 1.2e9 - 1) < 0.01


@pytest.mark.slow
def test_fit_of_the_valve_in_its_circuit():
    """A synthetic trace of the valve fed through a 2 m line (V_A 300 mL, 0.5 % noise): the fit
    with circuit= gives V_A back inside its 95 % interval; the isolated valve fitted to the same
    trace does not explain it (the line's volume and waves are missing)."""
    from reliefvalve_lti.circuit import Circuit
    line = Circuit(line_length=2.0)
    true = ValveParameters().replace(V_A=0.3e-3)
    tr = Trace.from_simulation(simulate_step(true, t_end=0.1, circuit=line), ("p_s",), every=10, noise=0.005, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        res = calibrate(ValveParameters(), tr, free=("V_A",), scenario=STEP, circuit=line, starts=4)
        alone = calibrate(ValveParameters(), tr, free=("V_A",), scenario=STEP, starts=4)
    est = res.estimates["V_A"]
    assert est.contains(0.3e-3) and est.rel_width < 0.05, est
    assert abs(res.residuals["p_s"]["rms"] / res.residuals["p_s"]["noise"] - 1.0) < 0.1     # at the noise level
    assert alone.residuals["p_s"]["rms"] > 3 * res.residuals["p_s"]["rms"]


def test_a_start_outside_the_bounds_says_how_to_start_inside():
    from reliefvalve_lti.calibration import _check_free
    from reliefvalve_lti.errors import ParameterError
    with pytest.raises(ParameterError, match=r"V_A = 0.0015 lies outside its bounds \(0.002, 0.003\) \[SI\]; "
                                             r"start inside them \(CLI: --set V_A=\.\.\.\) or widen them"):
        _check_free(ValveParameters(), ("V_A",), {"V_A": (2e-3, 3e-3)})
    assert _check_free(ValveParameters(V_A=2.5e-3), ("V_A",), {"V_A": (2e-3, 3e-3)})[1]["V_A"] == (2e-3, 3e-3)
