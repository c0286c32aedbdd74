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
from reliefvalve_lti.linear_model import poles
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
    assert initial_values() == {"d_r2": 0.8, "flow": 90.0, "V_A": 1500.0, "model": "original"}
    assert initial_values(ValveParameters(d_r2=1.2e-3), flow=from_lpm(60), model="contrast") == {
        "d_r2": 1.2, "flow": 60.0, "V_A": 1500.0, "model": "contrast"}


def test_apply_values_converts_display_units_to_si():
    p, q, m = apply_values(values={"d_r2": 1.2, "flow": 60.0, "V_A": 750.0, "model": "contrast"})
    assert p.d_r2 == from_mm(1.2) and q == from_lpm(60.0) and m == "contrast"
    assert p.V_A == pytest.approx(750e-6, rel=1e-15)
    assert p.replace(d_r2=0.8e-3, V_A=1.5e-3) == ValveParameters()   # nothing else changed
    p0, q0, m0 = apply_values(values={})
    assert (p0, q0, m0) == (ValveParameters(), from_lpm(90), "original")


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
    assert Explorer(p).values == {"d_r2": 0.5, "flow": 90.0, "V_A": 1000.0, "model": "original"}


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
    assert new == {"d_r2": 0.5, "flow": 90.0, "V_A": 1000.0, "model": "original"}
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
