"""CLI of the design exploration: sweep, map, uncertainty, recommend (in-process, via main(argv))."""
import json

import matplotlib.image as mpimg
import numpy as np
import pytest

from reliefvalve_lti import linear_stability_map, parameter_sweep, recommend
from reliefvalve_lti.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_map_json_matches_the_library(capsys):
    code, out, err = run(capsys, "map", "--x", "d_r2=0.3mm:2mm:6", "--y", "flow=10:120L/min:5", "--json", "--quiet")
    assert code == 0, err
    d = json.loads(out)["linear"]
    assert np.array(d["min_damping"]).shape == (5, 6)
    np.testing.assert_allclose(d["x_values"], np.linspace(0.3e-3, 2e-3, 6), rtol=1e-12)
    np.testing.assert_allclose(d["y_values"], np.linspace(10, 120, 5) / 60e3, rtol=1e-12)
    ref = linear_stability_map(x=("d_r2", d["x_values"]), y=("flow", d["y_values"]))
    np.testing.assert_array_equal(np.array(d["min_damping"]), ref.min_damping)


def test_map_log_axis_csv_png_and_table(capsys, tmp_path):
    csv = tmp_path / "m.csv"
    png = tmp_path / "m.png"
    code, out, err = run(capsys, "map", "--x", "d_r2=0.2mm:2mm:8", "--y", "V_A=1mL:5L:7:log", "--csv", str(csv),
                         "--png", str(png), "--quiet")
    assert code == 0, err
    assert "linearly stable" in out and "7 x 8 (V_A x d_r2)" in out
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("d_r2,V_A,") and len(lines) == 1 + 56
    va = sorted({float(l.split(",")[1]) for l in lines[1:]})
    np.testing.assert_allclose(va, np.geomspace(1e-6, 5e-3, 7), rtol=1e-12)
    img = mpimg.imread(png)
    assert img.shape[:2] == (528, 660) and float(img[..., :3].std()) > 0.05   # one panel, 6 x 4.8 in at 110 dpi


@pytest.mark.parametrize("argv, option", [
    (["map", "--x", "d_r2=0.3mm:2mm"], "--x"),
    (["map", "--x", "d_r2=a:b:5"], "--x"),
    (["map", "--x", "d_r2=0.3mm:2mm:x"], "--x"),
    (["map", "--x", "d_r2:0.3mm:2mm:5"], "--x"),
    (["map", "--x", "dr2=0.3mm:2mm:5"], "--x"),
    (["map", "--y", "flow=10:120:5"], "--y"),
    (["map", "--x", "d_r2=0.3:2:5"], "--x"),
    (["map", "--x", "d_r2=0.3mm:2mm:5", "--y", "d_r2=0.3mm:2mm:5"], "--y"),
    (["sweep", "--param", "d_r2=0.2kg:2kg:5"], "--param"),
    (["sweep", "--flow-range", "10L/min"], "--flow-range"),
    (["sweep", "--flow-range", "120:10L/min"], "--flow-range"),
    (["sweep", "--flows", "many"], "--flows"),
    (["uncertainty", "--samples", "x"], "--samples"),
    (["uncertainty", "--seed", "-3"], "--seed"),
    (["uncertainty", "--d-r2", "0.4mm,big"], "--d-r2"),
    (["recommend", "--min-damping", "high"], "--min-damping"),
    (["recommend", "--min-damping", "0.1", "--flow-range", "0.1:120L/min"], "flow range"),
    (["recommend", "--max-ripple", "0.4 bar/s"], "--max-ripple"),
    (["recommend", "--min-damping", "0.1", "--d-r2-range", "2mm:0.2mm"], "--d-r2-range"),
    (["recommend"], "--min-damping"),
])
def test_bad_input_is_one_line_naming_the_option(capsys, argv, option):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert option in err


def test_sweep_table_json_and_csv(capsys, tmp_path):
    code, out, err = run(capsys, "sweep", "--param", "d_r2=0.2mm:2mm:4", "--flow-range", "10:120L/min", "--flows", "3",
                         "--quiet")
    assert code == 0, err
    assert "zeta_min" in out
    # the table rows: d_r2 [mm] then the worst-case zeta_min (4 significant digits), as the library gives
    ref = parameter_sweep(values=np.linspace(0.2e-3, 2e-3, 4), flows=np.linspace(10, 120, 3) / 60e3)
    rows = [ln.split() for ln in out.splitlines() if ln.split() and ln.split()[0][0].isdigit()]
    assert [float(r[0]) for r in rows] == pytest.approx([0.2, 0.8, 1.4, 2.0])
    assert [float(r[1]) for r in rows] == pytest.approx(ref.worst("min_damping"), rel=5e-4)
    code, out, err = run(capsys, "sweep", "--param", "d_r2=0.2mm:2mm:4", "--flow-range", "10:120L/min", "--flows", "3",
                         "--json", "--csv", str(tmp_path / "s.csv"), "--quiet")
    d = json.loads(out)
    assert len(d["worst_case"]["min_damping"]) == 4 and len(d["flows"]) == 3
    assert d["worst_case"]["min_damping"][0] < 0 < d["worst_case"]["min_damping"][1]
    assert len((tmp_path / "s.csv").read_text().splitlines()) == 1 + 12


def test_sweep_with_the_simulator(capsys):
    code, out, err = run(capsys, "sweep", "--param", "d_r2=0.8mm:1.6mm:2", "--flow", "90 L/min", "--nonlinear", "--json",
                         "--quiet")
    assert code == 0, err
    d = json.loads(out)
    assert d["flows"] == pytest.approx([90 / 60e3])
    assert all(0.01 < t < 0.1 for t in d["metrics"]["reach_time"][0])


def test_uncertainty_is_reproducible(capsys):
    argv = ["uncertainty", "--samples", "24", "--seed", "5", "--d-r2", "0.3mm,0.8mm", "--json", "--quiet"]
    code, out1, err = run(capsys, *argv)
    assert code == 0, err
    code, out2, err = run(capsys, *argv)
    assert out1 == out2
    d = json.loads(out1)
    assert d["n_samples"] == 24 and d["seed"] == 5 and len(d["probability_stable"]) == 2
    code, out, err = run(capsys, "uncertainty", "--samples", "24", "--seed", "5", "--d-r2", "0.3mm,0.8mm", "--quiet")
    assert "P(stable)" in out and "Sensitivity ranking" in out


def test_recommend_matches_the_library(capsys):
    code, out, err = run(capsys, "recommend", "--min-damping", "0.107", "--flow-range", "10:120L/min", "--json")
    assert code == 0, err
    d = json.loads(out)
    r = recommend(min_damping=0.107, flow_range=(10 / 60e3, 120 / 60e3))
    assert d["d_r2"] == pytest.approx(r.d_r2, rel=1e-12) and d["verified"] is True
    assert d["limited_by"] == "requirement" and d["margin"]["min_damping"] >= 0
    assert d["choice"]["d_r2"] == pytest.approx(r.choice.d_r2) and d["choice"]["tolerance"] == pytest.approx(1e-5)
    assert d["choice"]["margin"]["min_damping"] == pytest.approx(r.choice.margin["min_damping"], abs=1e-12)
    code, out, err = run(capsys, "recommend", "--min-damping", "0.107", "--flow-range", "10:120L/min")
    assert code == 0
    lines = out.splitlines()
    # the answer first: the size to drill, its band and the margin at the band's worst point (Table 3: 0.65 mm)
    assert lines[0] == r.choice.summary() and lines[0].startswith("drill d_r2 = 0.65 mm +/- 0.01 mm")
    rows = {ln[:45].strip(): ln[45:].strip() for ln in lines[3:]}
    assert rows["size to drill"] == "0.65 mm (band 0.640-0.660 mm)"
    assert rows["worst damping over the band"] == (f"{r.choice.worst['min_damping']:.5f} "
                                                   f"(margin {r.choice.margin['min_damping']:+.5f})")
    assert rows["worst point of the band"] == (f"d_r2 = {r.choice.worst_d_r2 * 1e3:.3f} mm at "
                                               f"{r.choice.worst_flow * 60e3:.4g} L/min")
    assert rows["next larger size (fails)"].startswith("0.70 mm: worst damping")
    # the exact boundary in mm with the precision that matters (0.001 mm), not five digits
    assert rows["exact boundary (largest d_r2 that meets it)"] == f"{r.d_r2 * 1e3:.3f} mm" == "0.708 mm"
    assert not any("worst_flow" in ln for ln in lines)          # no row of a flow under a damping label


def test_recommend_tolerance_and_sizes_options(capsys):
    code, out, err = run(capsys, "recommend", "--min-damping", "0.107", "--flow-range", "10:120L/min",
                         "--tolerance", "0.02mm", "--sizes", "0.5mm,0.6mm,0.7mm,0.8mm", "--json")
    assert code == 0, err
    d = json.loads(out)["choice"]
    r = recommend(min_damping=0.107, flow_range=(10 / 60e3, 120 / 60e3), tolerance=0.02e-3,
                  sizes=[0.5e-3, 0.6e-3, 0.7e-3, 0.8e-3])
    assert d["d_r2"] == pytest.approx(r.choice.d_r2) == pytest.approx(0.6e-3)
    assert d["next_size"] == pytest.approx(0.7e-3) and d["tolerance"] == pytest.approx(0.02e-3)
    code, out, err = run(capsys, "recommend", "--min-damping", "0.1", "--tolerance", "-1mm")
    assert code == 2 and "--tolerance" in err and out == ""


def test_recommend_help_states_the_exit_status(capsys):
    assert main(["recommend", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "Exit status: 0 when an available size meets the requirement" in out and "1 when none does" in out
    assert "default 0.01mm" in out and "0.05 mm drill series" in out


def test_recommend_csv(capsys, tmp_path):
    code, out, err = run(capsys, "recommend", "--min-damping", "0.1", "--flow-range", "10:120L/min", "--grid", "5",
                         "--csv", str(tmp_path / "r.csv"))
    assert code == 0, err
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0] == "d_r2,min_damping" and len(lines) == 1 + 5


def test_recommend_infeasible_exits_1_and_says_where_the_best_was(capsys):
    code, out, err = run(capsys, "recommend", "--min-damping", "0.3", "--flow-range", "10:120L/min", "--grid", "5")
    r = recommend(min_damping=0.3, flow_range=(10 / 60e3, 120 / 60e3), n_grid=5)
    assert code == 1 and out.startswith("no available size")
    assert err == "reliefvalve recommend: no available size meets the requirement over its whole tolerance band\n"
    assert f"the best worst-case damping is {r.choice.best['min_damping']:.4g}, at d_r2 = " \
           f"{r.choice.best['d_r2'] * 1e3:.3f} mm" in out
    assert f"damping {r.best['min_damping']:.4f} at d_r2 = {r.best['d_r2'] * 1e3:.3f} mm" in out
    code, out, err = run(capsys, "recommend", "--min-damping", "0.3", "--flow-range", "10:120L/min", "--grid", "5",
                         "--json")
    assert code == 1 and json.loads(out)["choice"]["d_r2"] is None


def test_map_with_results_file_resumes(capsys, tmp_path):
    res = tmp_path / "r.jsonl"
    argv = ["map", "--x", "d_r2=0.3mm:2mm:6", "--y", "flow=10:120L/min:5", "--json", "--quiet", "--results", str(res)]
    code, out1, _ = run(capsys, *argv)
    code, out2, _ = run(capsys, *argv)
    assert code == 0 and out1 == out2 and res.exists()
    code, out, err = run(capsys, "map", "--x", "d_r2=0.3mm:2mm:7", "--y", "flow=10:120L/min:5", "--results", str(res))
    assert code == 2 and "different study" in err and out == ""
