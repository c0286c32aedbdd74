"""CLI of the core: operating-point, coefficients, poles, params (in-process)."""
import json

import pytest

import numpy as np

import reliefvalve_lti as rv
from reliefvalve_lti.cli import main
from reliefvalve_lti.steady_state import cracking_pressures
from reliefvalve_lti.units import from_lpm, from_mpa

ROOT = __import__("os").path.dirname(__import__("os").path.dirname(__import__("os").path.abspath(__file__)))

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
    """params --toml writes every field, rated_flow included; --flow is the analysis flow only."""
    rc, out, _ = run(capsys, "params", "--toml", "--set", "d_r2=1.1mm", "--set", "rated_flow=70 L/min",
                     "--flow", "50 L/min")
    assert rc == 0 and 'rated_flow = "70 L/min"' in out and "50 L/min" not in out
    f = tmp_path / "p.toml"
    f.write_text(out)
    rc, out2, _ = run(capsys, "params", "--json", "--params", str(f))
    d = json.loads(out2)
    assert d["parameters"]["d_r2"] == pytest.approx(1.1e-3) and d["flow"] == pytest.approx(from_lpm(70.0))
    assert d["parameters"]["rated_flow"] == pytest.approx(from_lpm(70.0), rel=1e-12)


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


def test_rated_flow_in_a_file_is_the_default_flow(tmp_path, capsys):
    """With rated_flow = "40 L/min" in a file, the CLI and the library both analyse at 40 L/min:
    their poles equal those computed with an explicit 40 L/min (and differ from 90 L/min's)."""
    f = tmp_path / "v.toml"
    f.write_text('d_r2 = "0.6 mm"\nrated_flow = "40 L/min"\n')
    rc, out, err = run(capsys, "poles", "--params", str(f), "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    p = rv.ValveParameters.from_toml(f)
    explicit = rv.poles(p, flow=from_lpm(40.0))
    cli = np.array([complex(re, im) for re, im in d["poles"]])
    assert d["flow"] == pytest.approx(from_lpm(40.0), rel=1e-12)
    assert np.array_equal(cli, explicit)
    assert np.array_equal(rv.poles(p), explicit)
    assert not np.allclose(rv.poles(p, flow=from_lpm(90.0)), explicit, rtol=1e-3)
    rc, out, _ = run(capsys, "operating-point", "--params", str(f), "--json")
    assert json.loads(out)["flow"] == pytest.approx(from_lpm(40.0), rel=1e-12)


def test_old_flow_key_is_read_as_rated_flow(tmp_path):
    f = tmp_path / "old.toml"
    f.write_text('flow = "60 L/min"\n')
    assert rv.ValveParameters.from_toml(f).rated_flow == pytest.approx(1e-3, rel=1e-12)


def test_poles_table_names_modes_and_gives_a_verdict(capsys):
    rc, out, err = run(capsys, "poles")
    assert rc == 0 and err == ""
    lines = out.splitlines()
    assert lines[0] == "Poles of the original valve at 90 L/min"
    assert "mode" in lines[1] and lines[4].rstrip().endswith("main poppet + chamber A")
    assert lines[6].rstrip().endswith("pilot poppet") and "0.1076" in lines[6]
    assert lines[-1] == ("verdict: stable: every pole in the left half-plane; least damping ratio 0.108 "
                         "(pilot poppet, 5616 rad/s = 888.6 Hz)")


def test_poles_json_keeps_poles_and_adds_modes(capsys):
    rc, out, _ = run(capsys, "poles", "--json")
    d = json.loads(out)
    assert rc == 0 and len(d["poles"]) == 7 and len(d["modes"]) == 7 and d["stable"] is True
    ref = rv.poles(None, flow=from_lpm(90.0))
    assert [[z.real, z.imag] for z in ref] == d["poles"]
    for m, pole in zip(d["modes"], d["poles"]):
        assert m["pole"] == pytest.approx(pole, rel=1e-9)
        assert sum(m["participation"].values()) == pytest.approx(1.0, abs=1e-12)
    assert [m["name"] for m in d["modes"]][2:4] == ["pilot poppet", "pilot poppet"]


def test_set_pressure(tmp_path, capsys):
    """params --set-pressure: the pilot cracks at the given pressure, k_2 x_0 / A_2 (Eq. 5, x = 0)."""
    rc, out, _ = run(capsys, "params", "--set-pressure", "16 MPa", "--toml")
    f = tmp_path / "p.toml"
    f.write_text(out)
    p = rv.ValveParameters.from_toml(f)
    assert rc == 0 and p.k_2 == 40e3
    assert cracking_pressures(p).pilot == pytest.approx(from_mpa(16.0), rel=1e-9)
    assert p.x_0 == pytest.approx(16e6 * np.pi * 0.003 ** 2 / 4 / 40e3, rel=1e-9)   # 2.827 mm
    rc, out, _ = run(capsys, "params", "--set-pressure", "16 MPa", "--by", "stiffness", "--json")
    d = json.loads(out)["parameters"]
    assert d["x_0"] == 3.4e-3 and d["k_2"] == pytest.approx(16e6 * np.pi * 0.003 ** 2 / 4 / 3.4e-3, rel=1e-9)
    rc, out, err = run(capsys, "params", "--set-pressure", "-3 MPa")
    assert rc == 2 and "pressure" in err and err.count("\n") == 1
    rc, out, err = run(capsys, "params", "--set-pressure", "400 MPa")     # x_0 = 70.7 mm: p_s > 63 MPa
    assert rc == 2 and "p_s = " in err and "63 MPa" in err


def test_human_output_uses_display_units_and_no_nan(capsys):
    """Human output: L/min, mm, MPa (JSON stays SI); never 'nan'."""
    rc, out, _ = run(capsys, "operating-point")
    assert rc == 0 and "23.1187  MPa" in out and "0.4346   mm" in out and "90.0000  L/min" in out
    assert " Pa " not in out and "m^3/s" not in out
    import re
    for cmd in (["params"], ["coefficients"], ["poles"], ["static"], ["poles", "--model", "contrast"],
                ["static", "--range", "0.01:1:5"]):
        rc, out, err = run(capsys, *cmd)
        assert rc == 0 and re.search(r"\bnan\b", out, re.I) is None, (cmd, out)
    rc, out, _ = run(capsys, "static")
    assert out.splitlines()[3].split()[0] == "0.1" and out.splitlines()[-1].split()[0] == "120"


def test_small_valve_example_works_with_every_core_command(capsys, tmp_path):
    """examples/small_valve.toml (seats and volumes halved, rated 40 L/min, pilot set to 16 MPa)."""
    f = __import__("os").path.join(ROOT, "examples", "small_valve.toml")
    p = rv.ValveParameters.from_toml(f)
    assert p.rated_flow == pytest.approx(from_lpm(40.0), rel=1e-12)
    assert cracking_pressures(p).pilot == pytest.approx(from_mpa(16.0), rel=1e-6)
    for cmd in ("params", "operating-point", "coefficients", "poles", "static"):
        rc, out, err = run(capsys, cmd, "--params", f)
        assert rc == 0 and err == "" and " nan" not in out.lower(), (cmd, err)
    rc, out, _ = run(capsys, "poles", "--params", f)
    assert "at 40 L/min" in out and out.splitlines()[3].rstrip().endswith("chamber A")
    assert out.splitlines()[-1].startswith("verdict: stable")
    rc, out, _ = run(capsys, "operating-point", "--params", f, "--json")
    assert json.loads(out)["p_s"] == pytest.approx(35.90e6, rel=1e-3)
