"""CLI of the core: operating-point, coefficients, poles, params (in-process)."""
import json

import pytest

from reliefvalve_lti.cli import main

COEFF_KEYS = ("K_A K_B K_C K_D K_E K_F K_G G_r K_m1 K_m2 K_h1 f_1 f_2 omega_1 omega_2 omega_3 omega_4 "
              "omega_5 omega_6 omega_7 omega_9 zeta_1 zeta_2 omega_a omega_c omega_h1").split()


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_operating_point_json(capsys):
    rc, out, err = run(capsys, "operating-point", "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    for k in ("flow", "p_s", "p_b", "p_c", "x", "y"):
        assert isinstance(d[k], float)
    assert d["flow"] == pytest.approx(1.5e-3)
    assert d["p_s"] == pytest.approx(23.1187e6, rel=1e-5)
    assert d["main_stage"] == "open" and d["pilot_stage"] == "open"
    assert d["main_open"] is True


def test_operating_point_seated_main(capsys):
    rc, out, _ = run(capsys, "operating-point", "--flow", "1 L/min", "--json")
    d = json.loads(out)
    assert rc == 0 and d["main_stage"] == "seated" and d["y"] == 0.0


def test_coefficients_json_keys(capsys):
    rc, out, _ = run(capsys, "coefficients", "--json", "--set", "d_r2=1.2mm")
    d = json.loads(out)
    assert rc == 0 and set(COEFF_KEYS) <= set(d)
    import math
    assert d["G_r"] == pytest.approx(math.pi * 1.2e-3 ** 4 / (128 * 1.96e-3 * 0.01), rel=1e-12)


@pytest.mark.parametrize("model, n", [("original", 7), ("contrast", 6)])
def test_poles_json(capsys, model, n):
    rc, out, _ = run(capsys, "poles", "--model", model, "--json")
    d = json.loads(out)
    assert rc == 0 and d["model"] == model and len(d["poles"]) == n
    assert all(len(p) == 2 and p[0] < 0 for p in d["poles"])


def test_tables_without_json(capsys):
    for cmd in ("operating-point", "coefficients", "poles", "params"):
        rc, out, err = run(capsys, cmd)
        assert rc == 0 and err == "" and len(out.splitlines()) > 5
    rc, out, _ = run(capsys, "operating-point")
    assert "MPa" in out and "mm" in out


def test_params_precedence(tmp_path, capsys):
    f = tmp_path / "p.toml"
    f.write_text('d_r2 = "1.0 mm"\nV_A = "1.0 L"\nflow = "60 L/min"\n')
    rc, out, _ = run(capsys, "params", "--json", "--params", str(f), "--set", "d_r2=1.2 mm")
    d = json.loads(out)
    assert rc == 0
    assert d["parameters"]["d_r2"] == pytest.approx(1.2e-3)      # --set overrides the file
    assert d["parameters"]["V_A"] == pytest.approx(1.0e-3)       # the file overrides Table 3
    assert d["parameters"]["E"] == 800e6                          # Table 3
    assert d["flow"] == pytest.approx(1e-3)                       # the file's flow
    rc, out, _ = run(capsys, "params", "--json", "--params", str(f), "--flow", "90 L/min")
    assert json.loads(out)["flow"] == pytest.approx(1.5e-3)


def test_params_toml_roundtrip(tmp_path, capsys):
    rc, out, _ = run(capsys, "params", "--toml", "--set", "d_r2=1.1mm", "--flow", "70 L/min")
    f = tmp_path / "p.toml"
    f.write_text(out)
    rc, out2, _ = run(capsys, "params", "--json", "--params", str(f))
    d = json.loads(out2)
    assert d["parameters"]["d_r2"] == pytest.approx(1.1e-3) and d["flow"] == pytest.approx(70 / 60e3)


def test_version_and_help(capsys):
    assert main(["--version"]) == 0
    assert "reliefvalve_lti" in capsys.readouterr().out
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for cmd in ("operating-point", "coefficients", "poles", "params", "figures"):
        assert cmd in out
    assert main(["poles", "--help"]) == 0
    out = capsys.readouterr().out
    assert "90 L/min" in out and "--set" in out


def test_static_table_json_csv(tmp_path, capsys):
    f = tmp_path / "s.csv"
    rc, out, _ = run(capsys, "static", "--range", "0.5:150:7", "--csv", str(f), "--json")
    d = json.loads(out)
    assert rc == 0 and len(d["flow"]) == 7 and d["main_open"][0] is False and d["main_open"][-1] is True
    assert d["flow"][-1] == pytest.approx(150 / 60e3)
    lines = f.read_text().splitlines()
    assert lines[0].startswith("flow [m^3/s],p_s [Pa]") and len(lines) == 8
    rc, out, err = run(capsys, "static", "--range", "0.1e-3:3e-3m^3/s:3", "--json")
    assert rc == 0 and json.loads(out)["flow"][0] == pytest.approx(1e-4)  # the unit on B applies to A


def test_poles_and_coefficients_csv(tmp_path, capsys):
    f = tmp_path / "p.csv"
    rc, _, _ = run(capsys, "poles", "--csv", str(f))
    assert rc == 0 and len(f.read_text().splitlines()) == 8
    g = tmp_path / "c.csv"
    rc, _, _ = run(capsys, "coefficients", "--csv", str(g))
    text = g.read_text()
    assert rc == 0 and "omega_c,rad/s," in text and text.startswith("name,unit,value")
