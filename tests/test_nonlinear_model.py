"""The nonlinear model, Eqs. (8)-(18): three implementations agree, Jacobian, equilibrium, seats.

Routes: (a) the NumPy reference ``nonlinear_model.rhs``, (b) the plain-Python
``PlainRHS`` (scipy route and benchmark baseline), (c) the compiled ``simulation.kernels.rhs_jac``
with its analytic Jacobian (checked against finite differences of (a)).
"""
import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, operating_point, RATED_FLOW, state_matrices
from reliefvalve_lti.simulation import kernels as K
from reliefvalve_lti.nonlinear_model import (rhs, equilibrium, equilibrium_state, seat_forces, ssqrt, rsqrt,
                                             PlainRHS, DP_REG, STATE_INDEX)
from reliefvalve_lti.simulation import kernel_constants
from reliefvalve_lti.errors import ReliefValveError

MODELS = ["original", "contrast"]


def _random_states(model, rng, n=40, near_zero=False):
    """States around the operating point, some with seated-looking openings or tiny pressures."""
    op = operating_point()
    z0 = equilibrium_state(model=model)
    idx = STATE_INDEX[model]
    out = []
    for _ in range(n):
        z = z0.copy()
        for k in ("p_s", "p_b", "p_c"):
            z[idx[k]] = op.p_s * rng.uniform(0.7, 1.1) if not near_zero else rng.uniform(-2 * DP_REG, 2 * DP_REG)
        z[idx["y"]] = op.y * rng.uniform(-0.5, 2.0)
        z[idx["x"]] = op.x * rng.uniform(-0.5, 2.0)
        z[idx["v_y"]] = rng.normal(0, 0.5)
        z[idx["v_x"]] = rng.normal(0, 0.5)
        out.append(z)
    return out


def _kernel_rhs(c, model, z, q, seated=(False, False), jac=False):
    n = len(z)
    f = np.zeros(n)
    J = np.zeros((n, n))
    K.rhs_jac(c, 0 if model == "original" else 1, z, q, seated[0], seated[1], f, J, jac)
    return f, J


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("near_zero", [False, True])
@pytest.mark.parametrize("seated", [(False, False), (True, False), (True, True)])
def test_three_rhs_implementations_agree(table3, model, near_zero, seated):
    rng = np.random.default_rng(4)
    c = kernel_constants(table3)
    plain = PlainRHS(table3, model)
    plain.seat_y, plain.seat_x = seated
    plain.q0 = 1.2e-3
    for z in _random_states(model, rng, near_zero=near_zero):
        ref = rhs(z, table3, flow=1.2e-3, model=model, seated=seated)
        f, _ = _kernel_rhs(c, model, z, 1.2e-3, seated)
        scale = np.abs(ref) + 1e-300
        assert np.all(np.abs(f - ref) <= 1e-12 * np.maximum(scale, np.max(np.abs(ref)) * 1e-3))
        assert np.allclose(plain(0.0, z), ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))


@pytest.mark.parametrize("model", MODELS)
def test_analytic_jacobian_vs_finite_differences(table3, model):
    """Kernel Jacobian = central differences of the NumPy rhs, away from the kinks (y, x > 0)."""
    rng = np.random.default_rng(7)
    c = kernel_constants(table3)
    idx = STATE_INDEX[model]
    for z in _random_states(model, rng, n=15):
        z[idx["y"]] = abs(z[idx["y"]]) + 1e-5
        z[idx["x"]] = abs(z[idx["x"]]) + 1e-5
        _, J = _kernel_rhs(c, model, z, RATED_FLOW, jac=True)
        n = len(z)
        Jn = np.zeros((n, n))
        for j in range(n):
            h = 1e-6 * max(abs(z[j]), 1e-4 if j not in (idx["p_s"], idx["p_c"], idx["p_b"]) else 1e3)
            zp, zm = z.copy(), z.copy()
            zp[j] += h
            zm[j] -= h
            Jn[:, j] = (rhs(zp, table3, flow=RATED_FLOW, model=model) - rhs(zm, table3, flow=RATED_FLOW, model=model)) / (2 * h)
        rowscale = np.max(np.abs(Jn) * np.abs(np.where(z == 0, 1, z))[None, :], axis=1, keepdims=True)
        err = np.abs(J - Jn) * np.abs(np.where(z == 0, 1, z))[None, :] / rowscale
        assert np.max(err) < 1e-6


@pytest.mark.parametrize("model", MODELS)
def test_kernel_jacobian_at_operating_point_is_the_linear_model(table3, model):
    """At the operating point the analytic Jacobian equals the symbolic A (Eqs. 19-27) to 1e-12."""
    z0 = equilibrium_state(table3, model=model)
    _, J = _kernel_rhs(kernel_constants(table3), model, z0, RATED_FLOW, jac=True)
    A = state_matrices(table3, model=model).A
    assert np.allclose(J, A, rtol=1e-11, atol=1e-12 * np.max(np.abs(A)))


@pytest.mark.parametrize("model", MODELS)
def test_seated_rows_are_zero(table3, model):
    z = equilibrium_state(table3, model=model)
    idx = STATE_INDEX[model]
    z[idx["y"]] = z[idx["v_y"]] = 0.0
    f, J = _kernel_rhs(kernel_constants(table3), model, z, RATED_FLOW, (True, False), jac=True)
    assert f[idx["y"]] == 0 and f[idx["v_y"]] == 0
    assert not J[idx["y"]].any() and not J[idx["v_y"]].any()
    assert J[idx["p_s"], idx["y"]] == 0          # no main-port flow at y = 0 (no leak)


def test_regularisation_inactive_at_the_operating_point(table3):
    """Every pressure and pressure difference under a square root is >> DP_REG at 90 L/min."""
    op = operating_point(table3)
    for dp in (op.p_s, op.p_c, op.p_s - op.p_c):
        assert dp > 1e3 * DP_REG
        assert ssqrt(dp) == pytest.approx(np.sqrt(dp), rel=1e-15)
        assert rsqrt(dp) == pytest.approx(np.sqrt(dp), rel=1e-15)


def test_regularised_roots_are_c1_and_sign_correct():
    r = DP_REG
    for fn, odd in ((ssqrt, True), (rsqrt, False)):
        for side in (1, -1):
            a, b = side * r * (1 - 1e-9), side * r * (1 + 1e-9)
            assert fn(a) == pytest.approx(fn(b), rel=1e-8)
            h = r * 1e-6
            da = (fn(a) - fn(a - side * h)) / h
            db = (fn(b + side * h) - fn(b)) / h
            assert da == pytest.approx(db, rel=1e-4)
    assert ssqrt(-4e6) == -2e3 and ssqrt(4e6) == 2e3 and ssqrt(0.0) == 0.0
    assert rsqrt(-4e6) == 2e3 and rsqrt(0.0) > 0


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("flow_l_min", [30.0, 90.0, 150.0])
def test_newton_equilibrium_equals_static_operating_point(table3, model, flow_l_min):
    """Independent routes: Newton on rhs(z) = 0 vs bisection on the static Eqs. (1)-(7)."""
    q = flow_l_min / 60e3
    z = equilibrium(table3, flow=q, model=model)
    op = operating_point(table3, q, warn=False)
    idx = STATE_INDEX[model]
    for k in ("p_s", "p_c", "x", "y"):
        assert z[idx[k]] == pytest.approx(getattr(op, k), rel=1e-9)
    assert z[idx["p_b"]] == pytest.approx(op.p_c, rel=1e-9)      # Eq. (6): p_b = p_c in steady state
    assert abs(z[idx["v_y"]]) < 1e-12 and abs(z[idx["v_x"]]) < 1e-12


def test_seat_forces_at_the_seat(table3):
    z = np.array([21e6, 20e6, 20e6, 0.0, 0.0, 0.0, 0.0])
    F_y, F_x = seat_forces(z, table3)
    assert F_y == pytest.approx(table3.A_1 * 1e6 - table3.k_1 * table3.y_0, rel=1e-14)
    assert F_x == pytest.approx(table3.A_2 * 20e6 - table3.k_2 * table3.x_0, rel=1e-14)
    p = PlainRHS(table3)
    assert p.force_y(z) == pytest.approx(F_y, rel=1e-14) and p.force_x(z) == pytest.approx(F_x, rel=1e-14)


def test_bad_model_name(table3):
    with pytest.raises(ReliefValveError, match="model"):
        rhs(np.zeros(7), table3, model="orignal")
    with pytest.raises(ReliefValveError, match="model"):
        PlainRHS(table3, "x")


@pytest.mark.parametrize("model", MODELS)
def test_analytic_jacobian_in_the_regularised_zone(table3, model):
    """Near zero pressure (a step from rest) the regularised roots' derivatives are right too."""
    rng = np.random.default_rng(11)
    c = kernel_constants(table3)
    idx = STATE_INDEX[model]
    for z in _random_states(model, rng, n=15, near_zero=True):
        z[idx["y"]] = abs(z[idx["y"]]) + 1e-5
        z[idx["x"]] = abs(z[idx["x"]]) + 1e-5
        _, J = _kernel_rhs(c, model, z, 1e-4, jac=True)
        for j in (idx["p_s"], idx["p_c"]):
            h = 1e-3
            zp, zm = z.copy(), z.copy()
            zp[j] += h
            zm[j] -= h
            col = (rhs(zp, table3, flow=1e-4, model=model) - rhs(zm, table3, flow=1e-4, model=model)) / (2 * h)
            assert np.allclose(J[:, j], col, rtol=1e-5, atol=1e-6 * np.max(np.abs(col)))
