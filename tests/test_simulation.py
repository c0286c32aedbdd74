"""Nonlinear simulation (Eqs. 8-18): convergence, independent routes, seats, ramp vs static,
linear vs nonlinear, metrics, batches, failures, and the comparison with Sec. 5 of the paper."""
import json
import math

import numpy as np
import pytest

from reliefvalve_lti import (ValveParameters, operating_point, state_matrices, RATED_FLOW, SimulationError,
                             simulate_step, simulate_ramp, simulate_batch, simulate, FlowProfile,
                             step_metrics, cracking_pressures)
from reliefvalve_lti import simulation as sim
from reliefvalve_lti.simulation.dormand_prince import stability_function
from reliefvalve_lti.reproduction.simulation import paper_comparison
from reliefvalve_lti.paper_values import RESPONSE_TIMES, FLUCTUATION_AMPLITUDES
from reliefvalve_lti.units import from_lpm

MODELS = ["original", "contrast"]
L = from_lpm(1.0)   # 1 L/min in m^3/s


@pytest.fixture(scope="module", autouse=True)
def compiled():
    """Compile (or load from the numba cache) the kernels once for the module."""
    return sim.warm_up()


@pytest.fixture(scope="module")
def steps():
    """Table 3 steps 0 -> 90 L/min at 50 ms, both valves, and the stiffest case d_r2 = 1.6 mm."""
    p = ValveParameters()
    return {"original": simulate_step(p, model="original"), "contrast": simulate_step(p, model="contrast"),
            "1.6mm": simulate_step(p.replace(d_r2=1.6e-3), model="original")}


def _err(a, b):
    return float(np.max(np.abs(a.p_s - b.p_s)) / abs(b.metrics["final_p_s"]))


# -- convergence and independent routes ---------------------------------------------------------
@pytest.mark.parametrize("case", ["original", "contrast", "1.6mm"])
def test_convergence_against_tight_reference(steps, case):
    """Default tolerances: error <= 0.1 % of the final p_s (issue 4); measured ~1e-7, asserted 1e-5.
    Tightening the tolerance reduces the error (convergence)."""
    r = steps[case]
    p = r.params
    ref = simulate_step(p, model=r.model, rtol=1e-11, atol=1e-11)
    e_default = _err(r, ref)
    assert e_default < 1e-5
    errs = [_err(simulate_step(p, model=r.model, rtol=t, atol=t), ref) for t in (1e-3, 1e-5, 1e-8)]
    assert errs[0] < 1e-3                     # even rtol = 1e-3 meets the 0.1 % target
    assert errs[0] > errs[1] > errs[2]
    for q in ("x", "y"):
        assert np.max(np.abs(getattr(r, q) - getattr(ref, q))) < 1e-4 * np.max(getattr(ref, q))


@pytest.mark.parametrize("model", MODELS)
def test_compiled_solver_equals_scipy_radau(model):
    """Independent route: scipy Radau on the plain-Python RHS with terminal seat events."""
    a = simulate_step(model=model, rtol=1e-9, atol=1e-9)
    b = simulate_step(model=model, method="Radau", rtol=1e-9, atol=1e-9)
    assert _err(a, b) < 1e-7
    for q in ("x", "y"):
        assert np.max(np.abs(getattr(a, q) - getattr(b, q))) < 1e-5 * np.max(getattr(b, q))
    assert a.metrics["reach_time"] == pytest.approx(b.metrics["reach_time"], abs=1e-7)


def test_lsoda_route_runs_and_agrees(steps):
    r = simulate_step(method="LSODA", rtol=1e-6, atol=1e-6)
    assert _err(r, steps["original"]) < 1e-5
    assert r.metrics["reach_time"] == pytest.approx(steps["original"].metrics["reach_time"], abs=1e-6)
    assert r.solver["method"] == "LSODA" and r.solver["n_fev"] >= r.solver["n_steps"] > 0


# -- the step from rest: physics --------------------------------------------------------------
@pytest.mark.parametrize("model", MODELS)
def test_step_settles_at_the_static_operating_point(steps, model):
    r = steps[model]
    op = operating_point()
    assert r.p_s[-1] == pytest.approx(op.p_s, rel=1e-7)
    assert r.x[-1] == pytest.approx(op.x, rel=1e-6)
    assert r.y[-1] == pytest.approx(op.y, rel=1e-6)
    assert r.metrics["final_p_s"] == pytest.approx(op.p_s, rel=1e-7)


@pytest.mark.parametrize("model", MODELS)
def test_rest_before_the_step_and_no_poppet_below_its_seat(steps, model):
    r = steps[model]
    before = r.t < 0.05
    assert np.all(r.states[before] == 0.0)
    assert np.min(r.y) >= 0.0 and np.min(r.x) >= 0.0
    assert r.solver["n_events"] <= 10              # lift-offs, no chatter


@pytest.mark.parametrize("model", MODELS)
def test_no_leak_while_seated(steps, model):
    """While both poppets are seated every pumped volume is stored by compressibility:
    Q (t - t_step) = (V_A p_s + V_B p_b + V_C p_c) / E (Eqs. 8, 13, 14 summed)."""
    r = steps[model]
    p = r.params
    t_open = r.t[np.argmax(r.x > 0)]
    sel = (r.t > 0.05) & (r.t < t_open - 1e-4)
    # the pilot lifts once the pumped volume has raised all chambers to its cracking pressure
    # (the R1 drop is ~1e-3 of it): t = (V_A + V_B + V_C) p_crack / (E Q), within one 10 us sample
    charge = (p.V_A + p.V_B + p.V_C) * cracking_pressures(p).pilot / (p.E * RATED_FLOW)
    assert t_open - 0.05 == pytest.approx(charge, abs=2e-5)
    if model == "original":
        stored = (p.V_A * r.p_s + p.V_B * r.p_b + p.V_C * r.p_c) / p.E
    else:
        stored = (p.V_A * r.p_s + (p.V_B + p.V_C) * r.p_c) / p.E
    pumped = RATED_FLOW * (r.t - 0.05)
    assert np.allclose(stored[sel], pumped[sel], rtol=1e-7)
    # the pilot lifts exactly at its cracking pressure (seat event located in time)
    i = np.argmax(r.x > 0)
    assert r.p_c[i] == pytest.approx(cracking_pressures(p).pilot, rel=1e-4)


def test_main_stays_seated_below_main_stage_opening_flow():
    """Below 1.22 L/min (Table 3) the static solution has the main poppet seated: so has the simulation."""
    cr = cracking_pressures()
    q = 0.6 * cr.main_flow
    r = simulate_step(flow=q, t_step=0.0, t_end=6.0, dt_out=1e-3)    # chamber A charges for ~3 s
    assert np.all(r.y == 0.0)
    op = operating_point(flow=q)
    assert not op.main_open
    assert r.p_s[-1] == pytest.approx(op.p_s, rel=1e-5)
    assert r.x[-1] == pytest.approx(op.x, rel=1e-4)


def test_start_from_equilibrium_with_main_seated():
    """A run started at a low-flow equilibrium (main seated) stays there while the flow is held."""
    q = 0.5 * L
    r = simulate(profile=FlowProfile((0.0, 0.05), (q, q)), dt_out=1e-4)
    op = operating_point(flow=q)
    assert np.all(r.y == 0.0)
    assert np.allclose(r.p_s, op.p_s, rtol=1e-9)


# -- ramp vs static ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ramps():
    return {m: simulate_ramp(model=m, t_ramp=1.0) for m in MODELS}


@pytest.mark.parametrize("model", MODELS)
def test_slow_ramp_follows_the_static_curve(ramps, model):
    """Above 30 L/min (after chamber A has charged) a 1 s ramp stays within 0.05 % of Eqs. (1)-(7)."""
    r = ramps[model]
    assert r.static_deviation(30 * L) < 5e-4


@pytest.mark.parametrize("model", MODELS)
def test_ramp_lag_equals_the_linear_prediction(ramps, model):
    """The ramp's lag behind the static curve is the linear model's ramp error rate * C A^-2 B
    (first moment of G(s) = p_s/Q) within 1 %: a nonlinear vs linear cross-check."""
    r = ramps[model]
    rate = RATED_FLOW / 1.0
    for q in (45 * L, 60 * L, 75 * L):
        i = int(np.argmin(np.abs(r.flow - q)))
        lag = operating_point(flow=r.flow[i]).p_s - r.p_s[i]
        m = state_matrices(flow=r.flow[i], model=model)
        pred = float((m.C[0] @ np.linalg.solve(m.A, np.linalg.solve(m.A, m.B)))[0]) * rate
        assert lag == pytest.approx(pred, rel=0.01)


def test_ramp_metrics_window_at_the_final_flow(ramps):
    r = ramps["original"]
    assert r.flow[-1] == RATED_FLOW
    assert r.metrics["final_p_s"] == pytest.approx(operating_point().p_s, rel=1e-6)


# -- linear vs nonlinear ----------------------------------------------------------------------------
@pytest.mark.parametrize("model", MODELS)
def test_small_step_matches_the_linear_model(model):
    """A 1 % flow step at the operating point: nonlinear = linear within 1 % of the deviation."""
    c = sim.linear_step_comparison(model=model, rel_step=0.01)
    for q in ("p_s", "y", "x"):
        assert c["rel_error"][q] < 0.01, q
    assert c["final_p_s_nonlinear"] == pytest.approx(c["final_p_s_static"], rel=1e-9)


# -- metrics -----------------------------------------------------------------------------------------
def _numpy_metrics(t, p, t0, window):
    """Reference implementation of the metric definitions (module docstring), plain NumPy."""
    win = t >= t[-1] - window - 1e-12
    final = p[win].mean()
    ripple = np.ptp(p[win])
    a = t >= t0
    ta, pa = t[a], p[a]
    peak = pa.max()
    start = p[t <= t0][-1] if np.any(t <= t0) else pa[0]      # the level at the step
    down = start > final                                    # downward step: mirrored about final
    thr = final + 0.02 * (start - final) if down else 0.98 * final
    hit = pa <= thr if down else pa >= thr
    i = int(np.argmax(hit)) if np.any(hit) else None
    reach = math.nan if i is None else (ta[0] - t0 if i == 0 else
                                        ta[i - 1] + (thr - pa[i - 1]) / (pa[i] - pa[i - 1]) * (ta[i] - ta[i - 1]) - t0)
    out = np.nonzero(np.abs(pa - final) > 0.02 * abs(final))[0]
    if len(out) == 0:
        settle = 0.0
    elif ta[out[-1]] >= t[win][0]:                          # leaves the band in the final window
        settle = math.nan
    else:
        j = out[-1]
        edge = final + np.sign(pa[j] - final) * 0.02 * abs(final)
        settle = ta[j] + np.clip((edge - pa[j]) / (pa[j + 1] - pa[j]), 0, 1) * (ta[j + 1] - ta[j]) - t0
    over = (final - pa.min()) if down else (peak - final)
    return {"final_p_s": final, "ripple": ripple, "peak_p_s": peak, "reach_time": reach, "settling_time": settle,
            "overshoot": max(over, 0) / abs(final)}


def test_metrics_of_a_first_order_response():
    t = np.linspace(0, 0.2, 20001)
    tau = 3e-3
    p = 2e7 * (1 - np.exp(-np.maximum(t - 0.05, 0) / tau))
    m = step_metrics(t, p, t_step=0.05)
    assert m["reach_time"] == pytest.approx(tau * math.log(50), rel=1e-4)     # 98 %
    assert m["settling_time"] == pytest.approx(tau * math.log(50), rel=1e-4)  # monotone: same band
    assert m["overshoot"] == 0.0 and m["ripple"] < 1e-3
    assert math.isnan(m["oscillation_frequency"])


def test_metrics_of_a_damped_and_a_sustained_oscillation():
    t = np.linspace(0, 0.15, 15001)
    wn, zeta = 2000.0, 0.2
    wd = wn * math.sqrt(1 - zeta ** 2)
    s = np.maximum(t - 0.05, 0)
    p = 2e7 * (1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * s)))
    m = step_metrics(t, p, t_step=0.05)
    assert m["overshoot"] == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=1e-3)
    assert math.isnan(m["oscillation_frequency"])               # it decays
    w = 2 * math.pi * 850.0
    q = 2e7 + 1e6 * np.sin(w * t)
    m2 = step_metrics(t, q, t_step=0.05)
    assert m2["ripple"] == pytest.approx(2e6, rel=1e-3)
    assert m2["oscillation_frequency"] == pytest.approx(w, rel=1e-3)
    assert m2["final_p_s"] == pytest.approx(2e7, rel=1e-4)


def test_a_sustained_oscillation_has_no_settling_time():
    """p_s oscillating +/- 5 % about its mean to the end of the run leaves the +/- 2 % band in the
    final window: not settled (NaN), not the time of its last entry into the band."""
    t = np.linspace(0, 0.15, 15001)
    p = 2e7 * (1 - np.exp(-np.maximum(t - 0.05, 0) / 3e-3)) + np.where(t > 0.05, 1e6 * np.sin(2 * np.pi * 900 * t), 0)
    m = step_metrics(t, p, t_step=0.05)
    assert math.isnan(m["settling_time"])
    assert m["ripple"] == pytest.approx(2e6, rel=2e-3)
    q = 2e7 * (1 - np.exp(-np.maximum(t - 0.05, 0) / 3e-3))            # the same without the oscillation settles
    assert step_metrics(t, q, t_step=0.05)["settling_time"] == pytest.approx(3e-3 * math.log(50), rel=1e-4)


def test_metrics_of_a_downward_step():
    """From 26 MPa down to 20 MPa, first order (tau = 2 ms): reached when 2 % of the step is left,
    -ln(0.02) tau after the step, like the upward step; no undershoot; with a 1.5 MPa dip below
    the final value the undershoot is that dip's depth over 20 MPa."""
    t = np.linspace(0, 0.15, 15001)
    tau = 2e-3
    s = np.maximum(t - 0.05, 0)
    p = 2e7 + 6e6 * np.exp(-s / tau)
    m = step_metrics(t, p, t_step=0.05)
    assert m["reach_time"] == pytest.approx(tau * math.log(50), rel=1e-4)
    assert m["overshoot"] == 0.0 and m["final_p_s"] == pytest.approx(2e7, rel=1e-9)
    dip = p - 1.5e6 * np.exp(-((s - 0.01) / 2e-3) ** 2) * (t > 0.05)
    # the dip's bottom at 10 ms after the step, where the decay has 6 MPa e^-5 left
    assert step_metrics(t, dip, t_step=0.05)["overshoot"] == pytest.approx((1.5e6 - 6e6 * math.exp(-5)) / 2e7, rel=2e-3)


def test_compiled_metrics_equal_the_numpy_reference(steps):
    rng = np.random.default_rng(3)
    t = np.linspace(0, 0.15, 3001)
    signals = [steps["original"].p_s[::5], steps["contrast"].p_s[::5]]
    signals += [2e7 * (1 - np.exp(-np.maximum(t - 0.05, 0) / 5e-3)) + rng.normal(0, 5e4, t.size) for _ in range(5)]
    signals += [2e7 + 6e6 * np.exp(-np.maximum(t - 0.05, 0) / 4e-3) + rng.normal(0, 5e4, t.size),   # downward
                2e7 + np.where(t > 0.05, 1e6, 0) * np.sin(2 * np.pi * 700 * t)]                  # never settles
    for p in signals:
        ours = step_metrics(t, p, t_step=0.05)
        ref = _numpy_metrics(t, p, 0.05, 0.02)
        for k, v in ref.items():
            if math.isnan(v):
                assert math.isnan(ours[k]), k
            else:
                assert ours[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k


# -- batches -------------------------------------------------------------------------------------------
def test_batch_equals_single_runs():
    b = ValveParameters.batch(d_r2=np.array([0.8e-3, 1.2e-3, 1.6e-3]), V_B=np.array([1.9e-6, 3e-6, 1.2e-6]))
    for model in MODELS:
        res = simulate_batch(b, model=model)
        full = simulate_batch(b, model=model, keep="all")
        assert res.ok.all() and len(res) == 3
        for i in range(3):
            single = simulate_step(b[i], model=model)
            for k in ("final_p_s", "reach_time", "ripple", "overshoot", "settling_time"):
                assert res.metrics[k][i] == pytest.approx(single.metrics[k], rel=1e-12, abs=1e-12), k
            assert np.array_equal(full[i].p_s, single.p_s)
            assert np.array_equal(full.p_s[i], single.p_s)


def test_batch_of_a_list_and_a_2d_grid():
    p = ValveParameters()
    res = simulate_batch([p, p.replace(d_r2="1.0 mm")], model="contrast", scenario="ramp", t_ramp=0.3, keep="p_s")
    single = simulate_ramp(p.replace(d_r2="1.0 mm"), model="contrast", t_ramp=0.3)
    assert np.array_equal(res.t, single.t) and np.array_equal(res.p_s[1], single.p_s)   # batch = single run
    g = ValveParameters.batch(d_r2=np.array([[0.8e-3, 1.0e-3], [1.2e-3, 1.6e-3]]))
    r2 = simulate_batch(g, model="original")
    assert len(r2) == 4 and r2.ok.all()
    assert r2.params.d_r2[3] == 1.6e-3
    d = json.loads(json.dumps(r2.to_dict(), allow_nan=True))
    assert d["n_runs"] == 4 and d["metrics"]["reach_time"] == r2.metrics["reach_time"].tolist()
    text = r2.to_csv()
    lines = text.splitlines()
    assert lines[0].startswith("index,ok,d_r2,final_p_s")
    row = lines[4].split(",")                       # run 3: d_r2 = 1.6 mm, values at full precision
    assert row[:3] == ["3", "1", "0.0016"] and float(row[3]) == r2.metrics["final_p_s"][3]


def test_batch_failure_is_named_or_recorded():
    b = ValveParameters.batch(d_r2=np.array([0.8e-3, 1.6e-3]))
    with pytest.raises(SimulationError, match=r"run 0 of 2: .*Table 3 parameters: maximum number of steps"):
        simulate_batch(b, max_steps=50)
    res = simulate_batch(b, max_steps=50, on_failure="nan")
    assert not res.ok.any() and np.all(np.isnan(res.metrics["reach_time"]))
    assert "d_r2=0.0016" in res.errors[1]


# -- failures and bad input --------------------------------------------------------------------------
def test_paper_fixed_step_solver_diverges_for_large_orifice():
    """Fixed-step Dormand-Prince at 1e-6 s (Sec. 5.1): unstable at d_r2 = 1.6 mm, and reported."""
    p = ValveParameters().replace(d_r2=1.6e-3)
    s = sim.stiffness_report(p)
    assert not s["stable"] and s["dt_limit"] < 1e-6
    with pytest.raises(SimulationError, match=r"d_r2=0\.0016.*diverged"):
        simulate_step(p, method="fixed-rk")
    s8 = sim.stiffness_report(ValveParameters())
    assert s8["stable"] and s8["dt_limit"] == pytest.approx(sim.DP_REAL_STABILITY / abs(s8["lambda_max"]), rel=1e-9)


def test_paper_fixed_step_solver_agrees_where_stable(steps):
    r = simulate_step(method="fixed-rk")
    assert _err(r, steps["original"]) < 1e-5


def test_dormand_prince_real_axis_limit():
    """Dormand-Prince 5(4): real-axis stability interval [-3.307, 0] (Hairer, Norsett & Wanner I, Fig. IV.2.1)."""
    assert sim.DP_REAL_STABILITY == pytest.approx(3.3066, abs=1e-3)
    assert abs(stability_function(-sim.DP_REAL_STABILITY)) == pytest.approx(1.0, abs=1e-9)
    # R(z) agrees with exp(z) to 5th order: R(z) - exp(z) = O(z^6)
    z = 1e-2
    assert abs(stability_function(z) - math.exp(z)) < 1e-12


def test_solver_failure_names_the_parameter_set():
    p = ValveParameters().replace(V_B="1 mL")
    with pytest.raises(SimulationError, match=r"V_B=1e-06 .*maximum number of steps"):
        simulate_step(p, max_steps=30)


@pytest.mark.parametrize("kwargs, match", [
    (dict(method="rk4"), "method"), (dict(rtol=-1.0), "rtol"), (dict(atol=0.0), "atol"),
    (dict(t_step=0.2), "t_step"), (dict(flow=-1.0), "flow"), (dict(flow=90.0), "implausibly large"),
    (dict(flow_initial=float("nan")), "flow_initial"), (dict(dt_out=1.0), "dt_out"), (dict(model="x"), "model"),
])
def test_bad_input_raises_one_line_errors(kwargs, match):
    from reliefvalve_lti.errors import ReliefValveError
    with pytest.raises(ReliefValveError, match=match) as exc:
        simulate_step(**kwargs)
    assert "\n" not in str(exc.value)


# -- results and the comparison with the paper ---------------------------------------------------------
def test_result_exports(steps):
    r = steps["contrast"]
    d = json.loads(json.dumps(r.to_dict(), allow_nan=True))
    assert set(sim.METRIC_NAMES) == set(d["metrics"])
    assert d["metrics"]["reach_time"] == r.metrics["reach_time"]
    assert d["traces"]["p_s"] == r.p_s.tolist() and d["units"]["p_s"] == "Pa"
    text = r.to_csv()
    lines = text.splitlines()
    assert lines[0] == "t [s],flow [m^3/s],p_s [Pa],p_b [Pa],p_c [Pa],y [m],v_y [m/s],x [m],v_x [m/s]"
    table = np.loadtxt(lines[1:], delimiter=",")
    assert np.array_equal(table[:, 0], r.t) and np.array_equal(table[:, 2], r.p_s)     # full precision
    assert np.array_equal(table[:, 1], r.flow) and np.array_equal(table[:, 5], r.y)
    assert float(lines[-1].split(",")[2]) == r.p_s[-1]
    t, p = r
    assert t is r.t and np.array_equal(p, r.p_s)
    assert np.array_equal(r.p_b, r.p_c)          # contrast: one chamber


def test_paper_comparison_table_comes_from_the_code(steps):
    results = {"contrast": steps["contrast"], "d_r2=1.6mm": steps["1.6mm"], "d_r2=0.8mm": steps["original"],
               "original": steps["original"]}
    rows = paper_comparison(results=results)
    by = {r.item: r for r in rows}
    assert [r.item for r in rows] == ["response time, contrast valve", "response time, original, d_r2 = 1.6 mm",
                                      "response time, original, d_r2 = 0.8 mm",
                                      "fluctuation amplitude, original valve", "fluctuation amplitude, contrast valve"]
    c = by["response time, contrast valve"]
    assert c.paper == RESPONSE_TIMES["contrast"] and c.toolkit == steps["contrast"].metrics["reach_time"]
    bound = sim.charging_time_bound()
    p = ValveParameters()
    assert bound == pytest.approx(p.V_A * 0.98 * operating_point().p_s / (p.E * RATED_FLOW), rel=1e-12)
    assert c.verdict == "differs" and f"{bound * 1e3:.1f} ms" in c.reason
    for r in rows[:3]:
        assert r.toolkit >= r.extra["charging_bound"]                 # the bound holds in the simulation
    f = by["fluctuation amplitude, contrast valve"]
    assert f.paper == FLUCTUATION_AMPLITUDES["contrast"] and f.toolkit == steps["contrast"].metrics["ripple"]
    assert f.extra["slowest_pole_real"] < 0 and f.verdict == "differs"


def test_scipy_route_is_robust_at_loose_tolerance():
    """The benchmark baseline (LSODA at rtol = 1e-2) completes on random designs: the seat-event
    thresholds keep scipy's root bracketing valid right after impacts and lift-offs."""
    rng = np.random.default_rng(1)
    base = ValveParameters()
    for _ in range(6):
        p = base.replace(d_r2=rng.uniform(0.5e-3, 2.0e-3), V_B=base.V_B * rng.uniform(0.5, 2),
                         V_C=base.V_C * rng.uniform(0.5, 2), m_1=base.m_1 * rng.uniform(0.7, 1.3))
        r = simulate_step(p, method="LSODA", rtol=1e-2, atol=1e-2)
        assert r.metrics["final_p_s"] == pytest.approx(operating_point(p).p_s, rel=2e-3)


def test_one_signature_style_and_defaults():
    """``params`` first, everything after it keyword-only; ``flow=None`` is the operating flow (90 L/min)."""
    for f in (simulate_step, simulate_ramp, simulate, simulate_batch, sim.linear_step_comparison,
              sim.charging_time_bound, sim.stiffness_report):
        with pytest.raises(TypeError):
            f(None, "contrast")
    with pytest.raises(TypeError):
        step_metrics(np.linspace(0, 0.1, 11), np.ones(11), 0.05)
    assert FlowProfile.step().flows == (0.0, 0.0, RATED_FLOW, RATED_FLOW)
    assert sim.charging_time_bound() == sim.charging_time_bound(ValveParameters(), flow=RATED_FLOW)


# -- the first compilation says so, once; a cached kernel says nothing ------------------------------
def test_kernels_cached_reads_numbas_cache_index(tmp_path, monkeypatch):
    """kernels_cached is False for a cache=True kernel never compiled (no index file), True once
    compiled (numba wrote its index); the simulator's kernels are cached after warm_up."""
    import importlib.util
    src = tmp_path / "tiny_kernel_mod.py"
    src.write_text("from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n")
    spec = importlib.util.spec_from_file_location("tiny_kernel_mod", src)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert sim.kernels_cached(dispatchers=[mod.twice]) is False
    assert mod.twice(1.5) == 3.0                    # compiles, writes the cache
    assert sim.kernels_cached(dispatchers=[mod.twice]) is True
    assert sim.kernels_cached("rodas4") is True     # the module fixture warmed the simulator up
    assert sim.kernels_cached(dispatchers=[object()]) is None     # not a numba dispatcher: unknown


def test_warm_up_warns_once_before_a_compile(monkeypatch):
    """A cold cache (faked: the real compile takes ~50 s) gives one CompilationWarning naming the time;
    the next call (kernel loaded) and a warm cache give none."""
    import warnings
    from reliefvalve_lti.simulation import solvers
    monkeypatch.setattr(solvers, "_WARM", set())
    monkeypatch.setattr(solvers, "kernels_cached", lambda kind="rodas4", dispatchers=None: False)
    with pytest.warns(sim.CompilationWarning, match=r"compiling the simulator once \(about 50 s on 2 idle cores"):
        solvers.warm_up("rodas4")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert solvers.warm_up("rodas4") == 0.0
    monkeypatch.setattr(solvers, "_WARM", set())
    monkeypatch.setattr(solvers, "kernels_cached", lambda kind="rodas4", dispatchers=None: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        solvers.warm_up("rodas4")
    assert sim.COMPILE_SECONDS == {"rodas4": 50.0, "fixed-rk": 5.0}


def test_a_batch_of_valves_with_different_ratings_needs_one_flow():
    """Two valves rated 90 and 40 L/min in one batch: one flow input serves every run, so the flow
    must be given; given, each run equals its single simulate_step; one common rating is used as is."""
    from reliefvalve_lti.errors import SimulationError
    a, b = ValveParameters(), ValveParameters().replace(rated_flow="40 L/min")
    with pytest.raises(SimulationError, match=r"different rated flows \(40, 90 L/min\).*give flow="):
        simulate_batch([a, b])
    res = simulate_batch([a, b], flow=from_lpm(60.0))
    assert res.metrics["final_p_s"][1] == pytest.approx(simulate_step(b, flow=from_lpm(60.0)).metrics["final_p_s"],
                                                         rel=1e-12)
    same = simulate_batch([b, b.replace(d_r2="1 mm")])
    assert same.metrics["final_p_s"][0] == pytest.approx(simulate_step(b).metrics["final_p_s"], rel=1e-12)
