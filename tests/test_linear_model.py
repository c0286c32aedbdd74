"""Linear models, Eqs. (19)-(27): symbolic route vs numeric Jacobian of Eqs. (8)-(18)."""
import numpy as np
import pytest

from reliefvalve_lti import (ValveParameters, state_space, state_matrices, poles, jacobian, rhs,
                             equilibrium_state, operating_point)
from reliefvalve_lti.errors import MainStageClosedError, ReliefValveError


def _rel_diff(A_num, A_sym):
    mask = A_sym != 0
    return np.max(np.abs(A_num[mask] - A_sym[mask]) / np.abs(A_sym[mask])), np.max(np.abs(A_num[~mask]), initial=0)


@pytest.mark.parametrize("model", ["original", "contrast"])
def test_two_routes_agree(table3, model):
    """(a) symbolic linearisation, (b) numeric Jacobian of the nonlinear RHS: 1e-9 relative."""
    A_num, B_num = jacobian(table3, model=model)
    m = state_matrices(table3, model=model)
    rel, off = _rel_diff(A_num, m.A)
    assert rel < 1e-9
    assert off < 1e-9 * np.max(np.abs(m.A))
    assert np.allclose(B_num, m.B, rtol=1e-9, atol=0)


@pytest.mark.parametrize("model", ["original", "contrast"])
def test_equilibrium_is_the_operating_point(table3, model):
    z0 = equilibrium_state(table3, model=model)
    f = rhs(z0, table3, model=model)
    A = state_matrices(table3, model=model).A
    # the residual is below what a 1e-9 relative perturbation of the state would cause
    assert np.all(np.abs(f) <= 1e-9 * (np.abs(A) @ np.abs(z0)))
    op = operating_point(table3)
    assert z0[0] == op.p_s and z0[-2] == op.x


def test_state_space_named_signals(table3):
    sys = state_space(table3)
    assert sys.nstates == 7 and sys.ninputs == 1
    assert sys.state_labels == ["p_s", "p_b", "p_c", "y", "dy/dt", "x", "dx/dt"]
    assert sys.output_labels == ["p_s", "p_b", "p_c", "y", "x"]
    assert sys.input_labels == ["Q"]
    c = state_space(table3, model="contrast")
    assert c.state_labels == ["p_s", "p_c", "y", "dy/dt", "x", "dx/dt"]


def test_dc_gain_is_static_slope(table3):
    """Independent route: the DC gain Q -> p_s equals the slope of the static p-Q curve."""
    q, h = 1.5e-3, 1e-7
    slope = (operating_point(table3, q + h).p_s - operating_point(table3, q - h).p_s) / (2 * h)
    for model in ("original", "contrast"):
        sys = state_space(table3, flow=q, model=model)
        assert sys.dcgain()[0] == pytest.approx(slope, rel=1e-6)


def test_poles_table3_regression(table3):
    """Regression values (not paper values) of the full coupled models at 90 L/min."""
    po = poles(table3)
    pc = poles(table3, model="contrast")
    assert np.all(po.real < 0) and np.all(pc.real < 0)
    assert po[0] == pytest.approx(complex(-349.87, 325.145), rel=1e-4) or \
        po[0] == pytest.approx(complex(-349.87, -325.145), rel=1e-4)
    assert np.min(-pc.real / np.abs(pc)) == pytest.approx(0.1065, abs=5e-4)
    assert po.shape == (7,) and pc.shape == (6,)


def test_batched_matrices_match_single(table3):
    b = ValveParameters.batch(d_r2=np.linspace(0.4e-3, 2e-3, 6))
    m = state_matrices(b, flow=1.2e-3)
    assert m.A.shape == (6, 7, 7)
    for i in range(6):
        assert np.allclose(m.A[i], state_matrices(b[i], flow=1.2e-3).A, rtol=1e-13, atol=0)


def test_main_closed_is_a_clear_error(table3):
    with pytest.raises(MainStageClosedError, match="linear model needs the main stage open"):
        state_space(table3, flow=1e-5)


def test_bad_model_name(table3):
    with pytest.raises(ReliefValveError, match="model: 'foo'"):
        state_space(table3, model="foo")
