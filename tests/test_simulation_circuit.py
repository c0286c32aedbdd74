"""The inlet line in the compiled simulator: the isolated valve unchanged, the short-line limit, the
linearisation (Jacobian and small-signal response equal to the coupled linear model), batches over
circuits, continuation, the line ended by an orifice (simulate_line), and bad input."""
import hashlib
import math

import numpy as np
import pytest

from reliefvalve_lti import (ValveParameters, FlowProfile, SimulationError, simulate, simulate_step, simulate_ramp,
                             simulate_batch, simulate_line, state_space, poles)
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.line import modal_line
from reliefvalve_lti.nonlinear_model import equilibrium_state
from reliefvalve_lti.simulation import warm_up
from reliefvalve_lti.simulation.inlet_line import circuit_rhs, line_equilibrium, line_pack
from reliefvalve_lti.simulation.solvers import state_scales
from reliefvalve_lti.units import from_lpm

Q = from_lpm(90.0)     # Table 3 rated flow [m^3/s]


@pytest.fixture(scope="module", autouse=True)
def compiled():
    return warm_up()


def _sha(a):
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


# -- circuit=None: the isolated valve, bit for bit ---------------------------------------------------
# sha256 of the state traces (and the step counts) of the kernel on main before the line was added
# (commit 8fbacdf), Table 3, default tolerances, on the development machine (x86-64, numba's default
# flags).  A platform whose floating point differs (another libm, FMA contraction) would need new
# reference values from that commit; the step counts pin the run structure there too.
MAIN_REFERENCE = {
    ("original", 0.0): ("42feaf00b48ab0fe6be793c0d302ba5a51f0d577abd19c670a9da2d841fb42a4", 281),
    ("contrast", 0.0): ("c19f1281a03f209378ac2de374c905069b3fc52648121501405aa9cc5cb2c871", 299),
    ("original", 0.5e-3): ("e1b51b9f208c2e351756c27e96367b31fd6fbd7482e87617d798c508096854f3", 156),
    ("contrast", 0.5e-3): ("fc19eee56a82db2aa6fb052cb0f63aa75cec3e7f36867971a8c5589f7483f9ba", 155),
}
MAIN_BATCH_SHA = "6e17faf6d5940d8885a7c1968b39b37ad90f79a579e2b8961e6395c4bb75a351"


@pytest.mark.parametrize("model,flow0", list(MAIN_REFERENCE))
def test_isolated_valve_bit_identical_to_main(model, flow0):
    """circuit=None runs the isolated valve's arithmetic unchanged: the step 0 (or 0.5e-3 m^3/s)
    -> 90 L/min at 50 ms of both valves gives the very bits of the kernel on main."""
    r = simulate_step(model=model, flow_initial=flow0)
    sha, steps = MAIN_REFERENCE[(model, flow0)]
    assert r.solver["n_steps"] == steps
    assert _sha(r.states) == sha
    assert r.circuit is None and np.array_equal(r.p_pump, r.p_s) and np.array_equal(r.p_inlet, r.p_s)
    assert "p_pump" not in r.to_csv().splitlines()[0]            # the isolated valve's CSV is unchanged
    assert r.final_state.shape == (len(r.states[0]),) and np.array_equal(r.final_state[:3], r.states[-1, :3])


def test_isolated_batch_bit_identical_to_main():
    b = simulate_batch(ValveParameters.batch(d_r2=[0.8e-3, 1.6e-3]), keep="all")
    assert _sha(b.states) == MAIN_BATCH_SHA
    assert b.p_pump is None and b.circuit is None


# -- the short-line limit -------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["original", "contrast"])
def test_short_line_is_the_lumped_valve(model):
    """L = 1 mm: the valve fed through the line (and a 0.1 L source volume) is the isolated valve whose
    chamber A holds V_A + line volume + source volume.  Measured: p_s differs by 7.1e-4 of the final
    p_s (the source volume and the line's inertance ring at ~4.4e4 rad/s after the ideal flow step,
    0.26 MPa at the pump), the main opening by 2e-4 of its largest value."""
    p = ValveParameters()
    c = Circuit(line_length=1e-3, source_volume=1e-4)
    r = simulate_step(p, model=model, circuit=c)
    iso = simulate_step(p.replace(V_A=p.V_A + float(c.line_volume) + c.source_volume), model=model)
    assert r.solver["line_order"] == 1
    assert np.max(np.abs(r.p_s - iso.p_s)) < 2e-3 * iso.metrics["final_p_s"]
    assert np.max(np.abs(r.y - iso.y)) < 1e-3 * np.max(iso.y)
    assert r.metrics["final_p_s"] == pytest.approx(iso.metrics["final_p_s"], rel=1e-5)


# -- the linearisation is the coupled linear model ------------------------------------------------------
CIRCUITS = [Circuit(line_length=7.5), Circuit(line_length=2.0, source_volume=0.2e-3),
            Circuit(line_length=3.0, line_model="lossless")]


def _equilibrium(p, model, c, q=Q):
    zv = equilibrium_state(p, flow=q, model=model)
    pack = line_pack(p, circuit=c, flow=q)
    return np.concatenate([zv, line_equilibrium(pack, q, zv[0])[0]]), pack


@pytest.mark.parametrize("model", ["original", "contrast"])
@pytest.mark.parametrize("c", CIRCUITS, ids=["7.5m", "2m+Vs", "3m-lossless"])
def test_jacobian_is_the_linear_model(model, c):
    """The kernel's analytic Jacobian at the coupled equilibrium equals the A matrix of
    state_space(p, flow=, circuit=) (valve.Q = line.Q_2, line.p_2 = valve.p_s, C_res in chamber A) to
    rounding; central differences of the kernel's rhs have the same eigenvalues to 1e-6 relative
    (measured 1.4e-9)."""
    p = ValveParameters()
    z, pack = _equilibrium(p, model, c)
    f, J = circuit_rhs(p, z=z, flow=Q, model=model, circuit=c)
    sc = np.concatenate([state_scales(model), pack.scale[0]])
    assert np.max(np.abs(f) / sc) < 1e-9                              # an equilibrium of the simulator
    A = state_space(p, flow=Q, model=model, circuit=c).A
    assert A.shape == J.shape
    assert np.max(np.abs(J - A) / np.abs(A).max(axis=1, keepdims=True)) < 1e-13
    Jn = np.zeros_like(J)
    for j in range(len(z)):
        h = 1e-6 * max(abs(z[j]), 1e-3 * sc[j])
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        Jn[:, j] = (circuit_rhs(p, z=zp, flow=Q, model=model, circuit=c, pack=pack)[0]
                    - circuit_rhs(p, z=zm, flow=Q, model=model, circuit=c, pack=pack)[0]) / (2 * h)
    ea = np.sort_complex(np.linalg.eigvals(A))
    en = np.sort_complex(np.linalg.eigvals(Jn))
    assert np.max(np.abs(en - ea) / np.abs(ea)) < 1e-6
    pl = poles(p, flow=Q, model=model, circuit=c)
    assert np.max(np.real(pl[np.isfinite(pl)])) == pytest.approx(np.max(ea.real), rel=1e-9)


@pytest.mark.parametrize("c", CIRCUITS[:2], ids=["7.5m", "2m+Vs"])
def test_small_perturbation_follows_the_linear_response(c):
    """From the coupled equilibrium plus a 1e-4 perturbation of p_s and of the first line mode, the
    nonlinear simulation over 20 ms equals control.initial_response of the coupled linear model:
    p_s within 5e-5 and p_1 within 1e-4 of the linear deviation's largest value (measured at rtol =
    atol = 1e-10: 2.6e-6 and 3.1e-5 at 7.5 m; p_s: the nonlinearity of a 1e-4 perturbation, 2.0e-6 at
    1e-11; p_1: the integration error of the line's modes, whose tolerance is set by their effect on
    the port pressures, 3.2e-4 at 1e-9 and 3.0e-6 at 1e-11)."""
    import control
    p = ValveParameters()
    z_eq, pack = _equilibrium(p, "original", c)
    steady = simulate(p, circuit=c, profile=FlowProfile((0.0, 0.01), (Q, Q)), window=0.004)
    assert np.max(np.abs(steady.p_s - z_eq[0])) < 1e-6 * z_eq[0]       # the default start is the equilibrium
    dz = np.zeros_like(z_eq)
    dz[0] = 1e-4 * z_eq[0]
    dz[7] = 1e-4 * z_eq[0] / 200.0
    r = simulate(p, circuit=c, profile=FlowProfile((0.0, 0.02), (Q, Q)), z0=z_eq + dz, rtol=1e-10, atol=1e-10,
                 window=0.005)
    sys = state_space(p, flow=Q, circuit=c)
    lin = control.initial_response(sys, T=r.t, X0=dz)
    lp = np.asarray(lin.outputs[sys.output_labels.index("p_s")])
    lp1 = np.asarray(lin.outputs[sys.output_labels.index("p_1")])
    assert np.max(np.abs(r.p_s - z_eq[0] - lp)) < 5e-5 * np.max(np.abs(lp))
    assert np.max(np.abs(r.p_pump - steady.p_pump[0] - lp1)) < 1e-4 * np.max(np.abs(lp1))


@pytest.mark.slow
def test_compiled_line_equals_plain_python_radau():
    """Independent route: scipy Radau on the plain-Python right-hand side with the line appended
    (PlainCircuitRHS) against the compiled kernel's Schur-complement RODAS4, 2 m line, rtol = atol
    = 1e-9: p_s within 1e-8 of the final p_s (measured 3.6e-10 over the whole 0.15 s step), p_pump
    within 1e-6."""
    c = Circuit(line_length=2.0)
    kw = dict(circuit=c, t_step=0.002, t_end=0.045, rtol=1e-9, atol=1e-9, window=0.01)
    a = simulate_step(**kw)
    b = simulate_step(method="Radau", **kw)
    fp = a.metrics["final_p_s"]
    assert np.max(np.abs(a.p_s - b.p_s)) < 1e-8 * fp
    assert np.max(np.abs(a.p_pump - b.p_pump)) < 1e-6 * fp
    assert np.max(np.abs(a.y - b.y)) < 1e-7 * np.max(a.y)


def test_default_tolerances_with_a_line():
    """Default tolerances against rtol = atol = 1e-9 (7.5 m line, the step 0 -> 90 L/min): p_s within
    1e-5 of the final p_s (measured 3.7e-7 for 2 m), p_pump within 1e-3 (measured 3.4e-5)."""
    c = Circuit(line_length=7.5)
    a = simulate_step(circuit=c, rtol=1e-9, atol=1e-9)
    d = simulate_step(circuit=c)
    fp = a.metrics["final_p_s"]
    assert np.max(np.abs(d.p_s - a.p_s)) < 1e-5 * fp
    assert np.max(np.abs(d.p_pump - a.p_pump)) < 1e-3 * fp


# -- batches over circuits --------------------------------------------------------------------------------
def test_batch_over_line_lengths_equals_single_runs():
    """A batch over two line lengths (orders 10 and 37, padded to 37 modes) gives the single runs exactly."""
    c = Circuit(line_length=np.array([2.0, 7.5]))
    b = simulate_batch(circuit=c, keep="all")
    bm = simulate_batch(circuit=c)
    assert list(b.line_orders) == [10, 37]
    for i, L in enumerate([2.0, 7.5]):
        r = simulate_step(circuit=Circuit(line_length=L))
        assert np.array_equal(b.states[i], r.states)
        assert np.array_equal(b.p_pump[i], r.p_pump)
        assert bm.metrics["final_p_s"][i] == r.metrics["final_p_s"]
        assert b[i].circuit.line_length == L and np.array_equal(b[i].p_pump, r.p_pump)
    assert b.to_csv().splitlines()[0].startswith("index,ok,line_length,")
    bp = simulate_batch(circuit=c, keep="p_s")
    assert np.array_equal(bp.p_s, b.p_s) and np.array_equal(bp.p_pump, b.p_pump)


def test_batch_broadcasts_circuits_against_parameters():
    """Two valves x one circuit, and one valve x two lengths; mismatched batches raise one line."""
    b = simulate_batch(ValveParameters.batch(d_r2=[0.8e-3, 1.6e-3]), circuit=Circuit(line_length=2.0))
    r = simulate_step(ValveParameters().replace(d_r2=1.6e-3), circuit=Circuit(line_length=2.0))
    assert b.metrics["final_p_s"][1] == r.metrics["final_p_s"]
    with pytest.raises(SimulationError, match="does not broadcast") as e:
        simulate_batch(ValveParameters.batch(d_r2=[0.8e-3, 1.0e-3, 1.6e-3]),
                       circuit=Circuit(line_length=np.array([1.0, 2.0])))
    assert "\n" not in str(e.value)


# -- continuation, results ---------------------------------------------------------------------------------
def test_continuation_from_final_state():
    """A run continued from final_state / final_seated follows the uninterrupted run (to 1e-6 of p_s:
    the continuation restarts the step size, so it is not bit-identical)."""
    c = Circuit(line_length=2.0)
    whole = simulate_step(circuit=c, t_end=0.1)
    first = simulate_step(circuit=c, t_end=0.07)
    rest = simulate(circuit=c, profile=FlowProfile((0.07, 0.1), (Q, Q)), z0=first.final_state,
                    seated=first.final_seated, window=0.01)
    assert len(first.final_state) == 7 + 2 * first.line["order"]
    i = np.searchsorted(whole.t, 0.1 - 1e-9)
    assert rest.p_s[-1] == pytest.approx(whole.p_s[i], rel=1e-6)


def test_circuit_result_traces():
    c = Circuit(line_length=2.0)
    r = simulate_ramp(circuit=c, t_ramp=0.1)
    header = r.to_csv().splitlines()[0]
    assert header.startswith("t [s],flow [m^3/s],p_s [Pa],p_pump [Pa],p_b [Pa]")
    d = r.to_dict()
    assert d["circuit"]["line_length"] == 2.0 and d["line"]["order"] == 10 and "p_pump" in d["traces"]
    # at the coupled equilibrium the pump pressure exceeds the inlet's by the line's static drop
    # H_11(0) q = L (R_Poiseuille + dR) q (line.py, the circuit port; dR the linearised turbulent part)
    ml = modal_line(circuit=c, flow=Q)
    H11_0 = float(ml.data.L * (ml.data.rho / ml.data.A * 8 * ml.data.nu / (ml.data.d / 2) ** 2 + ml.data.dR))
    s = simulate(circuit=c, profile=FlowProfile((0.0, 0.03), (Q, Q)), window=0.01)
    assert s.p_pump[0] - s.p_s[0] == pytest.approx(H11_0 * Q, rel=1e-9)
    assert s.p_pump[-1] - s.p_s[-1] == pytest.approx(H11_0 * Q, rel=1e-6)


# -- the line ended by an orifice ------------------------------------------------------------------------
def test_simulate_line_steady_state_and_closure():
    """The orifice's steady pressure (Q / (C_r1 A_o sqrt(2/rho)))^2; after an instantaneous closure
    the mean pressure at the line's end over the first half period rises by Joukowsky's Z_0 Q
    (rho c v) within 3 % (lossless line; the truncated modes ring about it)."""
    p = ValveParameters()
    c = Circuit(line_length=10.0, line_model="lossless")
    co = p.C_r1 * math.pi * 4e-3 ** 2 / 4 * math.sqrt(2 / p.rho)
    r = simulate_line(p, circuit=c, orifice="4 mm", close_at=0.02, t_end=0.04)
    p0 = (Q / co) ** 2
    assert r.p_inlet[0] == pytest.approx(p0, rel=1e-9)
    assert r.p_inlet[np.searchsorted(r.t, 0.0199)] == pytest.approx(p0, rel=1e-6)
    T = 2 * 10.0 / float(c.wave_speed(p))
    sel = (r.t > 0.02 + 0.1 * T) & (r.t < 0.02 + 0.9 * T)
    rise = np.mean(r.p_inlet[sel]) - p0
    assert rise == pytest.approx(float(c.characteristic_impedance(p)) * Q, rel=0.03)
    assert r.line["closed"] and r.model == "orifice" and r.to_csv().splitlines()[0].endswith("p_pump [Pa]")
    import matplotlib.pyplot as plt
    drawn = r.plot()
    assert sorted(drawn) == ["flow", "p_pump", "p_s"]
    plt.close("all")


# -- bad input -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw,match", [
    (dict(method="fixed-rk"), "does not simulate an inlet line"),
    (dict(z0=np.zeros(7)), "z0: expected 27"),
])
def test_bad_circuit_input(kw, match):
    with pytest.raises(SimulationError, match=match) as e:
        simulate_step(circuit=Circuit(line_length=2.0), **kw)
    assert "\n" not in str(e.value)


def test_batch_with_a_circuit_runs_rodas4_only():
    with pytest.raises(SimulationError, match="circuit: expected a Circuit"):
        simulate_batch(circuit=2.0)


def test_bad_circuit_objects():
    with pytest.raises(SimulationError, match="circuit: expected a Circuit"):
        simulate_step(circuit={"line_length": 2.0})
    with pytest.raises(SimulationError, match="use simulate_batch"):
        simulate_step(circuit=Circuit(line_length=np.array([1.0, 2.0])))
    with pytest.raises(SimulationError, match="orifice"):
        simulate_line(circuit=Circuit(line_length=2.0), orifice=-1.0)
    with pytest.raises(SimulationError, match="circuit: expected a Circuit"):
        simulate_line(circuit=None, orifice=4e-3)
