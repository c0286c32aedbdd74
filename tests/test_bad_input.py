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
    "figures": ["figures", "--only", "core"],
    "explore": ["explore"],
}
"""Each subcommand with the smallest valid arguments."""

NEED_MAIN_OPEN = {"coefficients", "poles", "loops", "margins", "condition", "locus", "figures", "explore"}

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
]


def _fill(args, tmp):
    return [a.replace("{tmp}", str(tmp)) for a in args]


@pytest.fixture
def files(tmp_path):
    (tmp_path / "bad.toml").write_text("d_r2 = = 1\n")
    (tmp_path / "badkey.toml").write_text('V_a = "1 L"\n')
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
    if cmd == "figures":
        argv += ["--out", str(out_dir)]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (argv, out, err)
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("reliefvalve"), err
    assert needle.replace("{tmp}", str(files)) in err, err
    assert "Traceback" not in err
    assert not (files / "PWNED").exists()
    if cmd == "figures":
        assert not out_dir.exists() or not os.listdir(out_dir)


@pytest.mark.parametrize("cmd", sorted(NEED_MAIN_OPEN))
def test_main_stage_closed(cmd, capsys, tmp_path):
    argv = SUBCOMMANDS[cmd] + ["--flow", "1 L/min"]
    if cmd == "figures":
        argv += ["--out", str(tmp_path / "out")]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1
    assert "main poppet is seated" in err and "needs the main stage open" in err
    if cmd == "figures":
        assert not (tmp_path / "out").exists() or not os.listdir(tmp_path / "out")


def test_large_flow_warns_but_runs(capsys):
    rc = main(["operating-point", "--flow", "700 L/min", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0 and out.startswith("{")
    assert "warning" in err and "y << d_1" in err and err.count("\n") == 1


def test_library_raises_typed_errors_with_the_same_messages(capsys):
    from reliefvalve_lti import ValveParameters
    from reliefvalve_lti.errors import ParameterError
    with pytest.raises(ParameterError) as exc:
        ValveParameters().replace(d_r2="0.8 kg")
    main(["poles", "--set", "d_r2=0.8 kg"])
    assert str(exc.value) in capsys.readouterr().err
