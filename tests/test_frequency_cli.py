"""CLI: reliefvalve loops / margins / condition / locus (in-process)."""
import json

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.cli import main
from reliefvalve_lti.loops import loop_coefficients
from reliefvalve_lti.margins import stability_analysis
from reliefvalve_lti.normalisation import classify


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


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
    ref = loop_coefficients(ValveParameters().replace(d_r2="1.2 mm"), 60e-3 / 60)
    np.testing.assert_allclose(d["main-original"]["den"], ref["main-original"][1], rtol=1e-15)
    rc, out, _ = run(capsys, "loops")
    assert rc == 0 and "pilot-original" in out and "Eq. (34)" in out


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
    assert "pilot-contrast" in out and "pilot-original" not in out and "DISAGREE" in out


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
    assert rc == 0 and "Condition I" in out and "three real roots" in out


def test_locus(capsys, tmp_path):
    f = tmp_path / "loc.csv"
    rc, out, _ = run(capsys, "locus", "--range", "0.1mm:1mm:19", "--json", "--csv", str(f))
    assert rc == 0
    d = json.loads(out)
    assert len(d["values"]) == 19 and d["values"][0] == pytest.approx(1e-4)
    assert len(d["stability_boundaries"]) == 1
    assert len(f.read_text().splitlines()) == 20
    rc, out, _ = run(capsys, "locus", "--param", "flow", "--range", "20:120L/min:6", "--model", "contrast")
    assert rc == 0 and "least damping" in out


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
