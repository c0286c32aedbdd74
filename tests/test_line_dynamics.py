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
from scipy.optimize import least_squares

from reliefvalve_lti import ValveParameters, FlowProfile, simulate, simulate_line
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.line import four_pole, line_data, modal_line
from reliefvalve_lti.linear_model import poles, state_space
from reliefvalve_lti.lti import damping_ratio
from reliefvalve_lti.ripple import PumpRipple, pressure_ripple, simulate_ripple
from reliefvalve_lti.simulation import warm_up
from reliefvalve_lti.simulation.inlet_line import circuit_rhs, line_pack
from reliefvalve_lti.nonlinear_model import PlainRHS, circuit_outputs, equilibrium_state_circuit, rhs, rhs_circuit
from reliefvalve_lti.simulation.solvers import PlainCircuitRHS

P = ValveParameters()
L_EQ = float(Circuit.equal_volume(1.5e-3).line_length)       # 7.46 m of 16 mm bore: the paper's 1.5 L


@pytest.fixture(scope="module")
def compiled():
    """Compile (or load from the numba cache) the simulator's kernels once for the module."""
    return warm_up()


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
    from threadpoolctl import threadpool_limits
    with threadpool_limits(1, user_api="blas"):        # small dense problems: threads only cost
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


def test_plain_python_route_equals_the_numpy_reference():
    """The simulator's plain-Python route with a line (``solvers.PlainCircuitRHS``: ``PlainRHS`` in floats,
    chamber A enlarged by ``E C_res``, the modal line as matrix products; driven by solve_ivp for the scipy
    methods) equals the NumPy reference ``rhs_circuit`` (``rhs``, Eqs. 8-18, coupled as the linear model)
    at random states and pump flows to 1e-12 of each component's scale."""
    pv = P.replace(V_A=100e-6)
    ml = modal_line(pv, circuit=Circuit(line_length=3.0, source_volume=0.1e-3))
    z0 = equilibrium_state_circuit(pv, line=ml)
    Al, Bl, Cl, Dl = ml.uniform().matrices()
    f = PlainCircuitRHS(PlainRHS(pv.replace(V_A=pv.V_A + pv.E * float(ml.residual_compliance))), Al, Bl, Cl, Dl)
    rng = np.random.default_rng(3)
    for q in (0.0, 0.5 * pv.rated_flow, pv.rated_flow):
        z = z0 * (1.0 + 0.2 * rng.standard_normal(len(z0)))
        z[[4, 6]] = rng.uniform(-0.5, 0.5, 2)
        f.q0, f.dq, f.t0 = q, 0.0, 0.0
        a = rhs_circuit(z, pv, line=ml, flow=q)
        b = np.asarray(f(0.0, z))
        scale = np.abs(a)
        scale[7:] = np.abs(Al) @ np.abs(z[7:]) + np.abs(Bl) @ [q, abs(z[0])]
        assert np.all(np.abs(a - b) <= 1e-12 * scale)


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
def test_reference_follows_the_critical_mode(compiled, va, length, T):
    """The plain-Python route (``simulate(method="LSODA", circuit=)``: solve_ivp on ``PlainCircuitRHS``, at
    rtol = atol = 1e-9), started at the coupled equilibrium of the NumPy reference plus 1 kPa along the
    critical mode, grows/decays at Re(lambda) (within 1 %) and oscillates at Im(lambda) (within
    0.1 %): the nonlinear coupling is the linear one near the equilibrium."""
    pv = P.replace(V_A=va)
    c = Circuit(line_length=length)
    q = pv.rated_flow
    lam, v = critical_mode(pv, c)
    z0 = equilibrium_state_circuit(pv, line=modal_line(pv, circuit=c, flow=q), flow=q)
    r = simulate(pv, circuit=c, method="LSODA", rtol=1e-9, atol=1e-9, profile=FlowProfile((0.0, T), (q, q)),
                 z0=z0 + 1e3 * np.real(v), dt_out=T / 8000, window=T / 2)
    fit = fit_damped(r.t, r.p_s - z0[0], [complex(0.5 * lam.real, 1.01 * lam.imag)])[0]
    assert fit.real == pytest.approx(lam.real, rel=0.01)
    assert fit.imag == pytest.approx(lam.imag, rel=1e-3)


# -- the compiled simulator --------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["original", "contrast"])
@pytest.mark.parametrize("c", [Circuit(line_length=7.5), Circuit(line_length=2.0, source_volume=0.2e-3),
                               Circuit(line_length=3.0, line_model="lossless")], ids=["7.5m", "2m+Vs", "3m-lossless"])
def test_kernel_rhs_equals_the_reference(compiled, model, c):
    """The compiled kernel's right-hand side with the line (``inlet_line.circuit_rhs``) equals the plain
    reference ``rhs_circuit`` at random states (around the equilibrium, poppets open, all chambers
    pressurised) to 1e-10 of each component's scale."""
    pv = P.replace(V_A=100e-6)
    q = pv.rated_flow
    ml = modal_line(pv, circuit=c, flow=q)
    pack = line_pack(pv, circuit=c, flow=q)
    z0 = equilibrium_state_circuit(pv, line=ml, flow=q, model=model)
    rng = np.random.default_rng(11)
    for _ in range(5):
        z = z0 * (1.0 + 0.3 * rng.uniform(-1, 1, len(z0)))
        z[[4, 6] if model == "original" else [3, 5]] = rng.uniform(-0.5, 0.5, 2)      # poppet velocities [m/s]
        qp = q * rng.uniform(0.5, 1.5)
        ref = rhs_circuit(z, pv, line=ml, flow=qp, model=model)
        ker, _ = circuit_rhs(pv, z=z, flow=qp, model=model, circuit=c, pack=pack)
        # scale of each derivative: its largest term (pressures: E/V times the flows; line: |A x| + |B u|)
        Al, Bl, _, _ = ml.matrices()
        scale = np.abs(ref).copy()
        scale[len(z) - Al.shape[0]:] = np.abs(Al) @ np.abs(z[len(z) - Al.shape[0]:]) + np.abs(Bl) @ [qp, abs(z[0])]
        assert np.all(np.abs(ker - ref) <= 1e-10 * np.maximum(scale, 1e-300))


def _joukowsky(line_model, L=7.5, orifice=4e-3):
    """Steady 90 L/min through a 4 mm orifice at the end of a 7.5 m x 16 mm line, shut at 10 ms."""
    c = Circuit(line_length=L, line_model=line_model)
    q = P.rated_flow
    cw = float(c.wave_speed(P))
    T2 = 2 * L / cw
    tc = 0.01
    r = simulate_line(P, circuit=c, orifice=orifice, close_at=tc, t_end=tc + 1.5 * T2, dt_out=1e-6)
    t, p = r.t, r.p_s
    i = np.searchsorted(t, tc) - 1                           # last sample before the closure
    plateau = np.mean(p[(t > tc) & (t < tc + T2)]) - p[i]
    dv = q / float(c.line_area)
    rise = P.rho * cw * dv                                   # Joukowsky: rho c dv
    # the wave reflected at the pump (an ideal flow source: a closed end for the wave) returns after
    # 2L/c and raises the end pressure by another 2 rho c dv: the time of that jump is where the
    # trace first crosses the middle of it
    lvl = p[i] + plateau + rise
    k = np.nonzero((t > tc + 0.75 * T2) & (p > lvl))[0][0]
    t_jump = np.interp(lvl, [p[k - 1], p[k]], [t[k - 1], t[k]]) - tc
    return plateau, rise, t_jump, T2, r.p_pump[i] - p[i]


def test_joukowsky_lossless(compiled):
    """Lossless line, orifice shut instantaneously: the end pressure rises by rho c dv (Joukowsky;
    Wylie & Streeter 1993, Sec. 1.3) within 1 % (measured -0.10 %) and the wave returns after
    2L/c within 1 % (measured +0.03 %).  The plateau is the mean between the front and 2L/c: the
    truncated modal series (35 modes) rings at the front and, the end being closed by the small
    chamber compliance (1 mL + the residual compliance), at about its highest mode (1.4e4 rad/s,
    +-50 % of rho c dv) over the whole plateau; the pump end does not ring."""
    plateau, rise, t_jump, T2, _ = _joukowsky("lossless")
    assert rise == pytest.approx(6.09e6, rel=1e-3)          # 833 kg/m^3 * 980 m/s * 7.46 m/s
    assert plateau == pytest.approx(rise, rel=0.01)
    assert t_jump == pytest.approx(T2, rel=0.01)


def test_joukowsky_dissipative(compiled):
    """Dissipative line (laminar frequency-dependent friction + the linearised turbulent correction,
    Re = 5.1e4): the plateau lies between rho c dv and rho c dv plus the steady friction drop of the
    line (line packing: the friction that held the flow back now holds the stopped column's
    pressure up; Wylie & Streeter 1993, Sec. 3) -- measured rho c dv + 0.72 of the 0.40 MPa
    friction drop, +4.8 % of rho c dv; asserted within [-1 %, +1 % + drop]; the wave returns after
    2L/c within 1 % (measured +0.11 %)."""
    plateau, rise, t_jump, T2, drop = _joukowsky("dissipative")
    assert drop == pytest.approx(0.4e6, rel=0.02)
    assert 0.99 * rise < plateau < 1.01 * rise + drop
    assert t_jump == pytest.approx(T2, rel=0.01)


def test_line_with_orifice_decays_at_the_exact_dominant_mode(compiled):
    """A 7.5 m line ended by an orifice of resistance 0.2 Z_0 (9.05 mm, 0.61 MPa at 90 L/min: nearly
    open, quarter-wave modes) after a 1 % pump-flow step: the end pressure oscillates and decays at
    the dominant (least damped) root of the EXACT dissipative four-pole model terminated by the
    linearised orifice ``R_o = 2 Delta p / Q`` and the 1 mL chamber, found by Newton's method from
    the lossless estimate ``-(c/L) atanh(R_o/Z_0) + j pi c / (2L)``: frequency within 1 %, decay
    rate within 5 % (measured -0.06 % and +0.04 %, fitting the four lowest modes)."""
    L, q, V = 7.5, P.rated_flow, 1e-6
    c = Circuit(line_length=L)
    cw, Z0 = float(c.wave_speed(P)), float(c.characteristic_impedance(P))
    dp = 0.2 * Z0 * q / 2.0                                          # R_o = 2 dp / q = 0.2 Z0
    co = q / math.sqrt(dp)                                           # Q = co sqrt(dp)
    d = math.sqrt(4.0 * co / (math.pi * P.C_r1 * math.sqrt(2.0 / P.rho)))
    R = 2.0 * dp / q
    guess = -cw / L * math.atanh(R / Z0) + 1j * math.pi * cw / (2 * L)
    s_ref = exact_orifice_mode(P, circuit=c, flow=q, R_o=R, C_end=V / P.E, guess=guess)
    s3 = exact_orifice_mode(P, circuit=c, flow=q, R_o=R, C_end=V / P.E, guess=guess.real + 3j * guess.imag)
    assert s_ref.real > s3.real                                      # the fundamental is the least damped
    ts, T = 0.005, 0.25
    prof = FlowProfile((0.0, ts, ts, T), (q, q, 1.01 * q, 1.01 * q))
    r = simulate_line(P, circuit=c, orifice=d, volume=V, profile=prof, line_flow=q, dt_out=5e-5)
    sel = r.t > ts + 1e-3
    y = r.p_s[sel] - r.p_s[-1]
    fit = fit_damped(r.t[sel] - ts, y, [complex(guess.real, (2 * k - 1) * guess.imag) for k in range(1, 5)])[0]
    assert fit.imag == pytest.approx(s_ref.imag, rel=0.01)
    assert fit.real == pytest.approx(s_ref.real, rel=0.05)


def _valve_line_mode(va, length, T, amplitude, **kw):
    pv = P.replace(V_A=va)
    c = Circuit(line_length=length)
    q = pv.rated_flow
    lam, v = critical_mode(pv, c)
    z0 = equilibrium_state_circuit(pv, line=modal_line(pv, circuit=c, flow=q), flow=q)
    r = simulate(pv, circuit=c, profile=FlowProfile((0.0, T), (q, q)), z0=z0 + amplitude * np.real(v),
                 dt_out=T / 8000, window=min(0.02, T / 2), **kw)
    fit = fit_damped(r.t, r.p_s - z0[0], [complex(0.5 * lam.real, 1.01 * lam.imag)])[0]
    return lam, fit


@pytest.mark.parametrize("va, length, T, amplitude, lam_ref", [
    (20e-6, L_EQ, 0.05, 1e3, 110.94 + 5690.3j),
    (20e-6, 0.3, 0.02, 2e4, -231.26 + 7443.9j)], ids=["unstable-7.46m", "stable-0.3m"])
def test_valve_in_its_line_follows_the_critical_mode(compiled, va, length, T, amplitude, lam_ref):
    """Valve (R2, Table 3, a 20 mL chamber A) + line, 90 L/min: from the coupled equilibrium plus a
    disturbance along the critical mode of ``poles(circuit=)``, the simulated p_s grows (7.46 m line:
    lambda = +110.9 + 5690 j /s, damping ratio -0.0195) or decays (0.3 m: -231 + 7444 j /s, 0.031)
    at Re(lambda) within 5 % and Im(lambda) within 1 % (measured at the default tolerances:
    -0.003 % / -0.0003 % and -0.02 % / -0.01 %).  Cases chosen with |Re(lambda)| > 100 /s, so that
    the rate is measured over 5 growth times in 50 ms (the disturbance, 1 kPa, ends at 0.25 MPa:
    still linear) and over 4.6 decay times in 20 ms (20 kPa: the decayed signal stays above the
    10 Pa absolute tolerance)."""
    lam, fit = _valve_line_mode(va, length, T, amplitude)
    assert lam == pytest.approx(lam_ref, abs=0.5)
    assert fit.real == pytest.approx(lam.real, rel=0.05)
    assert fit.imag == pytest.approx(lam.imag, rel=0.01)


def test_paper_volume_line_critical_mode_grows_slowly(compiled):
    """The case of the circuit analysis: equal-volume 7.46 m line, 100 mL chamber A: the critical line
    mode (5607 rad/s, damping ratio -0.0009, Re = +5.07 /s) grows at its linear rate within 5 %
    over 0.4 s (two growth times; measured -0.5 %) and at its frequency within 1 % (-0.007 %)."""
    lam, fit = _valve_line_mode(100e-6, L_EQ, 0.4, 1e3)
    assert lam.real == pytest.approx(5.065, abs=1e-3)
    assert fit.real == pytest.approx(lam.real, rel=0.05)
    assert fit.imag == pytest.approx(lam.imag, rel=0.01)


def test_pump_ripple_with_the_line_matches_the_frequency_domain(compiled):
    """9-piston pump at 1500 rpm (1.5 % flow ripple) into the Table 3 valve through a 7.5 m x 16 mm
    line: the harmonics of the simulated p_s (``simulate_ripple(circuit=)``, after 0.25 s for the
    start transient of the lightly damped line modes to die out) agree with
    ``pressure_ripple(circuit=)`` (exact line, T = Z_v H_21 / (1 + Z_v Y_o)) within 10 % for the
    three largest harmonics (measured +1.0 %, -0.9 %, +0.9 %).  The sixth (17 krad/s) lies above
    the modal model's highest mode and is not compared."""
    c = Circuit(line_length=7.5)
    pump = PumpRipple(pistons=9, speed=25.0, mean_flow=P.rated_flow)
    lin = pressure_ripple(P, pump=pump, circuit=c, n_harmonics=6)
    sim = simulate_ripple(P, pump=pump, circuit=c, n_harmonics=6, settle=0.25)
    top = np.argsort(np.abs(lin.pressure))[::-1][:3]
    np.testing.assert_array_equal(top, [0, 1, 2])
    np.testing.assert_allclose(np.abs(sim.pressure[top]), np.abs(lin.pressure[top]), rtol=0.10)
    assert np.abs(lin.pressure[0]) == pytest.approx(1.91e3, rel=0.01)
    assert sim.result.line["order"] == 37
