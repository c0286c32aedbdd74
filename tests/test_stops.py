"""Stroke stops, the restitution law at seats and stops, impact counts, chatter and the dominant
frequency of the nonlinear simulation (extensions of the paper's Eqs. 8-18)."""
import math

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.errors import ParameterError
from reliefvalve_lti.simulation import FlowProfile, kernels as K, simulate, simulate_batch, simulate_step, step_metrics
from reliefvalve_lti.simulation.metrics import CHATTER_IMPACTS
from reliefvalve_lti.simulation.solvers import kernel_constants
from reliefvalve_lti.steady_state import operating_point
from reliefvalve_lti.units import from_lpm

IMPACT_KEYS = ("main_seat_impacts", "pilot_seat_impacts", "main_stop_impacts", "pilot_stop_impacts", "chatter")


# -- the impact law against the analytic free flight of the pilot poppet -----------------------------
def _pilot_drop(e, v0=-1.0, x_start=1e-6, t_end=2e-4):
    """Contrast valve at zero flow and zero pressure, main seated; the pilot poppet starts
    ``x_start`` above its seat moving at ``v0`` [m/s] towards it.  With p_c ~ 0 its motion is the
    undamped spring oscillation ``x'' = -(k_2/m_2)(x + x_0)`` (viscous term f_m2/m_2 = 2.6 1/s,
    negligible over the microseconds of flight)."""
    p = ValveParameters(restitution=e)
    z0 = np.array([0.0, 0.0, 0.0, 0.0, x_start, v0])      # p_s p_c y v_y x v_x
    prof = FlowProfile((0.0, t_end), (0.0, 0.0))
    return p, simulate(p, model="contrast", profile=prof, z0=z0, seated=(True, False), dt_out=1e-8,
                       window=t_end / 2, rtol=1e-10, atol=1e-12)


def _harmonic(p, x_start, v0):
    """Impact speed [m/s] and time [s] of the undamped oscillation from ``x_start``, ``v0``."""
    w = math.sqrt(p.k_2 / p.m_2)
    u0 = x_start + p.x_0                                   # spring compression
    amp = math.hypot(u0, v0 / w)
    phi0 = math.atan2(-v0 / w, u0)                        # u = amp cos(w t + phi0)
    phi1 = math.acos(p.x_0 / amp)                         # u = x_0 at the seat
    t_hit = (phi1 - phi0) / w
    return w * amp * math.sin(phi1), t_hit, w


def test_seat_rebound_is_minus_e_v_and_located_in_time():
    """Rebound apex from the seat: with rebound speed e|v_i| the spring (k_2, x_0) stops the poppet at
    h = sqrt(x_0^2 + (e v_i / w)^2) - x_0 after a quarter of the flight, analytic harmonic motion."""
    e = 0.5
    p, r = _pilot_drop(e)
    v_i, t_hit, w = _harmonic(p, 1e-6, -1.0)
    assert v_i == pytest.approx(1.0, rel=0.05)             # the spring adds little in 1 us
    vr = e * v_i
    h = math.sqrt(p.x_0 ** 2 + (vr / w) ** 2) - p.x_0
    t_apex = t_hit + math.atan(vr / (w * p.x_0)) / w
    first = r.t <= t_hit + 2 * (t_apex - t_hit)           # the first rebound only
    k = int(np.argmax(np.where(first & (r.t > t_hit), r.x, -1.0)))
    assert r.x[k] == pytest.approx(h, rel=1e-3)
    assert r.t[k] == pytest.approx(t_apex, abs=2e-8)       # the samples are 10 ns apart
    # the impact itself: the poppet is at its seat at the analytic time, to the event tolerance
    k_hit = int(np.argmin(np.abs(r.t - t_hit)))
    assert r.x[k_hit] < vr * 2e-8


def test_bounces_until_the_rebound_threshold_then_seated():
    """Speeds e^j v_i: the poppet bounces until e^j v_i < V_REBOUND_MIN (1 mm/s), then stays seated;
    e = 0 (the paper's law) seats it at the first impact."""
    e = 0.5
    p, r = _pilot_drop(e)
    v_i = _harmonic(p, 1e-6, -1.0)[0]
    n_expected = math.ceil(math.log(K.V_REBOUND_MIN / v_i) / math.log(e))   # smallest j with e^j v_i < v_min
    assert r.metrics["pilot_seat_impacts"] == n_expected == 11           # v_i = 1.02 m/s: 0.5^10 v_i > 1 mm/s
    assert r.x[-1] == 0.0 and r.v_x[-1] == 0.0
    p0, r0 = _pilot_drop(0.0)
    assert r0.metrics["pilot_seat_impacts"] == 1
    k = int(np.argmin(np.abs(r0.t - _harmonic(p0, 1e-6, -1.0)[1]))) + 2
    assert np.all(r0.x[k:] == 0.0) and np.all(r0.v_x[k:] == 0.0)           # perfectly inelastic: no rebound


def test_energy_after_the_first_impact_scales_with_e_squared():
    """Kinetic energy just after an impact is e^2 times that before: the rebound heights of
    e = 0.3 and e = 0.6 follow from the same impact speed (harmonic motion, as above)."""
    heights = {}
    for e in (0.3, 0.6):
        p, r = _pilot_drop(e)
        v_i, t_hit, w = _harmonic(p, 1e-6, -1.0)
        t_apex = t_hit + math.atan(e * v_i / (w * p.x_0)) / w
        sel = (r.t > t_hit) & (r.t < 2 * t_apex - t_hit)
        heights[e] = float(np.max(r.x[sel]))
        # energy stored at the apex = kinetic energy after the impact: 1/2 k ((h + x_0)^2 - x_0^2)
        energy = 0.5 * p.k_2 * ((heights[e] + p.x_0) ** 2 - p.x_0 ** 2)
        assert energy == pytest.approx(0.5 * p.m_2 * (e * v_i) ** 2, rel=2e-3)


# -- the three solver routes with stops --------------------------------------------------------------
def test_three_routes_agree_with_stops():
    """Stops 1 % (main) and 2 % (pilot) above the equilibrium openings at 90 L/min, e = 0.3: the step
    transient hits them; RODAS4 (events), fixed-step RK (projection) and LSODA (scipy events) count
    the same impacts (measured: 2 main seat, 10 main stop, 16 pilot stop) and end in the same state."""
    op = operating_point(None, flow=from_lpm(90.0))
    p = ValveParameters(y_max=1.01 * op.y, x_max=1.02 * op.x, restitution=0.3)
    res = {m: simulate_step(p, model="contrast", method=m) for m in ("rodas4", "fixed-rk", "LSODA")}
    ref = res["rodas4"]
    assert [ref.metrics[k] for k in IMPACT_KEYS] == [2.0, 0.0, 10.0, 16.0, 0.0]
    for m, r in res.items():
        assert [r.metrics[k] for k in IMPACT_KEYS] == [ref.metrics[k] for k in IMPACT_KEYS], m
        assert r.states[-1, 0] == pytest.approx(ref.states[-1, 0], rel=1e-5), m          # p_s
        assert r.states[-1, 2] == pytest.approx(ref.states[-1, 2], rel=1e-4), m          # y
        assert r.states[-1, 4] == pytest.approx(ref.states[-1, 4], rel=1e-3), m          # x
        assert np.max(r.y) <= p.y_max and np.max(r.x) <= p.x_max
    assert ref.metrics["main_stop_impacts"] > 0 and np.max(ref.y) == pytest.approx(p.y_max, rel=1e-12)


# -- the defaults are the paper's model -----------------------------------------------------------------
def test_defaults_pack_no_stop_and_inelastic_impacts():
    c = kernel_constants(ValveParameters())
    assert c.shape == (K.NC,) and c[K.I_YMAX] == math.inf and c[K.I_XMAX] == math.inf and c[K.I_REST] == 0.0
    assert c[K.I_TW] == -math.inf


def test_far_stops_and_e0_are_bit_identical_to_no_stops():
    """A stop the poppets never reach changes nothing, to the bit (the event block only adds
    comparisons); the Table 3 step still settles at 23.12 MPa (the static point at 90 L/min)."""
    base = simulate_step(None, model="contrast")
    far = simulate_step(ValveParameters(y_max=0.09, x_max=0.04), model="contrast")
    assert np.array_equal(base.states, far.states)
    assert round(base.metrics["final_p_s"] / 1e6, 2) == 23.12
    # the main poppet lifts and re-seats twice in the transient before it opens for good (measured)
    assert [base.metrics[k] for k in IMPACT_KEYS] == [2.0, 0.0, 0.0, 0.0, 0.0]


# -- bad input ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, text", [
    (dict(y_max=-1e-3), "y_max: value -0.001 must be positive"),
    (dict(x_max=0.0), "x_max: value 0.0 must be positive"),
    (dict(restitution=1.0), "restitution: value 1.0 must lie in [0, 1)"),
    (dict(restitution=-0.2), "restitution: value -0.2 must lie in [0, 1)"),
    (dict(y_max=2.0), "y_max: value 2 m is implausible"),
])
def test_bad_values_one_line(kw, text):
    with pytest.raises(ParameterError) as exc:
        ValveParameters(**kw) if "y_max" not in kw or kw["y_max"] != 2.0 else ValveParameters().replace(**kw)
    assert text in str(exc.value) and "\n" not in str(exc.value)


def test_stop_below_the_equilibrium_refused_unless_allowed():
    p = ValveParameters(y_max=0.1e-3)            # the main opening at 90 L/min is 0.435 mm
    with pytest.raises(ParameterError) as exc:
        simulate_step(p, model="contrast")
    msg = str(exc.value)
    assert msg.startswith("y_max = 0.1 mm is below the main opening y = 0.4346 mm at 90 L/min") and "\n" not in msg
    r = simulate_step(p, model="contrast", allow_implausible=True, t_end=0.08)
    assert np.max(r.y) == pytest.approx(0.1e-3, rel=1e-12)


def test_cli_set_and_refusal(capsys):
    from reliefvalve_lti.cli import main
    assert main(["simulate", "step", "--set", "y_max=0.1mm"]) == 2
    err = capsys.readouterr().err.strip()
    assert "y_max = 0.1 mm is below the main opening" in err and "\n" not in err
    assert main(["params", "--set", "x_max=0.2 mm", "--set", "restitution=0.4", "--json"]) == 0
    out = capsys.readouterr().out
    assert '"x_max": 0.0002' in out and '"restitution": 0.4' in out


# -- chatter and the dominant frequency --------------------------------------------------------------
def test_chatter_of_a_small_inlet_volume():
    """Contrast valve with V_A = 15 mL (no line) at 30 L/min: the pilot chatters on its seat
    (measured: 63 seat impacts over the run, p_s ripple 3.7 MPa at ~650 Hz); the dominant
    frequency agrees with the zero-crossing frequency of the sustained oscillation (within 0.2 %)."""
    p = ValveParameters(V_A=15e-6)
    r = simulate_step(p, model="contrast", flow=from_lpm(30.0))
    m = r.metrics
    assert m["pilot_seat_impacts"] >= 50 and m["chatter"] == 1.0
    assert m["ripple"] > 1e6
    assert m["dominant_frequency"] == pytest.approx(m["oscillation_frequency"], rel=5e-3)
    # the same run in a metrics-only batch gives the same metrics
    b = simulate_batch(p, model="contrast", flow=from_lpm(30.0))
    for k in IMPACT_KEYS + ("dominant_frequency",):
        assert b.metrics[k][0] == pytest.approx(m[k], rel=1e-12), k
    # Table 3's valve (1.5 L) does not chatter at 90 L/min
    assert simulate_step(None, model="contrast").metrics["chatter"] == 0.0


@pytest.mark.parametrize("f_hz", [300.0, 777.0, 1234.5, 4100.0])
def test_dominant_frequency_of_a_sine(f_hz):
    """A sine of known frequency in the last 20 ms: the FFT peak with log-parabolic interpolation
    gives it within 0.5 % (zero-crossing frequency too)."""
    t = np.linspace(0.0, 0.15, 15001)
    p = 2e7 + 2e5 * np.sin(2 * np.pi * f_hz * t + 0.3)
    m = step_metrics(t, p, t_step=0.05)
    assert m["dominant_frequency"] == pytest.approx(2 * np.pi * f_hz, rel=5e-3)
    assert m["oscillation_frequency"] == pytest.approx(2 * np.pi * f_hz, rel=5e-3)


def test_dominant_frequency_nan_without_oscillation():
    t = np.linspace(0.0, 0.15, 15001)
    assert math.isnan(step_metrics(t, np.full_like(t, 2e7), t_step=0.05)["dominant_frequency"])


def test_chatter_needs_impacts_in_the_window():
    """The flag's definition: >= CHATTER_IMPACTS seat impacts of one poppet in the window and a
    ripple >= 1e-3 final_p_s."""
    from reliefvalve_lti.simulation.metrics import impact_metrics
    st = np.zeros(K.NSTAT)
    st[K.S_NSEATX] = 10
    st[K.S_WSEATX] = CHATTER_IMPACTS
    assert impact_metrics(st, 1e5, 2e7)["chatter"] == 1.0
    assert impact_metrics(st, 1e4, 2e7)["chatter"] == 0.0          # ripple below 1e-3 final_p_s
    st[K.S_WSEATX] = CHATTER_IMPACTS - 1
    assert impact_metrics(st, 1e5, 2e7)["chatter"] == 0.0
    assert impact_metrics(st, 1e5, 2e7)["pilot_seat_impacts"] == 10.0


def test_batch_metrics_csv_and_json_carry_the_impacts(tmp_path):
    """Two valves in one batch, one with stops: the impact counts, chatter and dominant_frequency are
    batch metrics, in the CSV (with the varying stop column, inf = no stop) and the JSON."""
    op = operating_point(None, flow=from_lpm(90.0))
    b = ValveParameters.batch(y_max=[None, 1.01 * op.y], x_max=[None, 1.02 * op.x], restitution=[0.0, 0.3])
    res = simulate_batch(b, model="contrast")
    assert res.metrics["main_stop_impacts"].tolist() == [0.0, 10.0]       # as the single run above
    assert res.metrics["pilot_stop_impacts"].tolist() == [0.0, 16.0]
    text = res.to_csv(tmp_path / "b.csv")
    header = text.splitlines()[0].split(",")
    for k in ("y_max", "restitution", "dominant_frequency", "main_seat_impacts", "chatter"):
        assert any(h.split(" ")[0] == k for h in header), k
    assert res.to_dict()["metrics"]["pilot_stop_impacts"] == [0.0, 16.0]


def test_study_axes_over_the_new_fields():
    """An axis over restitution may start at 0 (the paper's law); a stop axis is checked like a length."""
    from reliefvalve_lti.study import check_axis_values
    check_axis_values("restitution", np.array([0.0, 0.5, 0.9]), option="--param")
    with pytest.raises(ParameterError, match=r"restitution must lie in \[0, 1\)"):
        check_axis_values("restitution", np.array([0.0, 1.0]), option="--param")
    with pytest.raises(ParameterError, match="y_max = 2 m is implausible"):
        check_axis_values("y_max", np.array([2.0]), option="--param")
