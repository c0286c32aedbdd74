"""Vectorised per-design metrics (reliefvalve_lti.batch): loop margins and bandwidths against
python-control, the pressure-loop response against the state-space model, linear metrics
against per-design poles, shared operating points, and the step metrics against simulate_step."""
import warnings

import control
import numpy as np
import pytest

import reliefvalve_lti as rv
from reliefvalve_lti import ValveParameters, batch, symbolic, margins
from reliefvalve_lti.linear_model import poles, state_space

DESIGNS = [(0.2e-3, 20 / 60e3), (0.4e-3, 90 / 60e3), (0.8e-3, 90 / 60e3), (1.6e-3, 120 / 60e3)]
D_R2 = np.array([0.2e-3, 0.3e-3, 0.5e-3, 0.8e-3, 1.6e-3])


def _batch():
    d = np.array([a for a, _ in DESIGNS])
    q = np.array([b for _, b in DESIGNS])
    return ValveParameters.batch(d_r2=d), q


def _loop_tf(p, q, loop):
    num, den = symbolic.loop_polynomials()[loop]
    op = rv.operating_point(p, flow=q)
    return control.tf([float(v) for v in symbolic.numeric(tuple(num), p, op)],
                      [float(v) for v in symbolic.numeric(tuple(den), p, op)])


def _per_design(p, flow):
    """Per-design route: the core's poles() at one parameter set and flow."""
    pl = poles(p, flow=flow)
    return pl.real.max(), np.min(-pl.real / np.abs(pl))


@pytest.mark.parametrize("loop", ["main-original", "pilot-original"])
def test_vectorised_loop_margins_equal_python_control(loop):
    b, q = _batch()
    mg = batch.loop_margins(b, flow=q, loop=loop)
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
    w = batch.DEFAULT_OMEGA[None, :]
    Lw = batch._eval_loop(num, den, np.broadcast_to(w, (1, w.size)))
    assert 20 * np.log10(gm) == pytest.approx(20 * np.log10(6.0), rel=1e-9)
    # the grid + bisection route used by loop_margins reproduces the same crossover
    k = int(np.nonzero(np.sign(Lw.imag[0, :-1]) != np.sign(Lw.imag[0, 1:]))[0][0])
    wx = batch._sign_bisect(lambda ww: batch._eval_loop(num, den, ww[:, None])[:, 0].imag,
                            np.array([w[0, k]]), np.array([w[0, k + 1]]))
    assert wx[0] == pytest.approx(np.sqrt(2.0), rel=1e-9) and wpc == pytest.approx(np.sqrt(2.0), rel=1e-9)


def test_pressure_loop_response_equals_state_space_frequency_response():
    b, q = _batch()
    w = np.logspace(0, 6, 25)
    T = batch.pressure_loop_response(b, flow=q, omega=w)
    for k, (d, flow) in enumerate(DESIGNS):
        p = ValveParameters().replace(d_r2=d)
        G = state_space(p, flow=flow)[0, 0](1j * w)
        np.testing.assert_allclose(T[k], 1 - 1j * w * p.V_A / p.E * G, rtol=1e-8, atol=1e-12)


HALF_POWER_DB = 20 * np.log10(np.sqrt(0.5))        # -3.0103 dB: the toolkit's one bandwidth definition


def test_flow_bandwidth_equals_control_bandwidth_and_bandwidth_is_margins():
    """flow_bandwidth is python-control's bandwidth of T at the half-power drop (-3.01 dB), the
    same definition as margins.bandwidth of p_s/Q."""
    b, q = _batch()
    fm = batch.frequency_metrics(b, flow=q)
    np.testing.assert_array_equal(fm["bandwidth"], margins.bandwidth(b, flow=q))
    np.testing.assert_array_equal(fm["immunity"], margins.immunity(b, flow=q))
    assert batch.HALF_POWER == pytest.approx(10 ** (HALF_POWER_DB / 20), rel=1e-15)
    for k, (d, flow) in enumerate(DESIGNS):
        p = ValveParameters().replace(d_r2=d)
        G = state_space(p, flow=flow)[0, 0]
        T = control.minreal(1 - control.tf([p.V_A / p.E, 0.0], [1.0]) * G, verbose=False)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert fm["flow_bandwidth"][k] == pytest.approx(control.bandwidth(T, dbdrop=HALF_POWER_DB), rel=1e-6)
            # the same at the bandwidth of p_s/Q (margins.bandwidth), both on one definition
            assert fm["bandwidth"][k] == pytest.approx(control.bandwidth(G, dbdrop=HALF_POWER_DB), rel=1e-6)
        wb = np.logspace(np.log10(batch.FLOW_IMMUNITY_BAND[0]), np.log10(batch.FLOW_IMMUNITY_BAND[1]), 301)
        assert fm["flow_immunity"][k] == pytest.approx(-20 * np.log10(np.abs(T(1j * wb)).max()), rel=1e-6)


def test_evaluate_design_nan_where_main_is_seated():
    out = batch.evaluate_design(ValveParameters(), flow=np.array([0.5, 90.0]) / 60e3)
    for k in batch.LINEAR_METRICS:
        assert np.isnan(out[k][0]) and np.isfinite(out[k][1]), k


def test_nonlinear_metrics_match_simulate_step():
    from reliefvalve_lti.simulation import simulate_step
    out = batch.nonlinear_metrics(ValveParameters.batch(d_r2=[0.8e-3, 1.6e-3]), flow=90 / 60e3)
    te = batch.simulation_end_time(ValveParameters(), flow=90 / 60e3)
    # SIM_T_STEP + the duration: 4 x the charging-time bound + the 20 ms window, rounded up to 50 ms
    assert te == pytest.approx(0.25)
    for k, d in enumerate([0.8e-3, 1.6e-3]):
        m = simulate_step(ValveParameters().replace(d_r2=d), flow=90 / 60e3, t_end=te).metrics
        assert out["reach_time"][k] == pytest.approx(m["reach_time"], rel=1e-6)
        assert out["ripple"][k] == pytest.approx(m["ripple"], rel=1e-3, abs=1.0)
    assert out["sim_ok"].all()


def test_evaluate_linear_broadcasts_and_matches_batch():
    b = ValveParameters.batch(d_r2=D_R2)
    r = batch.evaluate_linear(b, flow=90 / 60e3)
    assert r["min_damping"].shape == (5,)
    for j, d in enumerate(D_R2):
        assert r["least_damped_frequency"][j] > 0
        assert r["min_damping"][j] == pytest.approx(_per_design(ValveParameters().replace(d_r2=d), 90 / 60e3)[1],
                                                    rel=1e-9)


def test_static_fields_are_exactly_those_that_move_the_operating_point():
    """The map solves the operating point once per distinct static design: every field outside
    STATIC_FIELDS must leave Eqs. (1)-(7) unchanged, every field inside must change them."""
    from reliefvalve_lti.parameters import PARAMETER_NAMES
    base = ValveParameters()
    q = base.rated_flow        # at a given flow: rated_flow only moves the default flow
    op0 = rv.operating_point(base, flow=q)
    new_value = {"y_max": 1e-3, "x_max": 0.2e-3, "restitution": 0.5}     # the stops: None / 0 by default
    for name in PARAMETER_NAMES:
        v = getattr(base, name)
        v = new_value[name] if name in new_value else v * (0.97 if "C_" in name else 1.1)
        changed = rv.operating_point(base.replace(allow_implausible=True, **{name: v}), flow=q)
        moved = abs(changed.p_s - op0.p_s) > 0 or abs(changed.x - op0.x) > 0 or abs(changed.y - op0.y) > 0
        assert moved == (name in batch.STATIC_FIELDS), name


def test_shared_operating_points_equal_individual_solutions():
    b = ValveParameters.batch(d_r2=np.repeat(D_R2, 3), k_2=np.tile([38e3, 40e3, 42e3], len(D_R2)))
    r = batch.evaluate_linear(b, flow=90 / 60e3)
    for i in range(len(D_R2) * 3):
        p = b[i]
        assert r["min_damping"][i] == pytest.approx(_per_design(p, 90 / 60e3)[1], rel=1e-9)


def test_min_damping_uses_the_one_damping_convention():
    """CONVENTIONS: zeta = -Re(p)/|p| (reliefvalve_lti.lti.damping_ratio, 0 for a pole at the origin);
    evaluate_linear's smallest damping and its least damped pole follow it."""
    from reliefvalve_lti.lti import damping_ratio
    assert damping_ratio([0.0, -1.0, 1.0, -1.0 + 1.0j]).tolist() == pytest.approx([0.0, 1.0, -1.0, np.sqrt(0.5)])
    p = ValveParameters().replace(d_r2=0.5e-3)
    pl = poles(p, flow=60 / 60e3)
    r = batch.evaluate_linear(p, flow=60 / 60e3)
    z = damping_ratio(pl)
    assert float(r["min_damping"]) == pytest.approx(z.min(), rel=1e-9)
    assert float(r["least_damped_frequency"]) == pytest.approx(abs(pl[np.argmin(z)]), rel=1e-9)
