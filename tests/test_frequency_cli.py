"""CLI: reliefvalve loops / margins / condition / locus (in-process)."""
import json
import re

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.cli import main
from reliefvalve_lti.locus import parameter_locus
from reliefvalve_lti.loops import loop_coefficients
from reliefvalve_lti.margins import stability_analysis
from reliefvalve_lti.normalisation import classify, dr2_ranges
from reliefvalve_lti.units import from_lpm


NAN = re.compile(r"\bnan\b", re.IGNORECASE)
"""A 'nan' word in human output (not the letters inside 'resonant')."""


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
    assert row[1] == "[rad/s]" and float(row[2]) == pytest.approx(float(cl.roots.omega_beta), rel=5e-6)
    r = dr2_ranges()
    (row,) = [line for line in out.splitlines() if line.startswith("Condition I ")]
    assert float(row.split()[-2]) == pytest.approx(r.condition_I_min * 1e3, rel=5e-4)   # d_r2 range [mm]
    lo, hi = cl.thresholds.three_real_roots
    line = [line for line in out.splitlines() if line.startswith("three real roots")][0]
    tail = line.split(" (d_r2 = ")[0].split()
    assert float(tail[-3]) == pytest.approx(lo, rel=5e-4) and float(tail[-1]) == pytest.approx(hi, rel=5e-4)
    d_lo, d_hi = r.three_real_roots
    assert line.endswith(f"(d_r2 = {d_lo * 1e3:.4g} to {d_hi * 1e3:.4g} mm)")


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
    assert out.splitlines()[1].split()[:2] == ["flow", "[L/min]"]
    np.testing.assert_allclose([float(r[0]) for r in rows], np.linspace(20, 120, 6), rtol=5e-6)   # L/min
    np.testing.assert_allclose([float(r[1]) for r in rows], ref.max_real_part, rtol=5e-6)
    np.testing.assert_allclose([float(r[2]) for r in rows], ref.min_damping, atol=5e-5)


def test_locus_table_in_display_units(capsys):
    """d_r2 in mm (as `sweep` prints it), V_A in mL (Table 3's unit); the stability boundary too."""
    rc, out, _ = run(capsys, "locus", "--range", "0.1mm:1mm:19")
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == "Locus of d_r2 (original valve at 90 L/min)" and lines[1].split()[:2] == ["d_r2", "[mm]"]
    rows = [r for r in (line.split() for line in lines[3:]) if len(r) == 3]
    np.testing.assert_allclose([float(r[0]) for r in rows], np.linspace(0.1, 1.0, 19), rtol=5e-6)
    ref = parameter_locus(name="d_r2", values=np.linspace(0.1e-3, 1e-3, 19))
    (b,) = ref.stability_boundaries()
    (line,) = [ln for ln in lines if ln.startswith("stability boundary")]
    assert line.startswith(f"stability boundary at d_r2 = {b['value'] * 1e3:.6g} mm (stabilising")
    rc, out, _ = run(capsys, "locus", "--param", "V_A", "--range", "10mL:2L:3")
    assert out.splitlines()[1].split()[:2] == ["V_A", "[mL]"]
    assert [r.split()[0] for r in out.splitlines()[3:6]] == ["10", "1005", "2000"]


def test_margins_says_which_view_decides(capsys):
    """The loop view (pilot loop closed on its own: unstable) and the coupled model (stable) disagree
    at Table 3; the output says that the coupled model decides, why, and its verdict with numbers."""
    rc, out, _ = run(capsys, "margins", "--model", "original")
    assert rc == 0 and not NAN.search(out)
    sa = stability_analysis()
    ca = sa.coupled["original"]
    assert "Which view decides: the coupled model. Why: the coupled model is the whole linearised valve" in out
    (line,) = [ln for ln in out.splitlines() if ln.startswith("original valve: STABLE")]
    least = min(ca.modes, key=lambda md: md.zeta)
    assert f"least damping ratio {ca.qualities.stability:.4f} of the mode at {least.omega_n:.4g} rad/s" in line
    assert f"= {least.omega_n / (2 * np.pi):.4g} Hz" in line
    assert line.endswith("the loop-by-loop view says unstable, which does not decide.")
    rc, out, _ = run(capsys, "margins", "--json")
    d = json.loads(out)
    assert d["deciding_view"] == "coupled" and "whole linearised valve" in d["deciding_view_reason"]
    assert {"loops", "coupled", "agreement", "statements"} <= set(d)     # the existing keys stay


@pytest.mark.parametrize("argv", [["--tolerance", "0.01"], ["--tolerance", "0.001", "--set", "k_1=200N/mm"],
                                  ["--tolerance", "0.0001", "--set", "d_r2=0.3mm"]])
def test_condition_that_holds_nowhere_is_said_in_words(capsys, argv):
    """At 1 % (and tighter) tolerance Condition II holds for no omega_c/omega_1 (its exact-root threshold
    is 0): the table says "nowhere", never "nan"."""
    tol = float(argv[1])
    rc, out, _ = run(capsys, "condition", *argv)
    assert rc == 0 and not NAN.search(out)
    params = ValveParameters().replace(**dict(a.split("=") for a in argv[3:4])) if len(argv) > 2 else None
    assert dr2_ranges(params, tol=tol).thresholds.condition_II_max == 0.0
    (row,) = [ln for ln in out.splitlines() if ln.startswith("Condition II ")]
    assert row.rstrip().endswith("none") and f"nowhere (within {100 * tol:g} %)" in row


def test_condition_threshold_outside_the_searched_diameters(capsys, monkeypatch):
    """A threshold the exact roots support but no d_r2 in the searched bracket reaches (dr2_ranges
    gives NaN) is printed as "not reached for d_r2 in 0.01 to 20 mm"."""
    import dataclasses
    from reliefvalve_lti import normalisation
    real = normalisation.dr2_ranges

    def no_diameter(*a, **kw):
        return dataclasses.replace(real(*a, **kw), condition_I_min=float("nan"))
    monkeypatch.setattr(normalisation, "dr2_ranges", no_diameter)
    rc, out, _ = run(capsys, "condition")
    assert rc == 0 and not NAN.search(out)
    (row,) = [ln for ln in out.splitlines() if ln.startswith("Condition I ")]
    assert row.rstrip().endswith("not reached for d_r2 in 0.01 to 20 mm")
    assert f">= {classify().thresholds.condition_I_min:.4g}" in row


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
