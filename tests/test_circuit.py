"""The valve in its circuit: limits, the two stability routes, the pump ripple."""

import numpy as np
import pytest

import reliefvalve_lti as rv
from reliefvalve_lti import ValveParameters
from reliefvalve_lti.circuit import Circuit, circuit_from_mapping, load_circuit
from reliefvalve_lti.circuit_stability import circuit_stability, nyquist_verdict, damping_ratio
from reliefvalve_lti.errors import ParameterError
from reliefvalve_lti.linear_model import poles, state_space, state_matrices
from reliefvalve_lti.ripple import PumpRipple, pressure_ripple, simulate_ripple

P = ValveParameters()

# Regression values: poles of the isolated valve before the circuit was added (Table 3, 90 L/min),
# computed by the toolkit at commit 56a3159 [rad/s].
TABLE3_POLES = {
    "original": [-349.8712037110254 - 325.1451252544936j, -349.8712037110254 + 325.1451252544936j,
                 -604.2233083463541 - 5583.476771741649j, -604.2233083463541 + 5583.476771741649j,
                 -2137.8981085414393 - 17253.511491164223j, -2137.8981085414393 + 17253.511491164223j,
                 -1287418.9589951094 + 0j],
    "contrast": [-368.96584421085424 - 324.4271426185049j, -368.96584421085424 + 324.4271426185049j,
                 -585.6870754912024 - 5467.554834510573j, -585.6870754912024 + 5467.554834510573j,
                 -2123.9008266979936 - 17228.983660240337j, -2123.9008266979936 + 17228.983660240337j],
}
BATCH_POLES = [  # d_r2 = (0.5, 1.2) mm, V_A = (20 mL, 1.5 L), flow 1.2e-3 m^3/s, same commit
    [-2671.671412514889 - 2808.7145717252747j, -2671.671412514889 + 2808.7145717252747j,
     366.4501846241905 - 5470.299963158564j, 366.4501846241905 + 5470.299963158564j,
     -1553.6920531220835 - 18299.263838439885j, -1553.6920531220835 + 18299.263838439885j, -209623.93821661273 + 0j],
    [-363.976565419164 - 326.0820513424482j, -363.976565419164 + 326.0820513424482j,
     -592.5805199917737 - 5480.348732651052j, -592.5805199917737 + 5480.348732651052j,
     -2206.6789399426634 - 17219.4390115988j, -2206.6789399426634 + 17219.4390115988j, -6459745.255127952 + 0j]]


@pytest.mark.parametrize("model", ["original", "contrast"])
def test_circuit_none_reproduces_the_isolated_valve(model):
    """``circuit=None`` gives exactly the numbers of the isolated valve (regression values)."""
    np.testing.assert_allclose(poles(P, model=model), TABLE3_POLES[model], rtol=1e-13)
    sys = state_space(P, model=model)
    assert sys.nstates == len(TABLE3_POLES[model]) and sys.input_labels == ["Q"]
    b = ValveParameters.batch(d_r2=np.array([0.5e-3, 1.2e-3]), V_A=np.array([20e-6, 1.5e-3]))
    np.testing.assert_allclose(poles(b, flow=1.2e-3), BATCH_POLES, rtol=1e-13)


def test_signatures_are_keyword_only():
    with pytest.raises(TypeError):
        state_space(P, 1e-3)
    with pytest.raises(TypeError):
        poles(P, 1e-3, "original")
    with pytest.raises(TypeError):
        state_matrices(P, 1e-3)


@pytest.mark.parametrize("model", ["original", "contrast"])
@pytest.mark.parametrize("line_model", ["dissipative", "lossless"])
def test_short_line_limit_gives_the_lumped_valve(model, line_model):
    """L -> 0: the valve poles are those of the isolated valve with V_A + line volume + source
    volume (1e-6 relative); the line's own mode goes to infinite frequency."""
    va, vs = 5e-6, 0.5e-3
    c = Circuit(line_length=1e-9, source_volume=vs, line_model=line_model)
    pl = poles(P.replace(V_A=va), model=model, circuit=c)
    ref = poles(P.replace(V_A=va + vs + float(c.line_volume)), model=model)
    n = len(ref)
    np.testing.assert_allclose(pl[:n], ref, rtol=1e-6)
    assert np.all(np.abs(pl[n:]) > 1e8)


def test_interconnect_and_batched_poles_agree():
    """``state_space(circuit=)`` (control.interconnect of valve and line, named states) and the
    batched ``poles(circuit=)`` give the same poles; a batch equals its members."""
    pv = P.replace(V_A=50e-6)
    c = Circuit(line_length=3.0, source_volume=0.1e-3)
    sys = state_space(pv, circuit=c)
    assert sys.state_labels[:2] == ["valve_p_s", "valve_p_b"] and sys.state_labels[7] == "line_mode1_re"
    assert sys.output_labels[-2:] == ["p_1", "Q_2"] and sys.input_labels == ["q_p"]
    np.testing.assert_allclose(np.sort_complex(sys.poles()), np.sort_complex(poles(pv, circuit=c)), rtol=1e-9)
    lengths = np.array([0.7, 3.0, 6.0])
    b = ValveParameters.batch(pv, d_r2=np.array([0.6e-3, 1.4e-3])[:, None])
    pb = poles(b, circuit=Circuit(line_length=lengths, source_volume=0.1e-3))
    assert pb.shape[:2] == (2, 3)
    for i in range(2):
        for j in range(3):
            one = poles(b[i, 0], circuit=Circuit(line_length=lengths[j], source_volume=0.1e-3))
            np.testing.assert_allclose(pb[i, j, :len(one)], one, rtol=1e-9)
            assert np.all(np.isnan(pb[i, j, len(one):]))
    # DC: the coupled model passes the pump flow to the valve (Q_2 / q_p = 1 at s = 0)
    assert float(np.real(sys(0j)[sys.output_labels.index("Q_2"), 0])) == pytest.approx(1.0, rel=1e-9)


def _routes_map(model, lengths, d_r2, va):
    b = ValveParameters.batch(P.replace(V_A=va), d_r2=d_r2[:, None])
    pl = poles(b, model=model, circuit=Circuit(line_length=lengths))
    zeta = np.nanmin(np.where(np.isnan(pl), np.inf, damping_ratio(pl)), axis=-1)
    eig = np.nanmax(pl.real, axis=-1) < 0
    nyq = np.array([[nyquist_verdict(P.replace(V_A=va, d_r2=d), circuit=Circuit(line_length=L), model=model).stable
                     for L in lengths] for d in d_r2])
    return zeta, eig, nyq


def _crossing(stable, lo, hi, n=8):
    """Log-bisection of a change of verdict between lengths lo and hi [m]."""
    s_lo = stable(lo)
    for _ in range(n):
        mid = np.sqrt(lo * hi)
        if stable(mid) == s_lo:
            lo = mid
        else:
            hi = mid
    return np.sqrt(lo * hi)


@pytest.mark.slow
def test_eigenvalue_and_nyquist_routes_agree_on_a_map(capsys):
    """20 x 20 map line length x d_r2 (original valve, 100 mL inlet chamber): the two routes agree
    wherever the least damping is farther than 0.005 from zero, and the stability boundaries they
    find differ by less than 2 % in line length."""
    va = 100e-6
    lengths = np.geomspace(0.3, 10.0, 20)
    d_r2 = np.linspace(0.4e-3, 2.0e-3, 20)
    zeta, eig, nyq = _routes_map("original", lengths, d_r2, va)
    clear = np.abs(zeta) > 0.005
    # a stable coupled valve always keeps lightly damped line modes (zeta ~ 0.001-0.003), so the
    # clear points are the unstable ones; the routes are also compared on every point
    assert clear.sum() >= 100 and np.any(eig) and np.any(~eig & clear)
    assert np.array_equal(eig[clear], nyq[clear])
    agree_all = int(np.sum(eig == nyq))
    assert agree_all >= 396
    # boundaries: for three orifices, every change of the verdict along the length axis
    diffs = []
    for i in (0, 9, 19):
        d = d_r2[i]
        pv = P.replace(V_A=va, d_r2=d)
        e_fun = lambda L: bool(np.nanmax(poles(pv, circuit=Circuit(line_length=L)).real) < 0)
        n_fun = lambda L: nyquist_verdict(pv, circuit=Circuit(line_length=L)).stable
        for j in np.nonzero(eig[i, 1:] != eig[i, :-1])[0]:
            if nyq[i, j] != eig[i, j] or nyq[i, j + 1] != eig[i, j + 1]:
                continue
            Le = _crossing(e_fun, lengths[j], lengths[j + 1])
            Ln = _crossing(n_fun, lengths[j], lengths[j + 1])
            diffs.append(abs(Le - Ln) / Ln)
    with capsys.disabled():
        print(f"\nroutes: {clear.sum()} clear points of 400 agree; all points: {agree_all} of 400 agree; "
              f"{int(eig.sum())} stable; {len(diffs)} boundary crossings, "
              f"largest relative difference in line length {max(diffs):.2e}")
    assert len(diffs) >= 3 and max(diffs) < 0.02


def test_nyquist_route_counts_open_loop_rhp_poles():
    """With a 20 mL chamber the isolated valve is unstable (pilot mode, P = 2): the Nyquist route
    counts P from the valve's eigenvalues, and N + P matches the coupled eigenvalues' RHP count."""
    pv = P.replace(V_A=20e-6)
    assert np.sum(poles(pv).real > 0) == 2
    c = Circuit(line_length=1.0)
    v = nyquist_verdict(pv, circuit=c)
    assert v.valve_rhp == 2 and v.line_rhp == 0
    assert v.closed_loop_rhp == np.sum(poles(pv, circuit=c).real > 0)


def test_circuit_stability_result():
    pv = P.replace(V_A=20e-6)
    r = circuit_stability(pv, circuit=Circuit.equal_volume(1.5e-3 - 20e-6))
    assert r.agree is True
    assert r.least_damping == pytest.approx(np.min(damping_ratio(r.poles)))
    assert r.critical_kind in ("line mode", "valve mode") and 0 <= r.line_share <= 1
    assert abs(sum(v for _, v in r.dominant_states) - 1) < 1  # shares of the top states
    d = r.to_dict()
    assert d["stable_eigen"] == r.stable_eigen and d["line_order"] == r.line_order
    import matplotlib
    matplotlib.use("Agg")
    ax = r.plot()
    assert len(ax.lines) >= 3
    from reliefvalve_lti.plotting._util import close
    close(ax.figure)
    with pytest.raises(ParameterError, match="dissipative"):
        nyquist_verdict(P, circuit=Circuit(line_length=1.0, line_model="lossless"))


@pytest.mark.slow
@pytest.mark.parametrize("model", ["original", "contrast"])
def test_ripple_spectrum_matches_the_simulation(model):
    """Kinematic ripple of a 9-piston pump at 1500 rpm into the isolated valve (lumped V_A, Table 3):
    the linear pressure harmonics agree with the nonlinear simulation within 10 % for the three
    largest harmonics (the ripple is 1.5 % of the mean flow: the valve is linear there)."""
    pump = PumpRipple(pistons=9, speed=25.0, mean_flow=rv.RATED_FLOW)
    assert pump.peak_to_peak() / pump.mean_flow == pytest.approx(0.0153, abs=2e-4)
    lin = pressure_ripple(P, pump=pump, model=model, n_harmonics=6)
    sim = simulate_ripple(P, pump=pump, model=model, n_harmonics=6)
    top = np.argsort(np.abs(lin.pressure))[::-1][:3]
    np.testing.assert_allclose(np.abs(sim.pressure[top]), np.abs(lin.pressure[top]), rtol=0.10)
    np.testing.assert_allclose(lin.omega, 2 * np.pi * 450.0 * np.arange(1, 7))
    assert sim.peak_to_peak == pytest.approx(lin.peak_to_peak, rel=0.10)


def test_pump_ripple_harmonics():
    """Kinematic ripple: odd z -> fundamental 2 z n; even z -> z n; the mean is V_d n."""
    odd = PumpRipple(pistons=9, speed=25.0, displacement=60e-6)
    even = PumpRipple(pistons=8, speed=25.0, displacement=60e-6)
    assert odd.fundamental_hz == pytest.approx(450.0) and even.fundamental_hz == pytest.approx(200.0)
    t = np.linspace(0, 1 / 25.0, 20001)
    assert np.mean(odd.flow(t[:-1])) == pytest.approx(60e-6 * 25.0, rel=1e-6)
    # for odd z the ripple is smaller (textbook: delta = (pi / 2z) tan(pi / 4z) for odd z)
    z = 9
    assert odd.peak_to_peak() / odd.mean_flow == pytest.approx(np.pi / (2 * z) * np.tan(np.pi / (4 * z)), rel=1e-3)
    with pytest.raises(ParameterError, match="pistons"):
        PumpRipple(pistons=0)


def test_circuit_units_and_toml(tmp_path):
    c = Circuit(line_length="750 cm", line_diameter="16 mm", source_volume="0.1 L")
    assert c.line_length == pytest.approx(7.5) and c.source_volume == pytest.approx(1e-4)
    f = tmp_path / "valve.toml"
    f.write_text('d_r2 = "1.0 mm"\n[circuit]\nline_length = "5 m"\nline_diameter = "12 mm"\n'
                 'line_model = "lossless"\n')
    c2 = load_circuit(f)
    assert (c2.line_length, c2.line_diameter, c2.line_model) == (5.0, pytest.approx(0.012), "lossless")
    assert ValveParameters.from_toml(f).d_r2 == pytest.approx(1e-3)      # the table does not disturb the valve
    with pytest.raises(ParameterError, match="line_lenght"):
        circuit_from_mapping({"line_lenght": 1.0})
    with pytest.raises(ParameterError, match="line_diameter"):
        Circuit(line_length=1.0, line_diameter="3 kg")


def test_cli_circuit_prints_both_verdicts(tmp_path, capsys):
    """``reliefvalve circuit``: both verdicts per valve; the [circuit] table of --params is read;
    bad input exits 2 with one line on stderr."""
    from reliefvalve_lti.cli import main
    f = tmp_path / "v.toml"
    f.write_text('V_A = "20 mL"\n[circuit]\nline_length = "1 m"\n')
    assert main(["circuit", "--params", str(f), "--json"]) == 0
    import json
    out = json.loads(capsys.readouterr().out)
    r = circuit_stability(P.replace(V_A=20e-6), circuit=Circuit(line_length=1.0))
    assert out["original"]["stable_eigen"] is r.stable_eigen is False
    assert out["original"]["stable_nyquist"] is False
    assert out["original"]["least_damping"] == pytest.approx(r.least_damping)
    assert main(["circuit", "--line-length", "-1 m"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "line_length" in err


def test_modal_coupled_poles_match_the_exact_line():
    """The least damped poles of the coupled modal model (81 states for 7.46 m) are zeros of the exact
    1 + Z_v Y_o continued to complex s, to 1e-3 relative (Newton from each modal pole converges
    next to it); their damping ratios agree to 1e-4. Explicit balancing does not move the eigenvalues."""
    import scipy.linalg
    from reliefvalve_lti.circuit_stability import exact_root
    pv = P.replace(V_A=100e-6)
    c = Circuit.equal_volume(1.5e-3)
    A = state_space(pv, circuit=c).A
    ev = np.linalg.eigvals(A)
    evb = np.linalg.eigvals(scipy.linalg.matrix_balance(A)[0])
    assert max(np.min(np.abs(evb - e)) / abs(e) for e in ev) < 1e-10
    up = ev[ev.imag > 0]
    for s0 in up[np.argsort(damping_ratio(up))[:3]]:
        s = exact_root(pv, circuit=c, guess=s0)
        assert abs(s - s0) / abs(s) < 1e-3
        assert abs(damping_ratio(s) - damping_ratio(s0)) < 1e-4
