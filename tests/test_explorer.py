"""The explorer's callback logic, without a browser: slider values -> the data of each view, equal to
what the library computes for the same valve; the latest-only runner; the app's wiring in-process;
the CLI's argument and dependency errors."""
import importlib.util
import threading
import time

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti import explorer as ex_mod
from reliefvalve_lti.errors import ReliefValveError
from reliefvalve_lti.explorer import (Explorer, LatestOnly, SLIDERS, apply_values, initial_values, linear_views,
                                      step_view, verdict)
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.circuit_stability import circuit_stability
from reliefvalve_lti.linear_model import poles, state_space
from reliefvalve_lti.loops import bode_data, loop_transfer_functions
from reliefvalve_lti.margins import coupled_response, min_damping
from reliefvalve_lti.normalisation import classify
from reliefvalve_lti.simulation import simulate_step
from reliefvalve_lti.units import from_lpm, from_mm, to_mpa

W = np.logspace(0, 6, 60)
HAS_MODES = importlib.util.find_spec("reliefvalve_lti.modes") is not None
"""Where the modes module is in the package, each mode is named after the part of the valve that dominates it."""


def test_initial_values_are_table_3():
    """Table 3: d_r2 = 0.8 mm, V_A = 1500 mL; the operating flow 90 L/min (Table 4)."""
    assert initial_values() == {"d_r2": 0.8, "flow": 90.0, "V_A": 1500.0, "line_length": 0.0, "line_diameter": 16.0, "model": "original"}
    assert initial_values(ValveParameters(d_r2=1.2e-3), flow=from_lpm(60), model="contrast") == {
        "d_r2": 1.2, "flow": 60.0, "V_A": 1500.0, "line_length": 0.0, "line_diameter": 16.0, "model": "contrast"}
    # no line (length 0) by default; a circuit puts its length [m] and bore [mm] on the sliders
    assert initial_values(circuit=Circuit(line_length=7.46, line_diameter=20e-3)) == {
        "d_r2": 0.8, "flow": 90.0, "V_A": 1500.0, "line_length": 7.46, "line_diameter": 20.0, "model": "original"}


def test_apply_values_converts_display_units_to_si():
    p, q, m, c = apply_values(values={"d_r2": 1.2, "flow": 60.0, "V_A": 750.0, "model": "contrast"})
    assert p.d_r2 == from_mm(1.2) and q == from_lpm(60.0) and m == "contrast" and c is None
    assert p.V_A == pytest.approx(750e-6, rel=1e-15)
    assert p.replace(d_r2=0.8e-3, V_A=1.5e-3) == ValveParameters()   # nothing else changed
    p0, q0, m0, c0 = apply_values(values={})
    assert (p0, q0, m0, c0) == (ValveParameters(), from_lpm(90), "original", None)
    _, _, _, c = apply_values(values={"line_length": 7.5, "line_diameter": 20.0})
    assert (c.line_length, c.line_diameter) == (7.5, from_mm(20.0))
    assert c == Circuit(line_length=7.5, line_diameter=20e-3)            # the Circuit defaults otherwise
    assert apply_values(values={"line_length": 0.0, "line_diameter": 20.0})[3] is None   # 0: no line
    with pytest.raises(ReliefValveError, match="line_length.*negative"):
        apply_values(values={"line_length": -1.0})


def test_apply_values_rejects_unknown_sliders_and_models():
    with pytest.raises(ReliefValveError, match="unknown slider 'd_r3'"):
        apply_values(values={"d_r3": 1.0})
    with pytest.raises(ReliefValveError, match="model"):
        apply_values(values={"model": "other"})


def test_every_slider_starts_inside_its_range():
    v = initial_values()
    for s in SLIDERS:
        assert s.start <= v[s.name] <= s.end
        assert s.from_display(s.to_display(1.0)) == pytest.approx(1.0, rel=1e-15)


@pytest.mark.parametrize("d_r2_mm, flow_lpm, model", [(0.8, 90, "original"), (0.3, 40, "original"),
                                                      (1.6, 120, "contrast"), (0.2, 90, "original")])
def test_linear_views_equal_the_library(d_r2_mm, flow_lpm, model):
    ex = Explorer()
    v = ex.linear({"d_r2": d_r2_mm, "flow": flow_lpm, "model": model})
    p, q = ValveParameters().replace(d_r2=from_mm(d_r2_mm)), from_lpm(flow_lpm)
    np.testing.assert_array_equal(v.poles, poles(p, flow=q, model=model))
    tfs = loop_transfer_functions(p, flow=q)
    ref = bode_data({"main loop": tfs[f"main-{model}"], "pilot loop": tfs[f"pilot-{model}"]}, omega=v.bode.omega)
    for label in ("main loop", "pilot loop"):
        np.testing.assert_allclose(v.bode.response[label], ref.response[label], rtol=1e-12)
    # p_s/Q: the state-space model evaluated on the grid, against the modal route of coupled_response
    h = coupled_response(p, flow=q, model=model, omega=np.concatenate([[0.0], v.bode.omega]))
    np.testing.assert_allclose(v.bode.response["p_s/Q (re DC)"], h[1:] / abs(h[0]), rtol=1e-9)
    assert v.coupled_dc_gain == pytest.approx(abs(h[0]), rel=1e-9)
    assert v.verdict.least_damping == pytest.approx(min_damping(p, flow=q, model=model), rel=1e-12)
    assert v.verdict.stable == bool(np.all(v.poles.real < 0))
    tab = v.pole_table()
    np.testing.assert_array_equal(tab["re"], v.poles.real)
    np.testing.assert_array_equal(tab["im"], v.poles.imag)
    zeta = -v.poles.real / np.abs(v.poles)
    np.testing.assert_allclose(tab["zeta"], zeta, rtol=1e-12)   # each pole carries its own mode's damping


@pytest.mark.parametrize("d_r2_mm", [0.1, 0.2, 0.3, 0.45, 0.5, 0.55, 0.6, 0.8, 1.6])
def test_condition_equals_classify(d_r2_mm):
    """Condition I / II / neither as normalisation.classify decides it (Eqs. 42-44, 46-47)."""
    p = ValveParameters().replace(d_r2=from_mm(d_r2_mm))
    assert verdict(p).condition == classify(p).condition


def test_verdict_at_table_3():
    """Table 3 at 90 L/min: coupled least damping 0.1076 (figures/REPORT.md), on the pair near
    5.6e3 rad/s; Condition I (omega_c/omega_1 = 2.86 > the exact-root threshold)."""
    v = linear_views().verdict
    assert v.stable and v.condition == "I"
    assert v.least_damping == pytest.approx(0.1076, abs=5e-5)
    assert v.mode.kind == "pair" and v.mode.omega_n == pytest.approx(5616, abs=1)
    part = "pilot poppet mode, " if HAS_MODES else ""
    assert v.text == (f"STABLE (original valve, 90 L/min): least damping ratio 0.1076 at the {part}pair at 5616 "
                      "rad/s (893.8 Hz); Condition I (omega_c/omega_1 = 2.86)")


def test_verdict_unstable_below_0_24_mm():
    """figures/REPORT.md: the coupled original valve is unstable below d_r2 = 0.240 mm (a mode near
    9e3 rad/s crosses into the right half-plane); Condition II there."""
    v = verdict(ValveParameters(d_r2=0.2e-3))
    assert not v.stable and v.least_damping < 0 and v.condition == "II"
    assert v.text.startswith("UNSTABLE") and "Condition II" in v.text
    assert v.mode.omega_n == pytest.approx(9.0e3, rel=0.1)     # 9007 rad/s at the crossing, 0.24 mm
    assert verdict(ValveParameters(d_r2=0.3e-3)).stable


@pytest.mark.skipif(not HAS_MODES, reason="the modes module (participation factors) is not in this package")
@pytest.mark.parametrize("d_r2_mm, model", [(0.8, "original"), (0.2, "original"), (0.8, "contrast")])
def test_modes_are_named_as_the_modes_module_names_them(d_r2_mm, model):
    from reliefvalve_lti.modes import modes
    p = ValveParameters(d_r2=from_mm(d_r2_mm))
    named = modes(p, flow=from_lpm(90), model=model)
    v = linear_views(p, model=model)
    assert len(v.modes) == 4 - (model == "contrast")        # 3 pairs and a real pole (contrast: 3 pairs)
    for md in v.modes:
        i = int(np.argmin(np.abs(named.poles - md.pole)))
        assert abs(named.poles[i] - md.pole) <= 1e-9 * md.omega_n
        assert md.part == named.names[i] and md.name.startswith(f"{md.part} mode, ")
    least = named.least_damped()
    assert v.verdict.mode.part == named.names[least]
    assert v.verdict.least_damping == pytest.approx(float(named.damping_ratio[least]), rel=1e-12)


def test_contrast_verdict_has_no_condition():
    v = verdict(model="contrast")
    assert v.condition == "n/a" and np.isnan(v.ratio)
    assert v.least_damping == pytest.approx(0.1065, abs=5e-5)     # figures/REPORT.md: contrast 0.1065
    assert "no Condition (no R2 in the contrast valve)" in v.text


def test_step_view_equals_simulate_step():
    ex = Explorer()
    s = ex.step({"d_r2": 0.5, "flow": 60.0, "model": "original"})
    r = simulate_step(ValveParameters(d_r2=0.5e-3), model="original", flow=from_lpm(60))
    np.testing.assert_array_equal(s.t, r.t)
    np.testing.assert_array_equal(s.p_s, r.p_s)
    np.testing.assert_equal(s.metrics, r.metrics)     # NaN oscillation frequency on both sides
    t, p = s.trace(n_max=3000)
    np.testing.assert_array_equal(t, r.t[::5])          # 15001 samples, every 5th
    np.testing.assert_array_equal(p, r.p_s[::5])
    assert f"reach time {1e3 * r.metrics['reach_time']:.1f} ms" in s.text


def test_step_view_at_table_3_reaches_the_static_pressure():
    """Table 4: p_s = 23.12 MPa at 90 L/min (the static point the step settles to)."""
    s = step_view()
    assert s.metrics["final_p_s"] / 1e6 == pytest.approx(23.12, abs=0.01)
    assert "final p_s 23.119 MPa" in s.text


def test_callbacks_return_a_message_when_there_is_no_answer():
    ex = Explorer()
    msg = ex.linear({"d_r2": 50.0})
    assert isinstance(msg, str) and msg.startswith("no linear model here: d_r2:") and "implausible" in msg
    assert ex.step({"d_r2": 50.0}).startswith("no step response here: d_r2:")


def test_explorer_starts_from_a_parameter_file(tmp_path):
    f = tmp_path / "valve.toml"
    f.write_text('d_r2 = "0.5 mm"\nV_A = "1 L"\n')
    p = ex_mod.load_params(f)
    assert Explorer(p).values == {"d_r2": 0.5, "flow": 90.0, "V_A": 1000.0, "line_length": 0.0, "line_diameter": 16.0, "model": "original"}


def test_explore_command_takes_the_line_of_the_command_line_or_the_parameter_file(tmp_path):
    """`reliefvalve explore` starts from the line of --line-length or of a [circuit] table; the
    explorer then shows that line on its sliders."""
    from reliefvalve_lti.cli import build_parser
    from reliefvalve_lti.cli.common import resolve
    f = tmp_path / "valve.toml"
    f.write_text('d_r2 = "0.5 mm"\n[circuit]\nline_length = "3 m"\nline_diameter = "20 mm"\n')
    for argv, length, bore in ((["explore", "--line-length", "2m"], 2.0, 16e-3),
                               (["explore", "--params", str(f)], 3.0, 20e-3)):
        args = build_parser().parse_args(argv)
        p, q = resolve(args)
        assert args.circuit.line_length == pytest.approx(length) and args.circuit.line_diameter == pytest.approx(bore)
        values = Explorer(p, flow=q, circuit=args.circuit).values
        assert values["line_length"] == pytest.approx(length) and values["line_diameter"] == pytest.approx(1e3 * bore)


def test_latest_only_skips_values_replaced_while_busy():
    """While the first computation runs, nine more values arrive: only the last one is computed next."""
    gate = threading.Event()
    applied = []

    def compute(v):
        if v["i"] == 0:
            gate.wait(5)
        return v["i"] * 10

    r = LatestOnly(compute, applied.append)
    r.submit({"i": 0})
    for i in range(1, 10):
        r.submit({"i": i})
    gate.set()
    assert r.wait(10)
    assert [v["i"] for v in r.computed] == [0, 9]
    assert applied == [0, 90]
    r.submit({"i": 3})
    assert r.wait(10) and applied == [0, 90, 30]
    r.close()


def test_latest_only_keeps_running_after_an_error():
    def compute(v):
        if v["i"] == 1:
            raise RuntimeError("boom")
        return v["i"]

    out = []
    r = LatestOnly(compute, out.append)
    r.submit({"i": 1})
    assert r.wait(5)
    r.submit({"i": 2})
    assert r.wait(5)
    assert out == [2] and [str(e) for e in r.errors] == ["boom"]
    r.close()


# -- the app, in-process (no browser) -----------------------------------------------------------

needs_panel = pytest.mark.skipif(bool(ex_mod.missing_dependencies()),
                                 reason="the app needs the 'explore' extra: pip install 'reliefvalve_lti[explore]'")


def _wait_for(pred, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


@needs_panel
def test_app_views_follow_the_d_r2_slider():
    app = ex_mod.explorer_app()
    m, w = app.explorer_models, app.explorer_widgets
    assert m["verdict"].text == linear_views().verdict.text
    w["d_r2"].value = 0.2
    assert _wait_for(lambda: m["verdict"].text.startswith("UNSTABLE"))
    for r in app.explorer_runners.values():
        assert r.wait(20)
    p = ValveParameters(d_r2=from_mm(0.2))
    ref = linear_views(p)
    assert m["verdict"].text == ref.verdict.text
    # computed in the runner's thread: the eigenvalue solver may round differently there (~1e-15)
    np.testing.assert_allclose(m["poles"].data["re"], ref.poles.real, rtol=1e-12)
    np.testing.assert_allclose(m["bode"].data["mag_main"], ref.bode.magnitude_db["main loop"], rtol=1e-12)
    t, ps = step_view(p).trace()
    np.testing.assert_array_equal(m["step"].data["t"], t)
    np.testing.assert_allclose(m["step"].data["p_s"], to_mpa(ps), rtol=1e-9)
    for r in app.explorer_runners.values():
        r.close()


def test_cli_says_what_to_install_when_panel_is_missing(monkeypatch, capsys):
    from reliefvalve_lti.cli import main
    monkeypatch.setattr(ex_mod, "missing_dependencies", lambda: ["panel", "bokeh"])
    assert main(["explore"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == ("reliefvalve: error: the explorer needs panel and bokeh, which are not installed: "
                   "pip install 'reliefvalve_lti[explore]'\n")


@pytest.mark.parametrize("port", ["x", "0", "70000"])
def test_cli_rejects_bad_ports(port, capsys):
    from reliefvalve_lti.cli import main
    assert main(["explore", "--port", port]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--port" in err


@needs_panel
def test_app_drag_computes_only_the_latest_values():
    """30 slider values in quick succession (a drag): the views are computed for a few of them, always
    ending with the last one, and show what the library gives for it."""
    app = ex_mod.explorer_app()
    m, w, runners = app.explorer_models, app.explorer_widgets, app.explorer_runners
    drag = [round(0.8 - 0.02 * i, 2) for i in range(1, 31)]        # 0.78 ... 0.20 mm
    for d in drag:
        w["d_r2"].value = d
    for r in runners.values():
        assert r.wait(30)
    for r in runners.values():
        seen = [v["d_r2"] for v in r.computed]
        assert len(seen) < len(drag) // 2 and seen[-1] == drag[-1], seen
        r.close()
    assert m["verdict"].text == linear_views(ValveParameters(d_r2=from_mm(drag[-1]))).verdict.text


def test_cli_help_names_the_extra(capsys):
    from reliefvalve_lti.cli import main
    assert main(["explore", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--port" in out and "reliefvalve_lti[explore]" in out and "127.0.0.1" in out


def test_load_file_starts_from_the_files_valve():
    ex = Explorer()
    new = ex.load_file(b'd_r2 = "0.5 mm"\nV_A = "1 L"\n', "mine.toml")
    assert new == {"d_r2": 0.5, "flow": 90.0, "V_A": 1000.0, "line_length": 0.0, "line_diameter": 16.0, "model": "original"}
    other = Explorer()
    other.values["line_length"] = 3.0                 # the line on the sliders stays through a new file
    assert other.load_file(b'd_r2 = "0.6 mm"\n', "mine.toml")["line_length"] == 3.0
    assert ex.params == ValveParameters().replace(d_r2="0.5 mm", V_A="1 L")    # as from_toml reads it
    with pytest.raises(ReliefValveError, match="mine.toml.*not valid TOML"):
        ex.load_file(b"d_r2 = = 1", "mine.toml")
    assert ex.params == ValveParameters().replace(d_r2="0.5 mm", V_A="1 L")    # unchanged by the bad file


@needs_panel
def test_app_upload_of_a_parameter_file_moves_the_sliders():
    app = ex_mod.explorer_app()
    m, w = app.explorer_models, app.explorer_widgets
    w["upload"].filename = "mine.toml"
    w["upload"].value = b'd_r2 = "0.2 mm"\n'
    assert w["d_r2"].value == 0.2
    for r in app.explorer_runners.values():
        assert r.wait(30)
    assert _wait_for(lambda: m["verdict"].text == linear_views(ValveParameters(d_r2=0.2e-3)).verdict.text)
    w["upload"].value = b"d_r2 = = 1"
    assert "cannot use mine.toml" in m["verdict"].text and "not valid TOML" in m["verdict"].text
    for r in app.explorer_runners.values():
        r.close()


def test_views_export_and_plot(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    v = linear_views()
    text = v.to_csv(tmp_path / "poles.csv")
    assert (tmp_path / "poles.csv").read_text() == text
    rows = text.strip().splitlines()
    assert rows[0].startswith("re [rad/s],im [rad/s],mode,zeta [-]") and len(rows) == 1 + len(v.poles)
    assert float(rows[1].split(",")[0]) == pytest.approx(v.poles[0].real, rel=1e-12)
    s = step_view()
    lines = s.to_csv().strip().splitlines()
    assert lines[0] == "t [s],p_s [Pa]" and len(lines) == 1 + len(s.t)
    line = s.plot()
    np.testing.assert_array_equal(line.get_ydata(), to_mpa(s.p_s))
    drawn = v.plot()
    assert set(drawn) == {"main loop", "pilot loop", "p_s/Q (re DC)"}


# -- with an inlet line (the circuit sliders) ---------------------------------------------------

@pytest.mark.parametrize("length_m, bore_mm, d_r2_mm, model", [(7.46, 16.0, 0.8, "original"),
                                                               (2.0, 20.0, 0.5, "original"),
                                                               (10.0, 12.0, 0.8, "original"),
                                                               (4.0, 16.0, 0.8, "contrast")])
def test_linear_views_with_a_line_equal_the_library(length_m, bore_mm, d_r2_mm, model):
    """Poles, least damping and critical mode, p_s/Q of the valve coupled with the modal line: as
    linear_model.poles / state_space and circuit_stability compute them for the same Circuit."""
    import control
    ex = Explorer()
    vals = dict(ex.values, d_r2=d_r2_mm, model=model, line_length=length_m, line_diameter=bore_mm)
    v = ex.linear(vals)
    p = ValveParameters(d_r2=from_mm(d_r2_mm))
    c = Circuit(line_length=length_m, line_diameter=from_mm(bore_mm))
    ref = poles(p, flow=from_lpm(90), model=model, circuit=c)
    assert v.circuit == c and v.verdict.circuit == c and len(v.poles) == len(ref)
    np.testing.assert_allclose(v.poles, ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))
    cs = circuit_stability(p, circuit=c, flow=from_lpm(90), model=model)
    assert v.verdict.stable == cs.stable_eigen
    assert v.verdict.least_damping == pytest.approx(cs.least_damping, rel=1e-9)
    assert v.verdict.mode.pole == pytest.approx(cs.critical_pole, rel=1e-9)
    assert v.verdict.mode.line_share == pytest.approx(cs.line_share, rel=1e-9)
    assert (v.verdict.mode.part == "line") == (cs.critical_kind == "line mode")
    assert f"with a {length_m:.4g} m x {bore_mm:.3g} mm inlet line" in v.verdict.text
    # p_s/Q from the pump flow through the line: control's frequency response of the same model
    sys = state_space(p, flow=from_lpm(90), model=model, circuit=c)
    w = v.bode.omega[::20]
    h = control.frequency_response(sys[sys.output_labels.index("p_s"), 0], w).frdata[0, 0]
    dc = abs(float(np.real(sys[sys.output_labels.index("p_s"), 0].dcgain())))
    assert v.coupled_dc_gain == pytest.approx(dc, rel=1e-9)
    np.testing.assert_allclose(v.bode.response["p_s/Q (re DC)"][::20], h / dc, rtol=1e-7)
    # the loops stay the isolated valve's (Eqs. 28-34)
    tfs = loop_transfer_functions(p, flow=from_lpm(90))
    ref_b = bode_data({"main loop": tfs[f"main-{model}"]}, omega=v.bode.omega)
    np.testing.assert_allclose(v.bode.response["main loop"], ref_b.response["main loop"], rtol=1e-12)


def test_line_modes_are_named_as_line_modes():
    """A 7.46 m x 16 mm line (1.5 L, the paper's lumped inlet volume): the pairs whose participation
    lies mostly in the line's states are line modes; the valve's pilot pair is still named after the
    pilot poppet; the least damped mode is a line mode (circuit_stability: 'line mode', share > 0.99)."""
    c = Circuit(line_length=7.46, line_diameter=16e-3)
    v = linear_views(circuit=c)
    line = [m for m in v.modes if m.part == "line"]
    assert len(line) >= 30 and all(m.line_share > 0.5 and m.name.startswith("line mode, ") for m in line)
    assert v.verdict.mode.part == "line" and v.verdict.mode.line_share > 0.99
    assert "at the line mode, pair at" in v.verdict.text
    if HAS_MODES:
        assert any(m.part == "pilot poppet" for m in v.modes)


def test_no_line_leaves_every_number_unchanged():
    """Length 0 on the line slider is the isolated valve: the same views as without the sliders."""
    ex = Explorer()
    a = ex.linear(dict(ex.values, line_length=0.0, line_diameter=25.0))
    b = linear_views()
    assert a.circuit is None and a.verdict == b.verdict and a.verdict.text == b.verdict.text
    np.testing.assert_array_equal(a.poles, b.poles)
    # (threaded BLAS may round the state-space response differently from call to call, ~1e-14)
    np.testing.assert_allclose(a.bode.response["p_s/Q (re DC)"], b.bode.response["p_s/Q (re DC)"], rtol=1e-12)
    s = ex.step(dict(ex.values, line_length=0.0))
    assert s.note == "" and s.text == step_view().text      # metrics as printed (to 1e-3 MPa)


def test_step_view_with_a_line_is_the_valve_behind_the_line_and_says_so():
    """With a line on the sliders the step view is the pump-flow step through that line
    (``simulate_step(..., circuit=)``), and its note names the line."""
    from reliefvalve_lti.simulation import simulate_step
    ex = Explorer()
    s = ex.step(dict(ex.values, line_length=5.0))
    c = Circuit(line_length=5.0, line_diameter=ex_mod.NO_LINE_DIAMETER)
    r = simulate_step(ValveParameters(), flow=s.flow, circuit=c)
    np.testing.assert_allclose(s.p_s, r.p_s, rtol=1e-9, atol=1e-3)     # the bore through mm and back
    assert s.note == ex_mod.step_note(c) and "5 m x 16 mm inlet line" in s.text
    alone = ex.step(dict(ex.values))
    assert alone.note == "" and not np.array_equal(alone.p_s[-2000:], s.p_s[-2000:])


@needs_panel
def test_app_mode_table_with_a_line_lists_the_first_modes_and_the_least_damped():
    from reliefvalve_lti.plotting.explorer import draw_linear, draw_step, make_models
    m = make_models()
    v = linear_views(circuit=Circuit(line_length=7.46, line_diameter=16e-3))
    draw_linear(v, m)
    assert m["verdict"].text == v.verdict.text
    assert len(m["poles"].data["re"]) == len(v.poles) == 81         # 7 valve + 74 line states
    assert m["modes"].text.count("<tr>") == 1 + 10 + 1 + 1        # header, 10 first, least damped, summary
    assert f"{len(v.modes) - 11} more modes" in m["modes"].text
    draw_step(Explorer().step(dict(Explorer().values, line_length=7.46)), m)
    assert "behind the inlet line" in m["step_plot"].title.text and "7.46 m x 16 mm inlet line" in m["step_text"].text
