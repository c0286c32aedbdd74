"""Bad input across every subcommand: exit status 2, one line on stderr naming the culprit,
nothing on stdout, nothing written, nothing evaluated as code."""
import os

import pytest

from reliefvalve_lti.cli import main, build_parser

SUBCOMMANDS = {
    "params": ["params"],
    "operating-point": ["operating-point"],
    "coefficients": ["coefficients"],
    "poles": ["poles"],
    "static": ["static", "--range", "10:90:3"],
    "loops": ["loops"],
    "margins": ["margins"],
    "condition": ["condition"],
    "locus": ["locus", "--range", "0.5mm:1mm:3"],
    "simulate step": ["simulate", "step", "--t-end", "0.06"],
    "simulate ramp": ["simulate", "ramp"],
    "sweep": ["sweep", "--param", "d_r2=0.5mm:1mm:3", "--flows", "2"],
    "map": ["map", "--x", "d_r2=0.5mm:1mm:3", "--y", "flow=30:90L/min:3"],
    "uncertainty": ["uncertainty", "--samples", "4"],
    "recommend": ["recommend", "--min-damping", "0.05", "--flow-range", "30:90L/min"],
    "hysteresis": ["hysteresis", "--param", "d_r2=0.3mm:0.25mm:2", "--dwell", "0.02s"],
    "figures": ["figures", "--only", "core"],
    "circuit": ["circuit", "--line-length", "1 m"],
    "fit": ["fit", "trace.csv", "--out", "fitted.toml"],
    "report": ["report", "--quiet"],
    "explore": ["explore"],
}
"""Each subcommand with the smallest valid arguments."""

NEED_MAIN_OPEN = {"coefficients", "poles", "loops", "margins", "condition", "locus", "figures", "circuit", "report",
                  "explore"}
WRITES = {"figures", "report"}
"""Subcommands that write an output folder (--out)."""

CASES = [
    # (id, extra arguments, text the error line must contain)
    ("negative", ["--set", "d_r2=-1mm"], "d_r2"),
    ("zero", ["--set", "d_r2=0"], "d_r2: value 0"),
    ("nan", ["--set", "d_r2=nan"], "d_r2: value nan is not finite"),
    ("inf", ["--set", "V_B=inf mL"], "V_B"),
    ("unknown-unit", ["--set", "d_r2=0.8 furlongz"], "d_r2: unknown unit 'furlongz'"),
    ("wrong-dimension", ["--set", "d_r2=0.8 kg"], "d_r2: unit 'kg' in '0.8 kg' has the wrong dimension"),
    ("implausible", ["--set", "d_r2=0.8"], "did you mean '0.8 mm'"),
    ("unknown-name", ["--set", "dr2=1mm"], "unknown parameter 'dr2'"),
    ("not-name-value", ["--set", "d_r2"], "--set: 'd_r2' is not NAME=VALUE"),
    ("missing-file", ["--params", "{tmp}/missing.toml"], "does not exist"),
    ("malformed-file", ["--params", "{tmp}/bad.toml"], "is not valid TOML"),
    ("bad-key-in-file", ["--params", "{tmp}/badkey.toml"], "unknown parameter 'V_a'"),
    ("negative-flow", ["--flow", "-5 L/min"], "--flow"),
    ("zero-flow", ["--flow", "0"], "--flow"),
    ("nan-flow", ["--flow", "nan"], "--flow"),
    ("flow-wrong-unit", ["--flow", "90 kg"], "--flow: unit 'kg'"),
    ("flow-bare-huge", ["--flow", "90"], "did you mean '90 L/min'"),
    ("code-injection", ["--set", "d_r2=__import__('os').system('touch {tmp}/PWNED')"], "d_r2: cannot read"),
    ("code-injection-flow", ["--flow", "__import__('os').getcwd()"], "--flow: cannot read"),
    # plausibility of the operating point (steady_state.check_plausible)
    ("flow-far-above-rating", ["--flow", "90 l/s"], "flow 5400 L/min is 60 times the rated flow 90 L/min"),
    ("p_s-above-limit", ["--set", "x_0=50mm"], "p_s = 295 MPa at 90 L/min is above 63 MPa"),
    ("rating-in-file-and-flow", ["--params", "{tmp}/both.toml"], "has both 'flow' and 'rated_flow'"),
]


def _fill(args, tmp):
    return [a.replace("{tmp}", str(tmp)) for a in args]


@pytest.fixture
def files(tmp_path):
    (tmp_path / "bad.toml").write_text("d_r2 = = 1\n")
    (tmp_path / "badkey.toml").write_text('V_a = "1 L"\n')
    (tmp_path / "both.toml").write_text('flow = "60 L/min"\nrated_flow = "60 L/min"\n')
    return tmp_path


def test_every_subcommand_is_covered():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == {k.split()[0] for k in SUBCOMMANDS}


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("cmd", list(SUBCOMMANDS))
def test_bad_input(cmd, case, files, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _, extra, needle = case
    argv = SUBCOMMANDS[cmd] + _fill(extra, files)
    out_dir = tmp_path / "out"
    if cmd in WRITES:
        argv += ["--out", str(out_dir)]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (argv, out, err)
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("reliefvalve"), err
    assert needle.replace("{tmp}", str(files)) in err, err
    assert "Traceback" not in err
    assert not (files / "PWNED").exists()
    if cmd in WRITES:
        assert not out_dir.exists() or not os.listdir(out_dir)


@pytest.mark.parametrize("cmd", sorted(NEED_MAIN_OPEN))
def test_main_stage_closed(cmd, capsys, tmp_path):
    argv = SUBCOMMANDS[cmd] + ["--flow", "1 L/min"]
    if cmd in WRITES:
        argv += ["--out", str(tmp_path / "out")]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert "main poppet is seated" in err and "needs the main stage open" in err
    if cmd in WRITES:
        assert not (tmp_path / "out").exists() or not os.listdir(tmp_path / "out")


def test_large_flow_refused_then_allowed_with_a_warning(capsys):
    """700 L/min is 7.8 x the 90 L/min rating (limit 4 x): refused; --allow-implausible runs it,
    and the small-opening warning (area term 8.0 % > 5 %) is still printed once."""
    rc = main(["operating-point", "--flow", "700 L/min", "--json"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert "flow 700 L/min is 7.78 times the rated flow 90 L/min" in err and "--allow-implausible" in err
    rc = main(["operating-point", "--flow", "700 L/min", "--json", "--allow-implausible"])
    out, err = capsys.readouterr()
    assert rc == 0 and out.startswith("{")
    assert "warning" in err and "y << d_1" in err and "8.0 %" in err and err.count("\n") == 1


@pytest.mark.parametrize("argv, needle", [
    (["operating-point", "--flow", "90 l/s"], "flow 5400 L/min is 60 times the rated flow 90 L/min"),
    (["operating-point", "--set", "x_0=50mm"], "p_s = 295 MPa"),
    (["static", "--range", "1:500:3"], "flow 500 L/min is 5.56 times the rated flow 90 L/min"),
    (["operating-point", "--set", "rated_flow=200L/min", "--flow", "420 L/min"],
     "the main opening y = 1.746 mm at 420 L/min is not small against d_1 = 14 mm"),
])
def test_implausible_operating_points_exit_2(argv, needle, capsys):
    """Plausibility of combinations: each refused with one line naming what and why."""
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1 and needle in err, err
    assert main(argv + ["--allow-implausible"]) in (0,)
    capsys.readouterr()


def test_library_raises_typed_errors_with_the_same_messages(capsys):
    from reliefvalve_lti import ValveParameters
    from reliefvalve_lti.errors import ParameterError
    with pytest.raises(ParameterError) as exc:
        ValveParameters().replace(d_r2="0.8 kg")
    main(["poles", "--set", "d_r2=0.8 kg"])
    assert str(exc.value) in capsys.readouterr().err
