"""`reliefvalve simulate step|ramp`, the time-response plots and the "simulation" report section."""
import json
import re

import numpy as np
import pytest

from reliefvalve_lti import simulate_step, simulate_ramp, static_characteristic, ValveParameters
from reliefvalve_lti import simulation as sim
from reliefvalve_lti.cli import main
from reliefvalve_lti.units import to_lpm, to_mm, to_mpa, from_lpm


@pytest.fixture(scope="module", autouse=True)
def compiled():
    return sim.warm_up()


# -- CLI ------------------------------------------------------------------------------------------
def test_step_table(capsys):
    """One display unit per quantity: times in ms, pressures in MPa, the overshoot in %; a metric that
    does not exist (no sustained oscillation) in words, never 'nan'."""
    assert main(["simulate", "step", "--model", "contrast"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("Step 0 -> 90 L/min at 50 ms, contrast valve")
    assert out.splitlines()[1].split() == ["metric", "value", "unit"]
    r = simulate_step(model="contrast")
    rows = {ln.split()[0]: ln.split() for ln in out.splitlines()[3:] if ln and not ln.startswith("solver")}
    assert rows["reach_time"][1:] == [f"{r.metrics['reach_time'] * 1e3:.4g}", "ms"]
    assert rows["final_p_s"][1:] == [f"{to_mpa(r.metrics['final_p_s']):.4g}", "MPa"]
    assert rows["overshoot"][1:] == [f"{100 * r.metrics['overshoot']:.4g}", "%"]
    assert rows["oscillation_frequency"][1:] == ["no", "oscillation"]
    assert rows["dominant_frequency"][1:] == ["no", "oscillation"]
    assert rows["main_seat_impacts"][1:] == [f"{r.metrics['main_seat_impacts']:.4g}"]
    assert rows["chatter"][1:] == ["no"]
    assert not re.search(r"\bnan\b", out.lower())          # (as a word: 'dominant' contains it)
    assert "solver: rodas4 (rtol = 1e-06, atol = 1e-06)" in out


def test_fixed_step_solver_line_in_ms(capsys):
    assert main(["simulate", "step", "--method", "fixed-rk", "--dt", "0.5us", "--model", "contrast",
                 "--t-end", "60ms"]) == 0
    assert "solver: fixed-rk (dt = 0.0005 ms)" in capsys.readouterr().out


def test_step_png_is_the_drawn_response(tmp_path, capsys):
    """--png writes the response drawn by SimulationResult.plot (7 x 7 in at 110 dpi), atomically, with
    the permissions the umask gives, and says where."""
    import os
    import matplotlib.image as mpimg
    f = tmp_path / "sub" / "step.png"
    old = os.umask(0o022)
    try:
        assert main(["simulate", "step", "--set", "d_r2=0.6mm", "--png", str(f)]) == 0
    finally:
        os.umask(old)
    out = capsys.readouterr().out
    assert out.rstrip().endswith(f"wrote {f}")
    img = mpimg.imread(f)
    assert img.shape[:2] == (770, 770)                       # figsize (7, 7) x 110 dpi
    assert (os.stat(f).st_mode & 0o777) == 0o644
    assert sorted(os.listdir(f.parent)) == ["step.png"]      # no temporary left
    # decoded pixels: the white background and the blue trace (C0 = #1f77b4) are there
    rgb = img[..., :3]
    assert np.mean(np.all(rgb > 0.99, axis=-1)) > 0.5
    blue = np.all(np.abs(rgb - np.array([0x1f, 0x77, 0xb4]) / 255) < 0.08, axis=-1)
    assert blue.sum() > 500
    # the trace reaches the top panel's upper part (p_s rises to 23 MPa) and starts at its bottom
    top = blue[: img.shape[0] // 3]
    rows = np.nonzero(top.any(axis=1))[0]
    assert rows.max() - rows.min() > 100


def test_ramp_png(tmp_path, capsys):
    import matplotlib.image as mpimg
    f = tmp_path / "ramp.png"
    assert main(["simulate", "ramp", "--t-ramp", "200ms", "--t-hold", "20ms", "--dt-out", "1ms", "--png", str(f),
                 "--json"]) == 0
    json.loads(capsys.readouterr().out)                     # --json output stays pure JSON
    assert mpimg.imread(f).shape[:2] == (770, 770)


@pytest.mark.parametrize("where, match", [("file_as_folder", "cannot be written"), ("not_png", "ending in .png"),
                                          ("a_folder", "is a folder")])
def test_png_bad_target_exit_2_one_line(tmp_path, capsys, where, match):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    target = {"file_as_folder": blocker / "step.png", "not_png": tmp_path / "step.jpg",
              "a_folder": tmp_path / "dir.png"}[where]
    if where == "a_folder":
        target.mkdir()
    assert main(["simulate", "step", "--png", str(target)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and match in cap.err and len(cap.err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["a_file"] + (["dir.png"] if where == "a_folder" else []))


def test_first_compile_is_announced_once_on_stderr(capsys, monkeypatch):
    """With a cold numba cache (faked, the real compile takes ~50 s) the first `simulate step` prints one
    warning line on stderr before compiling; the kernels are then loaded: no second message."""
    from reliefvalve_lti.simulation import solvers
    monkeypatch.setattr(solvers, "_WARM", set())
    cold = {"v": False}
    monkeypatch.setattr(solvers, "kernels_cached", lambda kind="rodas4", dispatchers=None: cold["v"])
    assert main(["simulate", "step", "--dt-out", "1ms"]) == 0
    err = capsys.readouterr().err
    assert err.splitlines() == ["reliefvalve: warning: compiling the simulator once (about 50 s on 2 idle cores, "
                                "longer on a busy machine); later runs load it from the cache"]
    assert main(["simulate", "step", "--dt-out", "1ms"]) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(solvers, "_WARM", set())             # a new process with the cache filled
    cold["v"] = True
    assert main(["simulate", "step", "--dt-out", "1ms"]) == 0
    assert capsys.readouterr().err == ""


def test_step_json_holds_metrics_and_traces(capsys):
    assert main(["simulate", "step", "--json", "--set", "d_r2=1.2mm", "--dt-out", "1ms"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(sim.METRIC_NAMES) == set(d["metrics"])
    assert d["parameters"] == {"d_r2": pytest.approx(1.2e-3)}
    r = simulate_step(ValveParameters().replace(d_r2=1.2e-3), dt_out=1e-3)
    assert d["metrics"]["final_p_s"] == pytest.approx(r.metrics["final_p_s"], rel=1e-12)
    assert d["metrics"]["oscillation_frequency"] is None            # NaN -> null: no sustained oscillation
    assert d["traces"]["t"] == pytest.approx(np.linspace(0.0, 0.15, 151), rel=0, abs=1e-15)   # 1 ms samples
    assert d["traces"]["p_s"] == pytest.approx(r.p_s.tolist(), rel=1e-12)


def test_ramp_csv(tmp_path, capsys):
    f = tmp_path / "ramp.csv"
    assert main(["simulate", "ramp", "--model", "original", "--t-ramp", "300 ms", "--t-hold", "30ms",
                 "--dt-out", "1ms", "--csv", str(f)]) == 0
    assert "Ramp 0 -> 90 L/min over 300 ms" in capsys.readouterr().out
    lines = f.read_text().splitlines()
    assert lines[0].startswith("t [s],flow [m^3/s],p_s [Pa]")
    table = np.loadtxt(lines[1:], delimiter=",")
    assert table[:, 0] == pytest.approx(np.linspace(0.0, 0.33, 331), abs=1e-15)     # 0.3 s ramp + 30 ms hold
    r = simulate_ramp(t_ramp=0.3, t_hold=0.03, dt_out=1e-3)
    assert float(lines[-1].split(",")[2]) == pytest.approx(r.p_s[-1], rel=1e-12)
    assert table[:, 1] == pytest.approx(r.flow, rel=1e-12) and table[:, 2] == pytest.approx(r.p_s, rel=1e-12)


def test_step_from_an_equilibrium_and_other_method(capsys):
    assert main(["simulate", "step", "--flow-initial", "80 L/min", "--t-step", "0", "--t-end", "40ms",
                 "--method", "Radau", "--rtol", "1e-7", "--json", "--dt-out", "1ms"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["solver"]["method"] == "Radau" and d["traces"]["flow"][0] == pytest.approx(from_lpm(90.0))


@pytest.mark.parametrize("argv, match", [
    (["simulate", "step", "--method", "fixed-rk", "--set", "d_r2=1.6mm"], "d_r2=0.0016"),
    (["simulate", "step", "--t-step", "200ms"], "t_step"),
    (["simulate", "step", "--rtol", "-1"], "--rtol"),
    (["simulate", "step", "--rtol", "10"], "--rtol: value '10' is a relative error of 100 % or more"),
    (["simulate", "step", "--t-end", "5 kg"], "--t-end"),
    (["simulate", "ramp", "--t-ramp", "0"], "--t-ramp"),
    (["simulate", "step", "--model", "other"], "--model"),
    (["simulate"], "SCENARIO"),
])
def test_bad_input_exit_2_no_stdout(capsys, argv, match):
    assert main(argv) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and match in cap.err and "Traceback" not in cap.err
    assert len(cap.err.strip().splitlines()) == 1


# -- plots: the drawn data is the computed trace -----------------------------------------------------
def test_time_response_plot_draws_the_trace():
    from reliefvalve_lti.plotting.timeresp import plot_time_response
    r = simulate_step(model="contrast")
    lines = r.plot(paper_reach_time=9.9e-3)
    assert set(lines) == {"p_s", "x", "y"}
    assert np.array_equal(lines["p_s"].get_xdata(), r.t * 1e3)
    assert np.array_equal(lines["p_s"].get_ydata(), to_mpa(r.p_s))
    assert np.array_equal(lines["x"].get_ydata(), to_mm(r.x))
    assert np.array_equal(lines["y"].get_ydata(), to_mm(r.y))
    axs = lines["p_s"].figure.axes
    assert axs[0].get_ylabel() == "inlet pressure $p_s$ [MPa]" and axs[-1].get_xlabel() == "time $t$ [ms]"
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    one = plot_time_response(r, ax=ax)
    assert list(one) == ["p_s"]
    plt.close("all")


def test_pq_ramp_plot_draws_flow_and_pressure():
    import matplotlib.pyplot as plt
    from reliefvalve_lti.plotting.timeresp import plot_pq_ramp
    r = simulate_ramp(t_ramp=0.3, dt_out=1e-4)
    st = static_characteristic()
    drawn = plot_pq_ramp([r], static=st)
    assert np.array_equal(drawn[0].get_xdata(), to_lpm(r.flow))
    assert np.array_equal(drawn[0].get_ydata(), to_mpa(r.p_s))
    assert np.array_equal(drawn[1].get_ydata(), to_mpa(st.p_s))
    assert drawn[0].axes.get_xlabel() == "flow $Q_p - Q_L$ [L/min]"
    plt.close("all")


# -- the report section (slow: the fixture builds the whole section, ~4-15 s) ------------------------------
@pytest.fixture(scope="module")
def section(tmp_path_factory):
    from reliefvalve_lti.reproduction import Context
    from reliefvalve_lti.reproduction import simulation as section_mod
    out = tmp_path_factory.mktemp("sim_figs")
    ctx = Context(out, quiet=True)
    captured = {}
    save = ctx.save_figure

    def spy(fig, name, **kw):
        captured[name] = [(ln.get_xdata().copy(), ln.get_ydata().copy(), ln.axes.get_ylabel())
                          for a in fig.axes for ln in a.get_lines()]
        captured[name + ":size"] = tuple(fig.get_size_inches())
        return save(fig, name, **kw)

    ctx.save_figure = spy
    sec = section_mod.build(ctx)
    return out, ctx, sec, captured


FIGURES = ["fig15_pq_characteristic.png", "fig17_step_contrast.png", "fig18_step_dr2_1.6mm.png",
           "fig19_step_dr2_1.2mm.png", "fig20_step_dr2_1.0mm.png", "fig21_step_dr2_0.8mm.png"]


@pytest.mark.slow
def test_section_writes_the_named_figures(section):
    """Each figure file is the figure drawn (its pixel size is figsize x 110 dpi) and is linked."""
    out, ctx, sec, captured = section
    import matplotlib.image as mpimg
    for name in FIGURES:
        assert (out / name).is_file()
        img = mpimg.imread(out / name)
        w, h = captured[name + ":size"]
        assert img.shape[:2] == (round(h * 110), round(w * 110))
        assert f"({name})" in sec.body
    assert sec.key == "simulation"
    steps = ctx.cache["simulation"]["steps"]
    reach = steps["fig17_step_contrast.png"].metrics["reach_time"]
    bullets = sec.readme.split("\n")
    assert bullets[0].startswith(f"- Nonlinear step 0 -> 90 L/min (Table 3): p_s reaches 98 % in "
                                 f"{reach * 1e3:.1f} ms (contrast)")
    assert [b[:12] for b in bullets] == ["- Nonlinear ", "- Fluctuatio", "- The paper'", "- Linear and"]


@pytest.mark.slow
@pytest.mark.parametrize("name, model, d_r2", [("fig17_step_contrast.png", "contrast", 0.8e-3),
                                               ("fig18_step_dr2_1.6mm.png", "original", 1.6e-3),
                                               ("fig21_step_dr2_0.8mm.png", "original", 0.8e-3)])
def test_section_figure_data_is_the_simulated_trace(section, name, model, d_r2):
    _, ctx, _, captured = section
    r = ctx.cache["simulation"]["steps"][name]
    assert r.model == model and r.params.d_r2 == d_r2
    ref = simulate_step(ValveParameters().replace(d_r2=d_r2), model=model)
    p_lines = [(x, y) for x, y, lab in captured[name] if lab.startswith("inlet pressure") and len(x) == len(r.t)]
    assert np.array_equal(p_lines[0][1], to_mpa(ref.p_s))
    y_lines = [(x, y) for x, y, lab in captured[name] if lab.startswith("main opening") and len(x) == len(r.t)]
    assert np.array_equal(y_lines[0][1], to_mm(ref.y))


@pytest.mark.slow
def test_section_fig15_data_is_the_ramp(section):
    _, ctx, _, captured = section
    ramps = ctx.cache["simulation"]["ramps"]
    lines = captured["fig15_pq_characteristic.png"]
    assert np.array_equal(lines[0][0], to_lpm(ramps["original"].flow))
    assert np.array_equal(lines[1][1], to_mpa(ramps["contrast"].p_s))


@pytest.mark.slow
def test_section_verdicts_quote_computed_numbers(section):
    _, ctx, sec, _ = section
    v = {x.item: x for x in sec.verdicts}
    rows = ctx.cache["simulation"]["comparison"]
    for row in rows:
        assert v[row.item].verdict == row.verdict
    bound = sim.charging_time_bound()
    assert f"{bound * 1e3:.1f} ms" in v["response time, contrast valve"].reason
    assert v["linear model = nonlinear model for small steps"].verdict == "reproduced"
    assert v["paper's solver (fixed-step RK, 1e-6 s, Sec. 5.1)"].toolkit == "unstable for 2 of 5 step cases"
    assert "| 15 mL |" in sec.body and "| 1500 mL (Table 3) |" in sec.body


@pytest.mark.parametrize("hold", ["0", "10 ms"])
def test_ramp_hold_shorter_than_the_metrics_window_is_refused(hold, capsys):
    """The ripple of the last 20 ms would measure the ramp itself: refused, one line naming --t-hold."""
    rc = main(["simulate", "ramp", "--t-hold", hold])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert "--t-hold: " in err and "shorter than the 20 ms window of the metrics" in err


def test_library_ramp_hold_check_follows_the_window():
    from reliefvalve_lti.errors import ParameterError
    with pytest.raises(ParameterError, match="t_hold: 10 ms is shorter than the 20 ms window"):
        simulate_ramp(t_ramp=0.05, t_hold=0.01)
    r = simulate_ramp(t_ramp=0.05, t_hold=0.01, window=0.005, dt_out=1e-4)   # a 5 ms window fits the hold
    assert r.metrics["final_p_s"] > 0
