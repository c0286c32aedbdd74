"""Margins at every crossover, frequency metrics, the three qualities, loop vs coupled view."""
import numpy as np
import pytest
import control
from numpy import inf
from scipy.optimize import linear_sum_assignment

from reliefvalve_lti import ValveParameters, state_space, poles, MODELS
from reliefvalve_lti.block_diagram import block_diagram
from reliefvalve_lti.loops import loop_transfer_functions
from reliefvalve_lti.margins import (all_margins, pole_modes, closed_loop_metrics, stability_analysis,
                                     coupled_analysis, coupled_response, bandwidth, immunity, resonant_peak,
                                     min_damping, qualities, transmission_zeros, NOISE_BAND, HALF_POWER,
                                     loop_analysis)

s = control.tf("s")
HALF_POWER_DB = -10 * np.log10(2.0)   # our bandwidth: |H| = |H(0)|/sqrt(2)

# Systems with known margins: the fixtures of python-control's own control/tests/margin_test.py
# (sys, stability_margins(sys), stability_margins(sys, returnall=True)).
PYTHON_CONTROL_FIXTURES = [
    (control.tf([1, 2], [1, 2, 3]), (inf, inf, inf, np.nan, np.nan, np.nan), ([], [], [], [], [], [])),
    (control.tf([1], [1, 2, 3, 4]), (2., inf, 0.4170, 1.7321, np.nan, 1.6620),
     ([2.], [], [1.2500, 0.4170], [1.7321], [], [0.1690, 1.6620])),
    (control.ss([[1., 4.], [3., 2.]], [[1.], [-4.]], [[1., 0.]], [[0.]]), (inf, 147.0743, inf, np.nan, 2.5483, np.nan),
     ([], [147.0743], [], [], [2.5483], [])),
    ((8.75 * (4 * s ** 2 + 0.4 * s + 1)) / ((100 * s + 1) * (s ** 2 + 0.22 * s + 1))
     / (s ** 2 / 10. ** 2 + 2 * 0.04 * s / 10. + 1),
     (2.2716, 97.5941, 0.5591, 10.0053, 0.0850, 9.9918),
     ([2.2716], [97.5941, -157.7844, 134.7359], [1.0381, 0.5591], [10.0053], [0.0850, 0.9373, 1.0919],
      [0.4064, 9.9918])),
    (1 / (1 + s), (inf, inf, inf, np.nan, np.nan, np.nan), ([], [], [], [], [], [])),
    (3 * (10 + s) / (2 + s), (inf, inf, inf, np.nan, np.nan, np.nan), ([], [], [], [], [], [])),
    (0.01 * (10 - s) / (2 + s) / (1 + s), (300.0, inf, 0.9917, 5.6569, np.nan, 2.3171),
     ([300.0], [], [0.9917], [5.6569], [], [2.3171])),
]


@pytest.mark.parametrize("sys, ref, refall", PYTHON_CONTROL_FIXTURES)
def test_known_margins_of_python_control_fixtures(sys, ref, refall):
    m = all_margins(sys)
    for a, d in zip(m.as_tuple(), refall):
        np.testing.assert_allclose(a, d, atol=1.5e-2)   # python-control's own tolerance
    gm, pm, sm, wpc, wgc, _ = ref
    np.testing.assert_allclose([m.gm, m.pm, m.sm], [gm, pm, sm], atol=1.5e-2)
    np.testing.assert_allclose([m.w_gm, m.w_pm], [wpc, wgc], atol=1.5e-2)


@pytest.fixture(scope="module")
def loops():
    return loop_transfer_functions()


@pytest.fixture(scope="module")
def analysis():
    return stability_analysis()


def test_every_crossing_agrees_with_python_control_on_the_valve_loops(loops):
    """all_margins keeps every crossing of python-control's polynomial method, sorted by frequency."""
    for name, L in loops.items():
        ours = all_margins(L).as_tuple()
        theirs = control.stability_margins(L, returnall=True)
        for k in (0, 1, 3, 4):   # gm, pm, wpc, wgc
            np.testing.assert_allclose(ours[k], theirs[k], rtol=1e-7, err_msg=f"{name} item {k}")
        np.testing.assert_allclose(ours[2], theirs[2], rtol=1e-6)
        for w in (ours[3], ours[4], ours[5]):
            assert np.all(np.diff(w) > 0)
    # Table 3 regression (computed, not paper values): pilot-original crossings [rad/s]
    m = all_margins(loops["pilot-original"])
    np.testing.assert_allclose(m.phase_crossovers[0], 5706.16, rtol=1e-5)
    assert m.pm == pytest.approx(-46.0, abs=0.05)


def test_crossings_are_crossings(loops):
    for name, L in loops.items():
        m = all_margins(L)
        for w in m.gain_crossovers:
            assert abs(abs(L(1j * w)) - 1) < 1e-10
        for w, g in zip(m.phase_crossovers, m.gain_margins):
            v = complex(L(1j * w))
            assert abs(v.imag) < 1e-9 * abs(v) and v.real < 0
            assert g == pytest.approx(1 / abs(v), rel=1e-12)


def test_pilot_original_has_two_phase_crossovers(loops):
    """Every crossing, not only the first: the pilot loop with R2 crosses -180 deg twice (the
    zero at omega_7 brings the phase back)."""
    m = all_margins(loops["pilot-original"])
    assert len(m.phase_crossovers) == 2 and len(all_margins(loops["pilot-contrast"]).phase_crossovers) == 1
    assert m.phase_crossovers[1] > 10 * m.phase_crossovers[0]


def test_second_order_metrics_closed_form():
    """Resonant peak and bandwidth of wn^2/(s^2 + 2 zeta wn s + wn^2) have closed forms."""
    wn, z = 300.0, 0.2
    H = control.tf([wn ** 2], [1, 2 * z * wn, wn ** 2])
    m = closed_loop_metrics(H, band=(1e4, 1e5))
    assert m.resonant_peak_db == pytest.approx(20 * np.log10(1 / (2 * z * np.sqrt(1 - z ** 2))), rel=1e-9)
    assert m.resonant_frequency == pytest.approx(wn * np.sqrt(1 - 2 * z ** 2), rel=1e-6)
    bw = wn * np.sqrt(1 - 2 * z ** 2 + np.sqrt(4 * z ** 4 - 4 * z ** 2 + 2))
    assert m.bandwidth == pytest.approx(bw, rel=1e-9)
    assert m.bandwidth == pytest.approx(control.bandwidth(H, dbdrop=HALF_POWER_DB), rel=1e-6)
    # immunity: |H| falls monotonically above the peak, so the band maximum is at its lower edge
    assert m.immunity_db == pytest.approx(-20 * np.log10(abs(H(1j * 1e4))), rel=1e-9)


def test_first_order_immunity_and_no_peak():
    a = 50.0
    H = control.tf([3.0], [1 / a, 1])
    m = closed_loop_metrics(H, band=(200.0, 2000.0))
    assert m.resonant_peak_db == 0.0 and m.resonant_frequency == 0.0
    assert m.bandwidth == pytest.approx(a, rel=1e-9)
    assert m.immunity_db == pytest.approx(10 * np.log10(1 + (200.0 / a) ** 2), rel=1e-9)
    assert m.dc_gain == pytest.approx(3.0)


def test_pole_modes():
    modes = pole_modes([-1 + 2j, -1 - 2j, -5, 3])
    assert [m.kind for m in modes] == ["pair", "real", "real"]
    assert modes[0].omega_n == pytest.approx(np.sqrt(5)) and modes[0].zeta == pytest.approx(1 / np.sqrt(5))
    assert modes[1].zeta == -1.0 and modes[2].zeta == 1.0
    # a pole at the origin is marginally stable: damping 0 (lti.damping_ratio convention)
    origin = pole_modes([0.0, -2.0])
    assert [(m.kind, m.zeta) for m in origin] == [("real", 0.0), ("real", 1.0)]


def test_half_power_is_the_one_bandwidth_threshold():
    """|H|/|H(0)| = 1/sqrt(2), i.e. -3.0103 dB (half power)."""
    assert 20 * np.log10(HALF_POWER) == pytest.approx(HALF_POWER_DB, rel=1e-15)
    assert 20 * np.log10(HALF_POWER) == pytest.approx(-3.0103, abs=1e-4)


def test_loop_closed_loop_poles_three_ways(loops, analysis):
    """Closed-loop poles of each loop: roots of den + num (ours), feedback() on the block-diagram loop,
    and the Nyquist criterion (python-control's encirclement count, open loops are stable)."""
    for name, la in analysis.loops.items():
        model = name.split("-")[1]
        ol = block_diagram(model=model).open_loop(name)
        fb = control.feedback(ol, 1).poles()
        a, b = np.asarray(la.closed_loop_poles), np.asarray(fb)
        cost = np.abs(a[:, None] - b[None, :]) / np.abs(b)[None, :]
        i, j = linear_sum_assignment(cost)
        assert np.max(cost[i, j]) < 1e-8
        assert np.all(np.roots(loops[name].den[0][0]).real < 0)
        n_rhp = int(np.sum(la.closed_loop_poles.real > 0))
        w = np.logspace(-1, 8, 20000)
        assert control.nyquist_response(loops[name], omega=w).count == n_rhp


def test_table3_loop_and_coupled_views(analysis):
    """Regression of the computed findings at Table 3 (not paper values): the pilot loops closed on
    their own are unstable, the main loops stable, the coupled models stable: the views disagree."""
    for m in MODELS:
        assert not analysis.loops[f"pilot-{m}"].closed_loop_stable
        assert analysis.loops[f"main-{m}"].closed_loop_stable
        assert analysis.coupled[m].stable
        assert analysis.agreement()[m] == (False, True, False)
    text = " ".join(analysis.statements())
    assert text.count("DISAGREE") == 2
    po = analysis.loops["pilot-original"].margins
    assert po.pm == pytest.approx(-46.0, abs=0.05)
    assert analysis.coupled["original"].qualities.stability == pytest.approx(0.1076, abs=5e-5)
    mo, mc = analysis.loops["main-original"], analysis.loops["main-contrast"]
    assert mo.margins.gm > mc.margins.gm          # the main loop with R2 has the larger gain margin


def test_coupled_analysis_against_state_space():
    for m in MODELS:
        ca = coupled_analysis(model=m)
        sys = state_space(model=m)[0, 0]
        np.testing.assert_allclose(np.sort_complex(ca.poles), np.sort_complex(poles(model=m)), rtol=1e-10)
        assert ca.metrics.bandwidth == pytest.approx(control.bandwidth(sys, dbdrop=HALF_POWER_DB), rel=1e-6)
        assert ca.metrics.dc_gain == pytest.approx(abs(float(sys.dcgain())), rel=1e-10)
        for z in ca.zeros:                     # genuine zeros: |G(z)| vanishes there
            assert abs(complex(sys(z))) < 1e-8 * ca.metrics.dc_gain
        assert np.all(ca.zeros.real < 0)
        assert ca.qualities.stability == pytest.approx(min(md.zeta for md in ca.modes))


def test_transmission_zeros_simple_system():
    sys = control.ss(control.tf([2, 6, 4], [1, 5, 6, 7]))
    np.testing.assert_allclose(np.sort(transmission_zeros(sys).real), [-2, -1], rtol=1e-10)


@pytest.fixture(scope="module")
def batch():
    return ValveParameters.batch(d_r2=np.array([0.3e-3, 0.8e-3, 1.6e-3]), V_B=np.array([1.0e-6, 1.905e-6, 3e-6]))


def test_batch_functions_equal_single_evaluations(batch):
    bw = bandwidth(batch)
    im = immunity(batch)
    mz = min_damping(batch)
    pk, wpk = resonant_peak(batch)
    q = qualities(batch)
    for i in range(3):
        ca = coupled_analysis(batch[i])
        assert bw[i] == pytest.approx(ca.metrics.bandwidth, rel=1e-9)
        assert im[i] == pytest.approx(ca.metrics.immunity_db, rel=1e-9)
        assert mz[i] == pytest.approx(ca.qualities.stability, rel=1e-9)
        assert pk[i] == pytest.approx(ca.metrics.resonant_peak_db, abs=0.01)
        assert q["rapidity"][i] == bw[i] and q["immunity"][i] == im[i] and q["stability"][i] == mz[i]


def test_coupled_response_matches_python_control(batch):
    w = np.logspace(0, 6, 50)
    G = coupled_response(batch, omega=w)
    assert G.shape == (3, 50)
    for i in range(3):
        ref = np.asarray(state_space(batch[i])[0, 0](1j * w)).ravel()
        np.testing.assert_allclose(G[i], ref, rtol=1e-8)
    Gb = coupled_response(batch, omega=w, output="p_b")
    ref = np.asarray(state_space(batch[0])[1, 0](1j * w)).ravel()
    np.testing.assert_allclose(Gb[0], ref, rtol=1e-8)


def test_batch_over_flows():
    q = np.array([30.0, 60.0, 90.0]) / 60e3
    bw = bandwidth(flow=q, model="contrast")
    for i, qi in enumerate(q):
        assert bw[i] == pytest.approx(coupled_analysis(flow=qi, model="contrast").metrics.bandwidth, rel=1e-9)


def test_loop_analysis_to_dict_is_plain(analysis):
    import json
    d = analysis.to_dict()
    json.dumps(d, allow_nan=True)
    assert set(d["loops"]) == {"pilot-original", "pilot-contrast", "main-original", "main-contrast"}
    assert d["loops"]["pilot-original"]["margins"]["phase_crossovers"][0] == pytest.approx(5706.16, rel=1e-5)


def test_immunity_band_default_and_loop_analysis_band():
    assert NOISE_BAND == (1.0e4, 1.0e5)
    L = loop_transfer_functions()["main-original"]
    a = loop_analysis(L, band=(2e4, 2e5))
    assert a.metrics.immunity_band == (2e4, 2e5)
    T = control.feedback(L, 1)
    wb = np.logspace(np.log10(2e4), np.log10(2e5), 101)
    ref = -20 * np.log10(np.max(np.abs(T(1j * wb))) / abs(T(0)))
    assert a.qualities.immunity == pytest.approx(ref, rel=1e-9)
