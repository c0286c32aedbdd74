"""Design exploration: vectorised frequency metrics against python-control, sweeps, the trade-off
figure, and the recommendation checked by direct per-design evaluation at and just above it."""
import warnings

import control
import numpy as np
import pytest

import reliefvalve_lti as rv
from reliefvalve_lti import ValveParameters, recommend, orifice_tradeoff, parameter_sweep
from reliefvalve_lti import design, symbolic, margins
from reliefvalve_lti.errors import ReliefValveError, OperatingPointError, ParameterError
from reliefvalve_lti.linear_model import poles, state_space

DESIGNS = [(0.2e-3, 20 / 60e3), (0.4e-3, 90 / 60e3), (0.8e-3, 90 / 60e3), (1.6e-3, 120 / 60e3)]


def _batch():
    d = np.array([a for a, _ in DESIGNS])
    q = np.array([b for _, b in DESIGNS])
    return ValveParameters.batch(d_r2=d), q


def _loop_tf(p, q, loop):
    num, den = symbolic.loop_polynomials()[loop]
    op = rv.operating_point(p, q)
    return control.tf([float(v) for v in symbolic.numeric(tuple(num), p, op)],
                      [float(v) for v in symbolic.numeric(tuple(den), p, op)])


@pytest.mark.parametrize("loop", ["main-original", "pilot-original"])
def test_vectorised_loop_margins_equal_python_control(loop):
    b, q = _batch()
    mg = design.loop_margins(b, q, loop=loop)
    for k, (d, flow) in enumerate(DESIGNS):
        gm, pm, wpc, wgc = control.margin(_loop_tf(ValveParameters().replace(d_r2=d), flow, loop))
        assert mg["gain_margin"][k] == pytest.approx(20 * np.log10(gm), rel=1e-6, abs=1e-6)
        assert mg["phase_margin"][k] == pytest.approx(pm, rel=1e-6, abs=1e-6)
        assert mg["phase_crossover"][k] == pytest.approx(wpc, rel=1e-6)
        assert mg["gain_crossover"][k] == pytest.approx(wgc, rel=1e-6)


def test_loop_margins_of_a_system_with_known_margins():
    """python-control's own example system: L = 1/(s (s+1) (s+2)) (GM = 6 -> 15.56 dB at sqrt 2 rad/s)."""
    L = control.tf([1.0], [1.0, 3.0, 2.0, 0.0])
    gm, pm, wpc, wgc = control.margin(L)
    num = [np.array([1.0])]
    den = [np.array([1.0]), np.array([3.0]), np.array([2.0]), np.array([0.0])]
    w = design.DEFAULT_OMEGA[None, :]
    Lw = design._eval_loop(num, den, np.broadcast_to(w, (1, w.size)))
    assert 20 * np.log10(gm) == pytest.approx(20 * np.log10(6.0), rel=1e-9)
    # the grid + bisection route used by loop_margins reproduces the same crossover
    k = int(np.nonzero(np.sign(Lw.imag[0, :-1]) != np.sign(Lw.imag[0, 1:]))[0][0])
    wx = design._bisect_log(lambda ww: design._eval_loop(num, den, ww[:, None])[:, 0].imag,
                            np.array([w[0, k]]), np.array([w[0, k + 1]]))
    assert wx[0] == pytest.approx(np.sqrt(2.0), rel=1e-9) and wpc == pytest.approx(np.sqrt(2.0), rel=1e-9)


def test_pressure_loop_response_equals_state_space_frequency_response():
    b, q = _batch()
    w = np.logspace(0, 6, 25)
    T = design.pressure_loop_response(b, q, omega=w)
    for k, (d, flow) in enumerate(DESIGNS):
        p = ValveParameters().replace(d_r2=d)
        G = state_space(p, flow=flow)[0, 0](1j * w)
        np.testing.assert_allclose(T[k], 1 - 1j * w * p.V_A / p.E * G, rtol=1e-8, atol=1e-12)


def test_flow_bandwidth_equals_control_bandwidth_and_bandwidth_is_margins():
    b, q = _batch()
    fm = design.frequency_metrics(b, q)
    np.testing.assert_array_equal(fm["bandwidth"], margins.bandwidth(b, q))
    np.testing.assert_array_equal(fm["immunity"], margins.immunity(b, q))
    for k, (d, flow) in enumerate(DESIGNS):
        p = ValveParameters().replace(d_r2=d)
        G = state_space(p, flow=flow)[0, 0]
        T = control.minreal(1 - control.tf([p.V_A / p.E, 0.0], [1.0]) * G, verbose=False)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert fm["flow_bandwidth"][k] == pytest.approx(control.bandwidth(T), rel=1e-6)
        wb = np.logspace(np.log10(design.IMMUNITY_BAND[0]), np.log10(design.IMMUNITY_BAND[1]), 301)
        assert fm["flow_immunity"][k] == pytest.approx(-20 * np.log10(np.abs(T(1j * wb)).max()), rel=1e-6)


def test_evaluate_design_nan_where_main_is_seated():
    out = design.evaluate_design(ValveParameters(), np.array([0.5, 90.0]) / 60e3)
    for k in design.LINEAR_METRICS:
        assert np.isnan(out[k][0]) and np.isfinite(out[k][1]), k


@pytest.fixture(scope="module")
def sweep():
    return orifice_tradeoff(d_r2=np.linspace(0.2e-3, 2.0e-3, 10), flows=np.array([10.0, 50.0, 90.0, 120.0]) / 60e3,
                            executor="serial")


def test_sweep_worst_case_and_per_design_values(sweep):
    assert sweep.metrics["min_damping"].shape == (4, 10)
    z = np.empty((4, 10))
    for i, q in enumerate(sweep.flows):
        for j, d in enumerate(sweep.values):
            pl = poles(ValveParameters().replace(d_r2=d), flow=q)
            z[i, j] = np.min(-pl.real / np.abs(pl))
    np.testing.assert_allclose(sweep.metrics["min_damping"], z, rtol=1e-9)
    np.testing.assert_allclose(sweep.worst("min_damping"), z.min(axis=0), rtol=1e-9)
    np.testing.assert_array_equal(sweep.worst_flow("min_damping"), sweep.flows[np.argmin(z, axis=0)])
    np.testing.assert_array_equal(sweep.at_flow("min_damping", 90 / 60e3), sweep.metrics["min_damping"][2])


def test_tradeoff_findings_at_table3(sweep):
    """Computed findings: at Table 3 the smallest orifice is the least damped, the bandwidth of T
    grows with d_r2 and the high-frequency attenuation of T falls with it."""
    z = sweep.worst("min_damping")
    assert z[0] < 0 < z[1:].min()
    bw = sweep.worst("flow_bandwidth")
    assert bw[0] < bw[3] and bw[-1] > 2 * bw[0]
    imm = sweep.worst("flow_immunity")
    assert imm[1] > imm[-1] + 3.0


def test_sweep_any_parameter_and_errors():
    s = parameter_sweep(name="V_A", values=["20 mL", "1.5 L"], flows=[90 / 60e3], executor="serial")
    assert s.values == pytest.approx([20e-6, 1.5e-3])
    with pytest.raises(ParameterError, match="give the values"):
        parameter_sweep(name="V_A")
    with pytest.raises(ReliefValveError, match="no orifice R2"):
        parameter_sweep(name="d_r2", values=[1e-3], model="contrast")
    with pytest.raises(ParameterError, match="flows"):
        parameter_sweep(values=[1e-3], flows=[-1.0])


def test_tradeoff_plot_draws_the_worst_cases(sweep):
    axes, lines = sweep.plot()
    np.testing.assert_allclose(lines["min_damping"].get_ydata(), sweep.worst("min_damping"))
    np.testing.assert_allclose(lines["flow_bandwidth"].get_ydata(), sweep.worst("flow_bandwidth"))
    np.testing.assert_allclose(lines["min_damping@rated"].get_ydata(), sweep.at_flow("min_damping", 90 / 60e3))
    np.testing.assert_allclose(lines["min_damping"].get_xdata(), sweep.values * 1e3)
    assert "[mm]" in axes[2].get_xlabel()
    for ax in axes:
        assert ax.get_ylabel() and ax.get_title()
    import matplotlib.pyplot as plt
    plt.close("all")


def test_sweep_exports(sweep, tmp_path):
    d = sweep.to_dict()
    assert d["units"]["bandwidth"] == "rad/s" and len(d["worst_case"]["min_damping"]) == 10
    text = sweep.to_csv(tmp_path / "s.csv")
    assert len(text.splitlines()) == 1 + 40
    assert text.splitlines()[0].startswith("d_r2,flow,main_open,")


# -- recommendation ------------------------------------------------------------------------------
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


def test_recommendation_with_a_ripple_requirement():
    """Ripple limit (nonlinear): checked by direct simulation of the step at and just above."""
    from reliefvalve_lti.simulation import simulate_step
    p = ValveParameters().replace(V_A="20 mL")
    r = recommend(p, max_ripple=0.5e6, flow_range=(90 / 60e3, 90 / 60e3), d_r2_range=(0.3e-3, 1.0e-3),
                  n_grid=8, ripple_flows=1)
    assert r.feasible and r.limited_by == "requirement"
    te = design.simulation_end_time(p.replace(d_r2=r.d_r2), 90 / 60e3)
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


def test_nonlinear_metrics_match_simulate_step():
    from reliefvalve_lti.simulation import simulate_step
    out = design.nonlinear_metrics(ValveParameters.batch(d_r2=[0.8e-3, 1.6e-3]), 90 / 60e3)
    te = design.simulation_end_time(ValveParameters(), 90 / 60e3)
    for k, d in enumerate([0.8e-3, 1.6e-3]):
        m = simulate_step(ValveParameters().replace(d_r2=d), flow=90 / 60e3, t_end=te).metrics
        assert out["reach_time"][k] == pytest.approx(m["reach_time"], rel=1e-6)
        assert out["ripple"][k] == pytest.approx(m["ripple"], rel=1e-3, abs=1.0)
    assert out["sim_ok"].all()


def test_report_section_design(tmp_path, monkeypatch):
    """The 'design' report section on reduced grids: its three figures, its recommendation (equal to a
    direct recommend() call) and its verdict row with computed numbers."""
    from reliefvalve_lti.reproduction import Context
    from reliefvalve_lti.reproduction import design as section
    monkeypatch.setattr(section, "GRID", {"tradeoff_d_r2": 7, "flows": 3, "map_linear": 8, "map_nonlinear": 3})
    monkeypatch.setattr(section, "UNCERTAINTY_SAMPLES", 8)
    monkeypatch.setattr(section, "UNCERTAINTY_CANDIDATES", np.array([0.3e-3, 0.8e-3]))
    ctx = Context(tmp_path, quiet=True)
    s = section.build(ctx)
    assert set(s.figures) == {"tradeoff_dr2.png", "stability_map_dr2_VA.png", "uncertainty_dr2.png"}
    for name in s.figures:
        assert (tmp_path / name).stat().st_size > 20_000
    lo, hi = design.default_flow_range(ValveParameters())
    r = recommend(min_damping=section.REQUIRED_DAMPING, max_ripple=section.MAX_RIPPLE, flow_range=(lo, hi),
                  ripple_flows=section.RIPPLE_FLOWS)
    assert r.summary() in s.body and r.summary() in s.readme
    (v,) = s.verdicts
    assert v.verdict == "differs" and "0.2 mm" in v.toolkit
    sweep = ctx.cache["design_tradeoff"]
    assert f"{sweep.worst('min_damping')[0]:.4f}" in s.body
    import matplotlib.pyplot as plt
    plt.close("all")
