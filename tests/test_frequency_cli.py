"""CLI: reliefvalve loops / margins / condition / locus (in-process)."""
import json

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.cli import main
from reliefvalve_lti.locus import parameter_locus
from reliefvalve_lti.loops import loop_coefficients
from reliefvalve_lti.margins import stability_analysis
from reliefvalve_lti.normalisation import classify, dr2_ranges
from reliefvalve_lti.units import from_lpm


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def table_rows(out, first):
    """The whitespace-separated cells of the table rows of ``out`` whose first cell is ``first``."""
    return [line.split() for line in out.splitlines() if line.split()[:1] == [first]]


@pytest.mark.slow
def test_loops_json_contract(capsys):
    rc, out, err = run(capsys, "loops", "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    assert list(d) == ["pilot-original", "pilot-contrast", "main-original", "main-contrast"]
    ref = loop_coefficients()
    for name, v in d.items():
        assert set(v) == {"num", "den"}
        np.testing.assert_allclose(v["num"], ref[name][0], rtol=1e-15)
        np.testing.assert_allclose(v["den"], ref[name][1], rtol=1e-15)
        assert v["den"][0] == 1.0


def test_loops_follow_common_options(capsys):
    rc, out, _ = run(capsys, "loops", "--json", "--set", "d_r2=1.2mm", "--flow", "60 L/min")
    d = json.loads(out)
    ref = loop_coefficients(ValveParameters().replace(d_r2="1.2 mm"), flow=60e-3 / 60)
    np.testing.assert_allclose(d["main-original"]["den"], ref["main-original"][1], rtol=1e-15)
    rc, out, _ = run(capsys, "loops")
    assert rc == 0
    # the table prints every coefficient to 6 significant figures: Eq. (28) num (3) and den (5)
    table3 = loop_coefficients()
    (row,) = table_rows(out, "pilot-original")
    assert row[1:3] == ["Eq.", "(28)"]
    np.testing.assert_allclose([float(v) for v in row[3:]],
                               np.concatenate(table3["pilot-original"]), rtol=5e-6)
    (row,) = table_rows(out, "main-contrast")
    assert " ".join(row[1:5]) == "Eq. (34), denominator corrected"
    np.testing.assert_allclose([float(v) for v in row[5:]], np.concatenate(table3["main-contrast"]), rtol=5e-6)


def test_margins_json(capsys):
    rc, out, err = run(capsys, "margins", "--json")
    assert rc == 0
    d = json.loads(out)
    assert set(d) >= {"loops", "coupled", "agreement", "statements"}
    sa = stability_analysis()
    po = d["loops"]["pilot-original"]
    assert po["margins"]["gain_crossovers"] == pytest.approx(list(sa.loops["pilot-original"].margins.gain_crossovers))
    assert len(po["margins"]["phase_crossovers"]) == 2
    assert po["closed_loop_stable"] is False
    assert set(po["qualities"]) == {"stability_min_damping", "rapidity_bandwidth_rad_s", "immunity_db"}
    co = d["coupled"]["original"]
    assert co["stable"] is True
    assert co["qualities"]["stability_min_damping"] == pytest.approx(sa.coupled["original"].qualities.stability)
    assert {m["kind"] for m in co["modes"]} == {"pair", "real"}
    assert d["agreement"]["contrast"] == {"loop_view_stable": False, "coupled_view_stable": True, "agree": False}


def test_margins_table(capsys):
    rc, out, _ = run(capsys, "margins", "--model", "contrast")
    assert rc == 0
    assert table_rows(out, "pilot-original") == [] and "DISAGREE" in out
    sa = stability_analysis()
    (row,) = table_rows(out, "pilot-contrast")
    la = sa.loops["pilot-contrast"]
    assert float(row[1]) == pytest.approx(la.margins.gain_crossovers[0], rel=5e-4)      # .4g
    assert float(row[2]) == pytest.approx(la.margins.phase_margins[0], abs=0.05)        # .1f
    assert float(row[3]) == pytest.approx(la.margins.phase_crossovers[0], rel=5e-4)
    assert float(row[4]) == pytest.approx(la.margins.gain_margins_db[0], abs=0.05)
    assert row[5] == "UNSTABLE" and float(row[6]) == pytest.approx(la.qualities.stability, abs=5e-5)
    assert float(row[7]) == pytest.approx(la.qualities.rapidity, rel=5e-4)
    assert float(row[8]) == pytest.approx(la.qualities.immunity, abs=5e-3)
    # coupled poles, pairs listed once
    rows = table_rows(out, "contrast")
    modes = sa.coupled["contrast"].modes
    assert len(rows) >= len(modes)
    for r, md in zip(rows, modes):
        assert float(r[1]) == pytest.approx(md.pole.real, rel=5e-6)
        assert float(r[4]) == pytest.approx(md.zeta, abs=5e-5)


@pytest.mark.slow
def test_condition_json(capsys):
    rc, out, _ = run(capsys, "condition", "--json")
    assert rc == 0
    d = json.loads(out)
    cl = classify()
    assert d["condition"] == "I" and d["omega_c_over_omega_1"] == pytest.approx(cl.ratio)
    assert d["K_h1_over_K_m1"] == pytest.approx(cl.K)
    assert d["roots"]["omega_alpha"] == pytest.approx(float(cl.roots.omega_alpha))
    assert d["printed_conditions_satisfied"] == ["I", "II"]
    assert d["d_r2_ranges"]["condition_I_min"] < 0.8e-3 and d["tolerance"] == 0.1
    rc, out, _ = run(capsys, "condition", "--json", "--set", "d_r2=0.3mm")
    assert json.loads(out)["condition"] == "II"
    rc, out, _ = run(capsys, "condition")
    assert rc == 0
    head = out.splitlines()[0]
    assert head.startswith("omega_c/omega_1 = ") and ": Condition I (exact roots, 10 % tolerance)" in head
    assert float(head.split("omega_c/omega_1 = ")[1].split(",")[0]) == pytest.approx(cl.ratio, rel=5e-6)
    assert float(head.split("K_h1/K_m1 = ")[1].split(":")[0]) == pytest.approx(cl.K, rel=5e-6)
    (row,) = table_rows(out, "omega_beta")
    assert float(row[1]) == pytest.approx(float(cl.roots.omega_beta), rel=5e-6)
    r = dr2_ranges()
    (row,) = [line for line in out.splitlines() if line.startswith("Condition I ")]
    assert float(row.split()[-2]) == pytest.approx(r.condition_I_min * 1e3, rel=5e-4)   # d_r2 range [mm]
    lo, hi = cl.thresholds.three_real_roots
    tail = [line for line in out.splitlines() if line.startswith("three real roots")][0].split()
    assert float(tail[-3]) == pytest.approx(lo, rel=5e-4) and float(tail[-1]) == pytest.approx(hi, rel=5e-4)


def test_locus(capsys, tmp_path):
    f = tmp_path / "loc.csv"
    rc, out, _ = run(capsys, "locus", "--range", "0.1mm:1mm:19", "--json", "--csv", str(f))
    assert rc == 0
    d = json.loads(out)
    ref = parameter_locus(name="d_r2", values=np.linspace(0.1e-3, 1e-3, 19))
    np.testing.assert_allclose(d["values"], np.linspace(0.1e-3, 1e-3, 19), rtol=1e-12)
    np.testing.assert_allclose(d["min_damping"], ref.min_damping, rtol=1e-9)
    (b,) = d["stability_boundaries"]
    assert b["value"] == pytest.approx(ref.stability_boundaries()[0]["value"], rel=1e-12)
    lines = f.read_text().splitlines()
    table = np.array([[float(v) for v in r.split(",")] for r in lines[1:]])
    np.testing.assert_allclose(table[:, 0], ref.values, rtol=1e-12)
    np.testing.assert_allclose(table[:, 1], ref.poles[:, 0].real, rtol=1e-9)
    rc, out, _ = run(capsys, "locus", "--param", "flow", "--range", "20:120L/min:6", "--model", "contrast")
    assert rc == 0
    q = from_lpm(np.linspace(20, 120, 6))
    ref = parameter_locus(name="flow", values=q, model="contrast")
    rows = [r for r in (line.split() for line in out.splitlines()[3:]) if len(r) == 3]
    np.testing.assert_allclose([float(r[0]) for r in rows], q, rtol=5e-6)
    np.testing.assert_allclose([float(r[1]) for r in rows], ref.max_real_part, rtol=5e-6)
    np.testing.assert_allclose([float(r[2]) for r in rows], ref.min_damping, atol=5e-5)


@pytest.mark.parametrize("argv, culprit", [
    (["condition", "--tolerance", "2"], "--tolerance"),
    (["condition", "--tolerance", "abc"], "--tolerance"),
    (["margins", "--flow", "0.5 L/min"], "main poppet is seated"),
    (["loops", "--set", "d_r3=1mm"], "d_r3"),
    (["locus", "--param", "V_Q"], "V_Q"),
    (["locus", "--range", "1mm:2mm"], "--range"),
    (["locus", "--model", "contrast"], "contrast"),
])
def test_bad_input_one_line_exit_2(capsys, argv, culprit):
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and out == ""
    assert culprit in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
