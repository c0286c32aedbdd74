"""Tests of the generic LTI helpers (reliefvalve_lti.lti) against textbook values and
python-control."""
import math

import control
import numpy as np
import pytest

from reliefvalve_lti import lti


# -- frequency_response ------------------------------------------------------------------------

def test_frequency_response_first_order_textbook():
    """G = 1/(s + 1): |G(j1)| = 1/sqrt(2), arg G(j1) = -45 deg, G(0) = 1 (textbook)."""
    G = control.tf([1.0], [1.0, 1.0])
    H = lti.frequency_response(G, [0.0, 1.0])
    assert H[0] == pytest.approx(1.0, abs=1e-15)
    assert abs(H[1]) == pytest.approx(1 / math.sqrt(2), rel=1e-14)
    assert np.degrees(np.angle(H[1])) == pytest.approx(-45.0, abs=1e-12)


def test_frequency_response_keeps_the_order_given():
    """python-control sorts the frequencies; the helper returns them in the caller's order."""
    G = control.tf([2.0, 1.0], [1.0, 3.0, 5.0])
    w = np.array([10.0, 0.1, 3.0, 1.0])
    H = lti.frequency_response(G, w)
    assert np.array_equal(H, np.polyval([2.0, 1.0], 1j * w) / np.polyval([1.0, 3.0, 5.0], 1j * w))


def test_frequency_response_state_space_equals_transfer_function():
    """The same system as StateSpace and TransferFunction: one response (to rounding)."""
    G = control.tf([1.0, 4.0], [1.0, 2.0, 10.0])
    w = np.logspace(-2, 3, 50)
    assert np.allclose(lti.frequency_response(control.ss(G), w), lti.frequency_response(G, w), rtol=1e-12)


def test_frequency_response_rejects_mimo():
    sys = control.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="SISO"):
        lti.frequency_response(sys, [1.0])


# -- wrap_phase_deg ----------------------------------------------------------------------------------

@pytest.mark.parametrize("phase, wrapped", [(-180.0, 180.0), (180.0, 180.0), (190.0, -170.0),
                                            (-190.0, 170.0), (720.0, 0.0), (-359.0, 1.0), (45.0, 45.0)])
def test_wrap_phase_deg_into_half_open_interval(phase, wrapped):
    """Wrapped into (-180, 180]: -180 maps to +180."""
    assert float(lti.wrap_phase_deg(phase)) == pytest.approx(wrapped, abs=1e-12)


# -- damping_ratio -------------------------------------------------------------------------------------

def test_damping_ratio_second_order_textbook():
    """s^2 + 2 zeta wn s + wn^2 with zeta = 0.3, wn = 50 rad/s: both poles have zeta = 0.3."""
    zeta, wn = 0.3, 50.0
    poles = np.roots([1.0, 2 * zeta * wn, wn ** 2])
    assert lti.damping_ratio(poles) == pytest.approx([zeta, zeta], rel=1e-12)
    assert control.damp(control.tf([wn ** 2], [1.0, 2 * zeta * wn, wn ** 2]), doprint=False)[1] == \
        pytest.approx(lti.damping_ratio(poles), rel=1e-12)


def test_damping_ratio_conventions():
    """Origin 0.0 (marginally stable), stable real pole 1, unstable real pole -1, imaginary axis 0."""
    z = lti.damping_ratio([0.0, -5.0, 2.0, 3j, -3 + 4j])
    assert z.tolist() == [0.0, 1.0, -1.0, 0.0, 0.6]
    assert lti.damping_ratio(0.0) == 0.0
    assert not np.isnan(lti.damping_ratio(np.zeros(3))).any()


# -- bisection ----------------------------------------------------------------------------------------

def test_bisect_scalar_finds_sqrt2():
    """x^2 = 2 on [1, 2]: the bracket closes on sqrt(2)."""
    lo, hi = lti.bisect(lambda x: x * x > 2.0, 1.0, 2.0, n=60)
    assert lo <= math.sqrt(2) <= hi
    assert hi - lo < 1e-15
    assert isinstance(lo, float)


def test_bisect_either_orientation():
    """True at lo or at hi: the same root (cos x = 0 at pi/2 on [1, 2])."""
    a = lti.bisect(lambda x: math.cos(x) > 0, 1.0, 2.0, n=55)
    b = lti.bisect(lambda x: math.cos(x) <= 0, 1.0, 2.0, n=55)
    assert 0.5 * (a[0] + a[1]) == pytest.approx(math.pi / 2, abs=1e-15)
    assert a == b


def test_bisect_vectorised_roots():
    """x^2 = c for c = 2, 3, 5 on [0, 3] at once."""
    c = np.array([2.0, 3.0, 5.0])
    lo, hi = lti.bisect(lambda x: x * x > c, np.zeros(3), np.full(3, 3.0), n=60)
    assert 0.5 * (lo + hi) == pytest.approx(np.sqrt(c), rel=1e-15)


def test_bisect_at_lo_skips_the_evaluation():
    calls = []

    def f(x):
        calls.append(x)
        return x > 0.25
    lti.bisect(f, 0.0, 1.0, n=10, at_lo=False)
    assert len(calls) == 10
    lti.bisect(f, 0.0, 1.0, n=10)
    assert len(calls) == 21


def test_log_bisect_first_order_half_power():
    """|1/(1 + j w/wc)| = 1/sqrt(2) at w = wc = 250 rad/s (half power), geometric midpoints."""
    wc = 250.0
    lo, hi = lti.log_bisect(lambda w: 1.0 / np.hypot(1.0, w / wc) < np.sqrt(0.5), 1.0, 1e5, n=60)
    assert float(np.sqrt(lo * hi)) == pytest.approx(wc, rel=1e-13)
    lo, hi = lti.log_bisect(lambda w: 1.0 / np.hypot(1.0, w / wc) < np.sqrt(0.5),
                            np.array([1.0, 10.0]), np.array([1e4, 1e3]), n=60)
    assert np.sqrt(lo * hi) == pytest.approx([wc, wc], rel=1e-13)


# -- modal form --------------------------------------------------------------------------------------

def _mass_spring(zeta=0.2, wn=30.0):
    A = np.array([[0.0, 1.0], [-wn ** 2, -2 * zeta * wn]])
    B = np.array([[0.0], [wn ** 2]])
    C = np.array([1.0, 0.0])
    return A, B, C


def test_modal_form_poles_dc_and_damping():
    """Second-order system wn = 30 rad/s, zeta = 0.2: poles, DC gain 1, damping 0.2 (textbook)."""
    A, B, C = _mass_spring()
    m = lti.modal_form(A, B, C)
    assert np.sort_complex(m.poles) == pytest.approx(np.sort_complex(np.roots([1, 12.0, 900.0])), rel=1e-12)
    assert float(m.dc) == pytest.approx(1.0, rel=1e-14)
    assert lti.damping_ratio(m.poles) == pytest.approx([0.2, 0.2], rel=1e-12)
    # resonance: |H(j wn)| = 1/(2 zeta) = 2.5
    assert abs(m.response(30.0)) == pytest.approx(2.5, rel=1e-12)


@pytest.mark.parametrize("method", ["inv", "solve"])
def test_modal_response_equals_python_control(method):
    """The modal response equals control.frequency_response of the same StateSpace."""
    rng = np.random.default_rng(3)
    A = np.diag([-1.0, -10.0, -100.0, -1e3]) + 0.3 * rng.normal(size=(4, 4))
    B = rng.normal(size=(4, 1))
    C = rng.normal(size=4)
    w = np.logspace(-1, 4, 40)
    ref = lti.frequency_response(control.ss(A, B, C[None, :], 0.0), w)
    m = lti.modal_form(A, B, C, method=method)
    assert m.response(w) == pytest.approx(ref, rel=1e-10)
    assert float(m.dc) == pytest.approx(float(np.real(lti.frequency_response(control.ss(A, B, C[None, :], 0.0), 0.0)[0])),
                                        rel=1e-12)


def test_modal_form_batched_shapes_and_per_design_frequencies():
    """A batch of three second-order systems; per-design frequencies (each its wn)."""
    wns = np.array([10.0, 20.0, 40.0])
    A = np.stack([_mass_spring(0.1, wn)[0] for wn in wns])
    B = np.stack([_mass_spring(0.1, wn)[1] for wn in wns])
    m = lti.modal_form(A, B, np.array([1.0, 0.0]))
    assert m.poles.shape == (3, 2) and m.residues.shape == (3, 2) and m.dc.shape == (3,)
    assert m.response(np.logspace(0, 2, 5)).shape == (3, 5)
    # |H(j wn)| = 1/(2 zeta) = 5 for each design, evaluated at its own wn
    assert np.abs(m.response(wns[:, None])[:, 0]) == pytest.approx([5.0, 5.0, 5.0], rel=1e-12)
    # a batched output row (1, n) per design gives the same numbers
    mb = lti.modal_form(A, B, np.broadcast_to([[1.0, 0.0]], (3, 1, 2)))
    assert mb.dc == pytest.approx(m.dc, rel=1e-15)
    assert mb.response(15.0) == pytest.approx(m.response(15.0), rel=1e-14)


def test_modal_terms_sum_to_response():
    A, B, C = _mass_spring()
    m = lti.modal_form(A, B, C)
    w = np.array([1.0, 30.0, 300.0])
    assert np.sum(m.terms(w), axis=-1) == pytest.approx(m.response(w), rel=1e-15)


def test_modal_form_bad_method():
    A, B, C = _mass_spring()
    with pytest.raises(ValueError, match="method"):
        lti.modal_form(A, B, C, method="qr")


def test_lti_imports_no_control_at_module_level():
    """python-control is imported inside functions only (cheap import, no hard dependency here)."""
    import ast
    import inspect
    tree = ast.parse(inspect.getsource(lti))
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = {a.name.split(".")[0] for n in top for a in n.names} | {getattr(n, "module", None) for n in top}
    assert "control" not in names


@pytest.mark.parametrize("levels", [2, 3, 5, "auto"])
def test_speculative_bisection_is_the_same_bisection(levels):
    """levels > 1 calls the predicate once per several halvings, with every midpoint those halvings
    can reach: the walk takes exactly the midpoints of one halving per call, so the bracket is the
    same to the last bit (vectorised, scalar, to floating-point resolution, geometric midpoints)."""
    rng = np.random.default_rng(7)
    c = rng.uniform(0.1, 50.0, 40)
    calls = []

    def f(x):
        calls.append(np.shape(x))
        return np.sin(x) * x * x > c

    ref = lti.bisect(lambda x: np.sin(x) * x * x > c, np.zeros(40), np.full(40, 7.0), n=47)
    got = lti.bisect(f, np.zeros(40), np.full(40, 7.0), n=47, levels=levels)
    assert np.array_equal(ref[0], got[0]) and np.array_equal(ref[1], got[1])
    k = 1 if levels == "auto" else levels                    # "auto": one halving per call for 40 brackets
    assert len(calls) == 1 + -(-47 // k)                     # f(lo), then one call per k halvings
    assert calls[1] == ((2 ** k - 1, 40) if k > 1 else (40,))
    ref = lti.bisect(lambda x: x ** 3 > c, np.zeros(40), np.full(40, 4.0), n=200, until_resolution=True)
    got = lti.bisect(lambda x: x ** 3 > c, np.zeros(40), np.full(40, 4.0), n=200, until_resolution=True,
                     levels=levels)
    assert np.array_equal(ref[0], got[0]) and np.array_equal(ref[1], got[1])
    assert np.all(np.nextafter(got[0], np.inf) == got[1])  # down to adjacent floats
    ref = lti.bisect(lambda x: x * x > 2.0, 1.0, 2.0, n=60)
    got = lti.bisect(lambda x: x * x > 2.0, 1.0, 2.0, n=60, levels=levels)
    assert ref == got and isinstance(got[0], float)
    ref = lti.log_bisect(lambda w: 1.0 / np.hypot(1.0, w / 250.0) < np.sqrt(0.5), 1.0, 1e5, n=53)
    got = lti.log_bisect(lambda w: 1.0 / np.hypot(1.0, w / 250.0) < np.sqrt(0.5), 1.0, 1e5, n=53, levels=levels)
    assert ref == got


def test_auto_levels_budget():
    """(2^k - 1) brackets x size within the budget, at least one halving per call."""
    assert [lti.auto_levels(s) for s in (1, 2, 12, 37, 256, 10 ** 6)] == [8, 7, 4, 2, 1, 1]
    assert lti.auto_levels(1, budget=7) == 3
    calls = []
    lti.bisect(lambda x: calls.append(np.shape(x)) or x > 1.0, np.zeros(3), np.full(3, 2.0), n=12, levels="auto")
    assert calls[1] == (2 ** lti.auto_levels(3) - 1, 3)      # a few brackets: several halvings per call
    with pytest.raises(ValueError, match="levels"):
        lti.bisect(lambda x: x > 1.0, np.zeros(2), np.full(2, 2.0), n=5, levels=0)


@pytest.mark.parametrize("levels", [1, 3, "auto"])
def test_bisect_tolerance_stops_as_the_while_loop(levels):
    """tol: stop once the bracket is no wider than tol, checked before each halving, the same floats as
    ``while abs(b - a) > tol: m = 0.5 (a + b); ...`` (scalar and speculative)."""
    a, b = 0.3e-3, 0.35e-3
    while abs(b - a) > 1e-9:
        m = 0.5 * (a + b)
        if m * m < 1.1e-7:
            a = m
        else:
            b = m
    got = lti.bisect(lambda x: x * x < 1.1e-7, 0.3e-3, 0.35e-3, n=200, at_lo=True, tol=1e-9, levels=levels)
    assert got == (a, b) and abs(b - a) <= 1e-9 < 2 * abs(b - a)
