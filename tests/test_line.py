"""Line models: exact four-pole matrices against textbook results, and the modal model's convergence."""
import numpy as np
import pytest
from scipy.optimize import brentq

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.errors import ParameterError
from reliefvalve_lti import line

P = ValveParameters()


def _imag_roots(fun, w_lo, w_hi, n_grid=20001):
    """Roots of a real function of omega on (w_lo, w_hi): sign changes bracketed, then brentq."""
    w = np.linspace(w_lo, w_hi, n_grid)
    f = fun(w)
    idx = np.nonzero(np.sign(f[1:]) != np.sign(f[:-1]))[0]
    scalar = lambda x: float(fun(np.array([x]))[0])
    return np.array([brentq(scalar, w[i], w[i + 1], xtol=1e-13, rtol=1e-15) for i in idx])


def test_lossless_blocked_line_poles_and_zeros():
    """Lossless line blocked at one end: Z_in = Z_0 coth(s L / c) has poles at f = k c/(2L) and
    zeros at f = (2k-1) c/(4L) (textbook, e.g. Stecki & Davis 1986); first 5 to 1e-6 relative."""
    c = Circuit(line_length=3.0, line_model="lossless")
    cw = float(c.wave_speed(P))
    L = 3.0
    f_hi = 5.3 * cw / (2 * L)
    X = lambda f: line.blocked_input_impedance(2j * np.pi * f, P, circuit=c).imag          # reactance
    B = lambda f: (1.0 / line.blocked_input_impedance(2j * np.pi * f, P, circuit=c)).imag  # susceptance
    # zeros of Z_in: X changes sign through 0 where |Z_in| is small; poles: B changes sign through 0
    zeros = [f for f in _imag_roots(X, 1.0, f_hi) if abs(B(np.array([f]))[0]) > abs(X(np.array([f]))[0])][:5]
    poles = [f for f in _imag_roots(B, 1.0, f_hi) if abs(X(np.array([f]))[0]) > abs(B(np.array([f]))[0])][:5]
    k = np.arange(1, 6)
    np.testing.assert_allclose(poles, k * cw / (2 * L), rtol=1e-6)
    np.testing.assert_allclose(zeros, (2 * k - 1) * cw / (4 * L), rtol=1e-6)


@pytest.mark.parametrize("model", ["lossless", "dissipative"])
def test_four_pole_determinant_is_one(model):
    """Reciprocity: det T = AD - BC = 1 (ISO 15086-1), over frequencies and a batch of lines."""
    c = Circuit(line_length=np.array([0.5, 3.0, 12.0]), line_diameter=np.array([8e-3, 16e-3, 25e-3]),
                line_model=model)
    s = 1j * np.geomspace(1.0, 1e5, 300)
    T = line.four_pole(s, P, circuit=c)
    assert T.shape == (3, 300, 2, 2)
    np.testing.assert_allclose(np.linalg.det(T), 1.0, atol=1e-9)


@pytest.mark.parametrize("model", ["lossless", "dissipative"])
def test_short_line_is_a_lumped_volume(model):
    """A short line blocked at its end tends to the lumped compliance A L / E: Z_in -> E / (s A L),
    with the relative deviation -(omega L / c)^2 / 3 of coth(x) = 1/x + x/3 + ... (so O(L^2))."""
    w = np.array([10.0, 100.0, 1000.0])
    devs = []
    for L in (0.2, 0.02, 0.002):
        c = Circuit(line_length=L, line_model=model)
        Z = line.blocked_input_impedance(1j * w, P, circuit=c)
        lumped = P.E / (1j * w * float(c.line_volume))
        dev = np.abs(Z / lumped - 1.0)
        bound = (w * L / float(c.wave_speed(P))) ** 2 / 3.0
        assert np.all(dev <= 1.05 * bound + 2e-5 * (model == "dissipative")), (L, dev, bound)
        devs.append(dev[-1])
    assert devs[2] < devs[1] < devs[0] and devs[2] < 1e-5


def test_laminar_low_frequency_limit():
    """D'Souza & Oldenburger: Z(s) -> 8 mu/(pi r^4) + (4/3) rho s / A as s -> 0 (laminar mean flow)."""
    c = Circuit(line_length=1.0, line_diameter=4e-3)
    s = np.array([1e-4j, 1e-3j])
    Z = line.series_impedance(s, P, circuit=c, flow=1e-7)      # Re << 2300: no turbulent correction
    r = 2e-3
    A = np.pi * r ** 2
    np.testing.assert_allclose(Z, 8 * P.mu / (np.pi * r ** 4) + 4 / 3 * P.rho * s / A, rtol=1e-8)


def test_reynolds_number_and_turbulent_resistance():
    """Re at 90 L/min in a 16 mm bore (4 rho Q / (pi d mu)) is about 5e4; the DC resistance of the
    dissipative line is L times the Blasius slope 1.75 f rho v / (2 d A)."""
    c = Circuit(line_length=5.0, line_diameter=16e-3)
    q = 90.0 / 60e3
    Re = float(c.reynolds_number(P, flow=q))
    assert Re == pytest.approx(4 * P.rho * q / (np.pi * 16e-3 * P.mu))
    assert 4.9e4 < Re < 5.2e4
    v = q / (np.pi * 16e-3 ** 2 / 4)
    f = 0.316 * Re ** -0.25
    slope = 1.75 * f * P.rho * v ** 2 / (2 * 16e-3) / q              # d(Delta p / L)/dQ
    B0 = line.four_pole(np.array([0.0j]), P, circuit=c, flow=q)[0, 0, 1]
    assert B0.real == pytest.approx(5.0 * slope, rel=1e-9)


def test_hose_wave_speed():
    """Korteweg: 1/E_eff = 1/E + d/(e E_w); c = sqrt(E_eff / rho)."""
    c = Circuit(line_length=2.0, line_diameter=16e-3, wall_thickness=4e-3, wall_modulus=2e9)
    E_eff = 1 / (1 / P.E + 16e-3 / (4e-3 * 2e9))
    assert float(c.wave_speed(P)) == pytest.approx(np.sqrt(E_eff / P.rho))
    assert float(c.wave_speed(P)) < float(Circuit(line_length=2.0).wave_speed(P))


def test_lossless_modes_are_quarter_wave():
    """V_s = 0, lossless: the modes (zeros of cosh(s L/c)) are omega_k = (2k-1) pi c / (2L)."""
    c = Circuit(line_length=4.0, line_model="lossless")
    m = line.modal_line(P, circuit=c, order=8)
    cw = float(c.wave_speed(P))
    np.testing.assert_allclose(m.poles.imag, (2 * np.arange(1, 9) - 1) * np.pi * cw / 8.0, rtol=1e-12)
    assert np.all(m.poles.real == 0)


def test_modal_model_converges_to_exact(capsys):
    """The modal source admittance converges to the exact dissipative one as the order grows
    (the table is printed for the closing note)."""
    c = Circuit(line_length=7.46)
    orders, err = line.modal_errors(P, circuit=c, max_order=120)
    m_band = int(np.ceil(line.DEFAULT_BAND * 7.46 / (np.pi * float(c.wave_speed(P))) + 0.5))
    table = {int(n): float(err[n - 1]) for n in (m_band, m_band + 5, 2 * m_band, 3 * m_band, 4 * m_band, 120)}
    with capsys.disabled():
        print("\nmodal order vs error of Y_o (7.46 m x 16 mm, dissipative, band 8e3 rad/s):",
              ", ".join(f"{k}: {v:.3g}" for k, v in table.items()))
    vals = list(table.values())
    assert all(b < a for a, b in zip(vals[:-2], vals[1:-1]))          # decreasing up to 4x the band's modes
    assert table[2 * m_band] < line.DEFAULT_TOL < table[m_band]
    # the automatic order meets the target, and the state-space model is the same response
    ml = line.modal_line(P, circuit=c)
    assert ml.error <= line.DEFAULT_TOL
    w = np.linspace(50.0, line.DEFAULT_BAND, 4001)
    exact = line.source_admittance(1j * w, P, circuit=c)
    approx = -ml.hybrid_response(1j * w)[:, 1, 1]
    assert np.max(np.abs(approx - exact)) * float(c.characteristic_impedance(P)) < 1.2 * line.DEFAULT_TOL


def test_modal_state_space_matches_its_response():
    """``ModalLine.state_space()`` (a control.StateSpace) gives the modal response (without the
    residual compliance, which is lumped into chamber A)."""
    import control
    ml = line.modal_line(P, circuit=Circuit(line_length=3.0, source_volume=0.2e-3))
    sys = ml.state_space()
    assert sys.input_labels == ["q_p", "p_2"] and sys.output_labels == ["p_1", "Q_2"]
    w = np.array([30.0, 700.0, 4000.0])
    H = ml.hybrid_response(1j * w)
    fr = control.frequency_response(sys, w).complex
    np.testing.assert_allclose(fr[0, 0], H[:, 0, 0], rtol=1e-10)
    np.testing.assert_allclose(fr[1, 0], H[:, 1, 0], rtol=1e-10)
    np.testing.assert_allclose(fr[1, 1] - 1j * w * ml.residual_compliance, H[:, 1, 1], rtol=1e-10)


def test_frequency_response_data_is_the_exact_admittance():
    import control
    c = Circuit(line_length=2.0)
    w = np.geomspace(1.0, 1e4, 50)
    frd = line.frequency_response_data(w, P, circuit=c)
    assert isinstance(frd, control.FrequencyResponseData)
    np.testing.assert_allclose(np.asarray(frd.complex).ravel(), line.source_admittance(1j * w, P, circuit=c))


def test_bad_line_input():
    with pytest.raises(ParameterError, match="line_length"):
        Circuit(line_length=-1.0)
    with pytest.raises(ParameterError, match="line_model"):
        Circuit(line_length=1.0, line_model="foo")
    with pytest.raises(ParameterError, match="wall_modulus"):
        Circuit(line_length=1.0, wall_thickness=1e-3)
    with pytest.raises(ParameterError, match="order"):
        line.modal_line(P, circuit=Circuit(line_length=1.0), order=0)
