"""Acceptance checks of the inlet line in the nonlinear time domain.

Every simulated number is compared with an independent route:

* the plain reference of the coupled model (``nonlinear_model.rhs_circuit``) against the linear
  coupled model ``linear_model.poles(circuit=)`` (its numeric Jacobian) and against the compiled
  kernel's right-hand side;
* water hammer: the Joukowsky rise ``rho c dv`` and the return of the wave after ``2 L / c``
  (Wylie & Streeter, *Fluid Transients in Systems*, 1993, Sec. 1.3);
* the line ended by an orifice: its dominant mode found by Newton's method on the exact
  dissipative four-pole model (``line.four_pole``, D'Souza & Oldenburger 1964) with the
  linearised orifice as termination -- not on the modal model;
* the valve in its circuit: growth or decay rate and frequency of the critical coupled mode of
  the linear model (``poles(circuit=)``) on both sides of the stability boundary;
* the pump ripple: the frequency-domain spectrum ``ripple.pressure_ripple(circuit=)``.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.line import four_pole, line_data, modal_line
from reliefvalve_lti.linear_model import poles, state_space
from reliefvalve_lti.lti import damping_ratio
from reliefvalve_lti.nonlinear_model import (PlainCircuitRHS, circuit_outputs, equilibrium_state_circuit, rhs,
                                             rhs_circuit)

P = ValveParameters()
L_EQ = float(Circuit.equal_volume(1.5e-3).line_length)       # 7.46 m of 16 mm bore: the paper's 1.5 L


# -- helpers: independent references ---------------------------------------------------------------
def exact_orifice_mode(params, *, circuit, flow, R_o, C_end=0.0, guess):
    """Zero of the exact characteristic function of pump (flow source + source volume), line and a
    terminating admittance ``Y_t = 1/R_o + s C_end`` [m^3/(Pa s)], by Newton's method.

    ``[P_1, Q_1] = T [P_2, Q_2]`` (four-pole), ``Q_2 = Y_t P_2``, free response ``Q_1 + s C_s P_1 = 0``:
    ``F(s) = C + D Y_t + s C_s (A + B Y_t)`` [m^3/(Pa s)].
    """
    g = line_data(params, circuit=circuit, flow=flow)

    def F(s):
        T = four_pole(np.array([s]), data=g, circuit=None)[0]
        Yt = 1.0 / R_o + s * C_end
        return T[1, 0] + T[1, 1] * Yt + s * float(g.C_s) * (T[0, 0] + T[0, 1] * Yt)

    s = complex(guess)
    for _ in range(60):
        h = 1e-6 * abs(s)
        ds = -F(s) / ((F(s + h) - F(s - h)) / (2 * h))
        s += ds
        if abs(ds) < 1e-12 * abs(s):
            return s
    raise AssertionError("Newton's method did not converge")


def fit_damped(t, y, guesses):
    """Least-squares fit of ``c0 + sum_k exp(sigma_k t) (a_k cos w_k t + b_k sin w_k t)`` (variable
    projection: the amplitudes by linear least squares); returns the fitted ``sigma_k + j w_k``."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    scale = np.array([abs(g) for g in guesses])

    def basis(x):
        cols = [np.ones_like(t)]
        for k in range(len(guesses)):
            s, w = x[2 * k] * scale[k], x[2 * k + 1] * scale[k]
            e = np.exp(s * t)
            cols += [e * np.cos(w * t), e * np.sin(w * t)]
        return np.stack(cols, -1)

    def res(x):
        M = basis(x)
        coef, *_ = np.linalg.lstsq(M, y, rcond=None)
        return (M @ coef - y) / np.max(np.abs(y))

    x0 = np.ravel([[g.real / abs(g), abs(g.imag) / abs(g)] for g in guesses])
    r = least_squares(res, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return np.array([complex(r.x[2 * k] * scale[k], r.x[2 * k + 1] * scale[k]) for k in range(len(guesses))])


def critical_mode(params, circuit, flow=None):
    """Least damped coupled pole (upper half plane) and its eigenvector in the states of
    ``state_space(circuit=)`` (valve states, then the line's modal states)."""
    A = state_space(params, circuit=circuit, flow=flow).A
    ev, V = np.linalg.eig(A)
    up = np.nonzero(ev.imag > 0)[0]
    k = up[np.argmin(damping_ratio(ev[up]))]
    v = V[:, k] / V[0, k]
    return ev[k], v


# -- the plain reference of the coupled model --------------------------------------------------------
@pytest.mark.parametrize("model", ["original", "contrast"])
def test_reference_rhs_linearises_to_the_coupled_linear_model(model):
    """The numeric Jacobian of ``rhs_circuit`` at the coupled equilibrium has the eigenvalues of
    ``poles(circuit=)`` (valve Eqs. 19-27 + modal line, coupled by control.interconnect) to 1e-7
    relative; the equilibrium is a root of the right-hand side and carries the flow through the line."""
    pv = P.replace(V_A=100e-6)
    c = Circuit.equal_volume(1.5e-3)
    q = pv.rated_flow
    ml = modal_line(pv, circuit=c, flow=q)
    z0 = equilibrium_state_circuit(pv, line=ml, flow=q, model=model)
    f0 = rhs_circuit(z0, pv, line=ml, flow=q, model=model)
    assert np.max(np.abs(f0[0])) * pv.V_A / pv.E < 1e-9 * q           # chamber A balance [m^3/s]
    _, Q2 = circuit_outputs(z0, pv, line=ml, flow=q, model=model)
    assert Q2 == pytest.approx(q, rel=1e-9)                               # H_21(0) = 1, H_22(0) = 0
    n = len(z0)
    J = np.zeros((n, n))
    for j in range(n):
        h = 1e-6 * max(abs(z0[j]), 1e-3)         # velocities: 1 mm/s scale (round-off)
        zp, zm = z0.copy(), z0.copy()
        zp[j] += h
        zm[j] -= h
        J[:, j] = (rhs_circuit(zp, pv, line=ml, flow=q, model=model)
                   - rhs_circuit(zm, pv, line=ml, flow=q, model=model)) / (2 * h)
    ev = np.linalg.eigvals(J)
    ref = poles(pv, circuit=c, flow=q, model=model)
    assert max(np.min(np.abs(ev - e)) / abs(e) for e in ref) < 1e-7


def test_plain_reference_equals_the_numpy_reference():
    """``PlainCircuitRHS`` (plain floats for the valve) equals ``rhs_circuit`` at random states to 1e-12."""
    pv = P.replace(V_A=100e-6)
    ml = modal_line(pv, circuit=Circuit(line_length=3.0))
    z0 = equilibrium_state_circuit(pv, line=ml)
    f = PlainCircuitRHS(pv, ml)
    rng = np.random.default_rng(3)
    for q in (0.0, 0.5 * pv.rated_flow, pv.rated_flow):
        z = z0 * (1.0 + 0.2 * rng.standard_normal(len(z0)))
        f.q0, f.dq, f.t0 = q, 0.0, 0.0
        a = rhs_circuit(z, pv, line=ml, flow=q)
        b = np.asarray(f(0.0, z))
        assert np.all(np.abs(a - b) <= 1e-12 * np.abs(a) + 1e-300)


def test_reference_of_a_vanishing_line_is_the_valve_with_the_line_volume():
    """A 1 mm line: the valve part of ``rhs_circuit`` at the valve's equilibrium is Eq. (8)-(18) of the
    isolated valve fed by the pump flow, chamber A enlarged by the (negligible) line compliance."""
    ml = modal_line(P, circuit=Circuit(line_length=1e-3))
    z0 = equilibrium_state_circuit(P, line=ml)
    zv = z0[:7] * np.array([1.001, 0.999, 1.0, 1.01, 0.0, 1.0, 0.0])
    z = np.concatenate([zv, np.linalg.solve(ml.uniform().matrices()[0],
                                            -ml.uniform().matrices()[1] @ [P.rated_flow, zv[0]])])
    a = rhs_circuit(z, P, line=ml)[:7]
    b = rhs(zv, P)
    np.testing.assert_allclose(a[1:], b[1:], rtol=1e-9)
    assert a[0] == pytest.approx(b[0], rel=2e-4)        # line volume 2e-7 m^3 against V_A = 1.5e-3 m^3


# -- frequency-domain references --------------------------------------------------------------------
def test_exact_orifice_mode_lossless_closed_form():
    """Lossless line, flow source at the pump end, resistance ``R_o`` at the other: the modes are
    ``s = (c / 2L) ln r + j k pi c / L`` with the reflection coefficient ``r = (R_o - Z_0)/(R_o + Z_0)``
    (Wylie & Streeter 1993, Sec. 1.3: a wave reflected with factor r at the orifice and 1 at the
    pump, period 2L/c).  Checks the Newton helper that the simulated tests use."""
    c = Circuit(line_length=7.5, line_model="lossless")
    Z0 = float(c.characteristic_impedance(P))
    cw = float(c.wave_speed(P))
    R = 3.0 * Z0
    r = (R - Z0) / (R + Z0)
    ref = cw / (2 * 7.5) * math.log(r) + 1j * math.pi * cw / 7.5
    s = exact_orifice_mode(P, circuit=c, flow=1e-3, R_o=R, guess=ref * (1.05 + 0.02j))
    assert abs(s - ref) / abs(ref) < 1e-9


def test_critical_mode_of_the_valve_in_the_paper_volume_line():
    """``poles(circuit=equal_volume(1.5 L))`` with a 100 mL valve chamber: the critical mode is a line
    mode near 5.6e3 rad/s, damping ratio -0.0009 (R2 valve, Table 3 otherwise, 90 L/min)."""
    lam, _ = critical_mode(P.replace(V_A=100e-6), Circuit.equal_volume(1.5e-3))
    assert lam.imag == pytest.approx(5607.3, rel=1e-4)
    assert damping_ratio(lam) == pytest.approx(-0.000903, abs=5e-6)


@pytest.mark.parametrize("va, length, T", [(20e-6, L_EQ, 0.05), (20e-6, 0.3, 0.02)],
                         ids=["unstable-7.46m", "stable-0.3m"])
def test_reference_follows_the_critical_mode(va, length, T):
    """The plain reference (scipy LSODA at rtol 1e-9), started at the coupled equilibrium plus
    1 kPa along the critical mode, grows/decays at Re(lambda) (within 1 %) and oscillates at
    Im(lambda) (within 0.1 %): the nonlinear coupling is the linear one near the equilibrium."""
    pv = P.replace(V_A=va)
    c = Circuit(line_length=length)
    lam, v = critical_mode(pv, c)
    ml = modal_line(pv, circuit=c)
    z0 = equilibrium_state_circuit(pv, line=ml)
    f = PlainCircuitRHS(pv, ml)
    f.q0 = pv.rated_flow
    sol = solve_ivp(f, (0.0, T), z0 + 1e3 * np.real(v), method="LSODA", rtol=1e-9,
                    atol=1e-9 * np.maximum(np.abs(z0), 1.0), dense_output=True)
    t = np.linspace(0.0, T, 8001)
    fit = fit_damped(t, sol.sol(t)[0] - z0[0], [complex(0.5 * lam.real, 1.01 * lam.imag)])[0]
    assert fit.real == pytest.approx(lam.real, rel=0.01)
    assert fit.imag == pytest.approx(lam.imag, rel=1e-3)
