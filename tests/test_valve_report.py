"""The design report of one's own valve (reliefvalve_lti.valve_report, ``reliefvalve report``):
it runs for several valid valves (pilot-stage changes among them), writes every figure, and its
sentences carry the library's numbers (parsed back and recomputed by independent calls)."""
import json
import os
import re
import stat

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, export
from reliefvalve_lti.batch import evaluate_linear
from reliefvalve_lti.cli import main
from reliefvalve_lti.modes import modes
from reliefvalve_lti.recommend import recommend
from reliefvalve_lti.steady_state import default_flow_range
from reliefvalve_lti.units import from_lpm
from reliefvalve_lti.valve_report import REPORT_FIGURES, valve_report, variant_label

SMALL_GRID = {"flows": 5, "locus": 12, "map_d_r2": 8, "map_flows": 5, "bode": 120}
"""Small grids keep the test time modest (the defaults are REPORT_GRID)."""

SMALL_VALVE = dict(d_1="7 mm", d_2="1.5 mm", V_A="750 mL", V_B="0.9525 mL", V_C="0.194 mL",
                   x_0="0.7068583471 mm")
"""Table 3 with the seats and volumes halved and the pilot preload for 16 MPa (examples/small_valve.toml)."""

VALVES = {
    "table3": ({}, None),
    "x_0=3mm": ({"x_0": "3 mm"}, None),
    "k_2=30N/mm": ({"k_2": "30 N/mm"}, None),
    "d_2=2.5mm": ({"d_2": "2.5 mm"}, None),
    "small valve at 40 L/min": (SMALL_VALVE, from_lpm(40.0)),
    "V_A=15mL (chatters)": ({"V_A": "15 mL"}, None),
}


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _export_honours_umask(tmp_path) -> bool:
    old = os.umask(0o022)
    try:
        f = tmp_path / "probe.txt"
        export.atomic_write_text(f, "x")
        return stat.S_IMODE(os.stat(f).st_mode) == 0o644
    finally:
        os.umask(old)


@pytest.fixture(scope="module", params=list(VALVES))
def report(request, tmp_path_factory):
    changes, flow = VALVES[request.param]
    p = ValveParameters().replace(**changes) if changes else ValveParameters()
    out = tmp_path_factory.mktemp("report")
    old = os.umask(0o022)
    try:
        rep = valve_report(p, out=out, flow=flow, grid=SMALL_GRID, quiet=True)
    finally:
        os.umask(old)
    return request.param, p, rep, out


@pytest.mark.slow
def test_report_writes_every_file(report):
    name, p, rep, out = report
    expected = {"REPORT.md", "report.json", *REPORT_FIGURES}
    assert set(rep.written) == expected and set(os.listdir(out)) == expected
    for f in REPORT_FIGURES:
        with open(out / f, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"              # a PNG file (the PNG signature)
    text = (out / "REPORT.md").read_text()
    for f in REPORT_FIGURES:
        assert f"]({f})" in text
    # the default flow range is the library's (it becomes rating-based with the rating)
    assert rep.flow_range == pytest.approx(default_flow_range(p))


@pytest.mark.slow
def test_file_modes_follow_the_umask(report, tmp_path):
    name, p, rep, out = report
    assert _export_honours_umask(tmp_path)
    for f in rep.written:
        assert stat.S_IMODE(os.stat(out / f).st_mode) == 0o644, f


@pytest.mark.slow
def test_statements_carry_the_library_numbers(report):
    name, p, rep, out = report
    text = (out / "REPORT.md").read_text()
    # 1. stability: least damping ratio, flow and mode, recomputed independently
    m = re.search(r"the least damping ratio is (-?\d+\.\d{4}) at ([\d.]+) L/min, in the mode \"([^\"]+)\"", text)
    assert m, text[:600]
    z, q_lpm, mode = float(m.group(1)), float(m.group(2)), m.group(3)
    q = from_lpm(q_lpm)
    assert z == pytest.approx(float(evaluate_linear(p, flow=q)["min_damping"]), abs=1e-4)
    assert z == pytest.approx(rep.min_damping, abs=5e-5) and q_lpm == pytest.approx(rep.worst_flow * 60e3, rel=1e-3)
    md = modes(p, flow=rep.worst_flow)
    assert md.names[md.least_damped()] == mode == rep.mode
    # the refined minimum is no larger than any sampled flow's
    assert rep.min_damping <= float(np.min(evaluate_linear(p, flow=rep.flows)["min_damping"])) + 1e-12
    assert ("**Stable**" in text) == rep.stable == bool(np.all(evaluate_linear(p, flow=rep.flows)["max_real_part"] < 0))
    # 2. the deciding view is named, with the loop view's verdict
    assert "**The coupled model decides**" in text
    assert ("the loop view agrees with" in text) == rep.loop_view["agree"]
    # 3. the step response: reach time as in report.json
    m = re.search(r"p_s reaches 98 % of its final ([\d.]+) MPa after ([\d.]+) ms", text)
    assert m and float(m.group(2)) == pytest.approx(rep.step["reach_time"] * 1e3, rel=5e-3)
    assert float(m.group(1)) == pytest.approx(rep.step["final_p_s"] / 1e6, rel=5e-4)
    # 4. the orifice: the size to drill meets the requirement at both ends of its band (batch route)
    ch = rep.recommendation.choice
    if ch.feasible:
        m = re.search(r"drill d_r2 = (\d+\.\d\d) mm \+/- 0\.01 mm", text)
        assert m and float(m.group(1)) == pytest.approx(ch.d_r2 * 1e3)
        for d in ch.band:
            z_end = evaluate_linear(ValveParameters.batch(p, d_r2=np.full(rep.flows.size, d)), flow=rep.flows)
            assert np.min(z_end["min_damping"]) >= 0.1
    else:
        assert "no available size" in text and f"at d_r2 = {ch.best['d_r2'] * 1e3:.3f} mm" in text
    # report.json: strict JSON (an undefined number is null, not NaN), SI numbers equal to the result object
    def no_constant(name):
        raise AssertionError(f"report.json holds {name}: not strict JSON")
    d = json.loads((out / "report.json").read_text(), parse_constant=no_constant)
    assert d["step"] == {k: (float(v) if np.isfinite(v) else None) for k, v in rep.step.items()}
    assert d["min_damping"] == rep.min_damping and d["worst_flow"] == rep.worst_flow
    assert d["parameters"]["d_r2"] == p.d_r2 and d["recommendation"]["choice"]["d_r2"] == ch.d_r2


@pytest.mark.slow
def test_response_says_how_the_step_ends(report):
    """Settled within +/- 2 %, or, when p_s still oscillates over the final window, the ripple and
    frequency of report.json, and "chatters" exactly when the simulator's chatter flag is set."""
    name, p, rep, out = report
    text = (out / "REPORT.md").read_text()
    step = rep.step
    if step["ripple"] < 1e-3 * step["final_p_s"]:
        m = re.search(r"stays within \+/- 2 % after ([\d.]+) ms", text)
        assert m and float(m.group(1)) == pytest.approx(step["settling_time"] * 1e3, rel=5e-3)
        assert "does not settle" not in text
    else:
        m = re.search(r"p_s (?:oscillates|still moves) by ([\d.]+) MPa peak to peak over the last 20 ms at ([\d.]+) Hz",
                      text)
        assert m and float(m.group(1)) == pytest.approx(step["ripple"] / 1e6, rel=5e-3)
        assert float(m.group(2)) == pytest.approx(step["dominant_frequency"] / (2 * np.pi), rel=5e-4)
        assert "stays within +/- 2 %" not in text
    assert ("**the valve chatters**" in text) == (step["chatter"] == 1.0)
    if step["chatter"] == 1.0:
        assert f"the pilot poppet hits its seat {int(step['pilot_seat_impacts'])} times" in text
    if name.startswith("V_A=15mL"):                  # tests/test_stops.py: this inlet volume chatters
        assert step["chatter"] == 1.0 and not rep.stable


def test_response_text_of_each_ending():
    """The four endings of the response sentence, from the metrics alone."""
    from reliefvalve_lti.valve_report import _response_text
    base = dict(final_p_s=2e7, reach_time=0.01, overshoot=0.0, peak_p_s=2e7, settling_time=0.012,
                ripple=1.0, oscillation_frequency=np.nan, dominant_frequency=np.nan, chatter=0.0,
                pilot_seat_impacts=0.0, main_seat_impacts=0.0)
    q = from_lpm(90.0)
    assert _response_text(q, base).endswith("and stays within +/- 2 % after 12 ms.")
    w = 2 * np.pi * 500.0
    sustained = dict(base, ripple=0.3e6, oscillation_frequency=w, dominant_frequency=w)
    assert "oscillates by 0.3 MPa peak to peak over the last 20 ms at 500 Hz, a sustained oscillation without" \
        in _response_text(q, sustained)
    decaying = dict(base, ripple=0.3e6, dominant_frequency=w)
    assert "has not settled by the end of the run: p_s still moves by 0.3 MPa" in _response_text(q, decaying)
    chatter = dict(sustained, chatter=1.0, pilot_seat_impacts=40.0, main_seat_impacts=3.0)
    t = _response_text(q, chatter)
    assert "**the valve chatters**" in t
    assert "the pilot poppet hits its seat 40 times and the main poppet 3 times over the run (one of them at " \
        "least 3 times within those last 20 ms)" in t


@pytest.mark.slow
def test_paper_comparison_only_for_table3(report):
    name, p, rep, out = report
    text = (out / "REPORT.md").read_text()
    if name == "table3":
        assert text.startswith("# Design report: Table 3 valve") and "## Comparison with the paper" in text
        assert "Table 4: 23 MPa" in text                                   # Table 4, p_s at 90 L/min
    else:
        assert "Table 4" not in text and "Comparison with the paper" not in text
        assert "nothing here is compared with the paper" in text
        changed = next(iter(p.differences()))
        assert f"`{changed}`" in text and rep.variant.startswith("own valve (") and changed in rep.variant
        assert text.startswith(f"# Design report: {rep.variant}")


def test_variant_label_names_the_changed_parameters():
    assert variant_label(ValveParameters()) == "Table 3 valve"
    assert variant_label(ValveParameters().replace(x_0="3 mm")) == "own valve (x_0 = 3 mm; Table 3 otherwise)"
    lab = variant_label(ValveParameters().replace(**SMALL_VALVE))
    assert lab == "own valve (x_0 = 0.7069 mm, d_1 = 7 mm, d_2 = 1.5 mm and 3 more; Table 3 otherwise)"


@pytest.mark.slow
def test_cli_report(tmp_path, capsys):
    out = tmp_path / "r"
    code = main(["report", "--set", "k_2=30N/mm", "--out", str(out), "--flow-range", "20:100L/min",
                 "--min-damping", "0.05", "--sizes", "0.5mm,0.8mm,1.2mm"])
    o, err = capsys.readouterr()
    assert code == 0, err
    lines = err.strip().splitlines()
    assert lines[-1] == f"wrote REPORT.md, report.json and {len(REPORT_FIGURES)} figures to {out}"
    d = json.loads((out / "report.json").read_text())
    assert d["flow_range"] == pytest.approx([from_lpm(20), from_lpm(100)])
    p = ValveParameters().replace(k_2="30 N/mm")
    r = recommend(p, min_damping=0.05, flow_range=(from_lpm(20), from_lpm(100)), sizes=[0.5e-3, 0.8e-3, 1.2e-3])
    assert d["recommendation"]["choice"]["d_r2"] == pytest.approx(r.choice.d_r2)
    assert d["recommendation"]["d_r2"] == pytest.approx(r.d_r2)


def test_cli_report_bad_input_writes_nothing(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("")
    assert main(["report", "--out", str(f), "--quiet"]) == 2
    o, err = capsys.readouterr()
    assert o == "" and len(err.strip().splitlines()) == 1 and "--out" in err
    out = tmp_path / "never"
    assert main(["report", "--out", str(out), "--min-damping", "3"]) == 2
    o, err = capsys.readouterr()
    assert "--min-damping" in err and not out.exists()


@pytest.mark.slow
def test_report_of_the_valve_in_its_circuit(tmp_path, capsys):
    """``report --line-length``: the statement and report.json carry the coupled valve + line verdict
    of circuit_stability (both routes), the rest stays the valve alone's."""
    from reliefvalve_lti.circuit import Circuit
    from reliefvalve_lti.circuit_stability import circuit_stability
    out = tmp_path / "r"
    code = main(["report", "--set", "V_A=100mL", "--line-length", "7.46 m", "--line-diameter", "16 mm",
                 "--out", str(out), "--quiet", "--sizes", "0.6mm,0.8mm"])
    o, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads((out / "report.json").read_text())
    p = ValveParameters().replace(V_A="100 mL")
    cs = circuit_stability(p, circuit=Circuit(line_length=7.46, line_diameter=16e-3))
    assert d["circuit"]["circuit"]["line_length"] == pytest.approx(7.46)
    assert d["circuit"]["least_damping"] == pytest.approx(cs.least_damping, rel=1e-9)
    assert d["circuit"]["stable_eigen"] == cs.stable_eigen
    text = (out / "REPORT.md").read_text()
    word = "stable" if cs.stable_eigen else "UNSTABLE"
    assert f"**In its circuit**" in text and f"**{word}** by its eigenvalues" in text
    assert f"least damping ratio {cs.least_damping:.4f}" in text
    assert "The rest of this report is the valve alone" in text


@pytest.mark.slow
def test_a_slowly_charging_valve_gets_its_step_response(tmp_path, capsys):
    """V_A = 0.8 m^3: chamber A takes seconds to charge, the run is longer than a million samples of
    10 us; the report samples it more coarsely instead of refusing with an option it does not have.
    The reach time is then that of the charging: at least the charging bound V_A p_s / (E Q)."""
    from reliefvalve_lti.simulation import charging_time_bound
    rc = main(["report", "--set", "V_A=0.8 m^3", "--out", str(tmp_path / "r"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    d = json.loads((tmp_path / "r" / "report.json").read_text())
    bound = float(charging_time_bound(ValveParameters(V_A=0.8), flow=from_lpm(90.0)))
    assert bound > 10.0 and d["step"]["reach_time"] >= 0.98 * bound
    assert d["step"]["settling_time"] is not None and d["step"]["ripple"] < 1e3
