"""Bad input across every subcommand: exit status 2, one line on stderr naming the culprit,
nothing on stdout, nothing written, nothing evaluated as code."""
import argparse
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


@pytest.mark.parametrize("extra, needle", [
    (["--line-length=-2m"], "--line-length: '-2m' must be positive"),
    (["--line-length", "2 L"], "--line-length: unit 'L'"),
    (["--line-length", "2m", "--line-diameter", "16"], "did you mean mm"),
    (["--line-diameter", "16mm"], "needs a line length"),
    (["--line-length", "2m", "--method", "Radau"], "--method: Radau simulates the isolated valve"),
    (["--line-length", "2m", "--line-model", "lossy"], "--line-model: invalid choice"),
])
@pytest.mark.parametrize("scenario", ["step", "ramp"])
def test_bad_line_options_of_simulate(scenario, extra, needle, capsys, tmp_path):
    """The line options of simulate step|ramp: exit 2, one line naming the option, no CSV or PNG written."""
    csv, png = tmp_path / "t.csv", tmp_path / "t.png"
    rc = main(["simulate", scenario, "--csv", str(csv), "--png", str(png)] + extra)
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1 and needle in err, err
    assert not csv.exists() and not png.exists()


def _commands_with(option):
    """The keys of SUBCOMMANDS whose (sub)parser has ``option``."""
    def sub(p):
        return next(a for a in p._actions if isinstance(a, argparse._SubParsersAction)).choices
    out = []
    for key in SUBCOMMANDS:
        words = key.split()
        p = sub(build_parser())[words[0]]
        for w in words[1:]:
            p = sub(p)[w]
        if any(option in a.option_strings for a in p._actions):
            out.append(key)
    return out


@pytest.mark.parametrize("cmd", _commands_with("--csv"))
def test_an_output_file_that_is_a_folder_is_refused_first(cmd, capsys, tmp_path, monkeypatch):
    """``--csv DIR``: one line naming the option, exit 2, before anything is computed."""
    monkeypatch.chdir(tmp_path)
    rc = main(SUBCOMMANDS[cmd] + ["--csv", str(tmp_path)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1, err
    assert f"--csv: {str(tmp_path)!r} is a folder" in err
    assert os.listdir(tmp_path) == []


def test_csv_option_exists_where_expected():
    assert {"poles", "simulate step", "sweep", "map", "hysteresis"} <= set(_commands_with("--csv"))


def test_fit_out_that_is_a_folder_is_refused(capsys, tmp_path):
    rc = main(["fit", str(tmp_path / "trace.csv"), "--free", "V_A", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--out: " in err and "is a folder" in err


def test_a_later_output_failing_leaves_not_even_the_first(capsys, tmp_path, monkeypatch):
    """simulate step --csv A --png B: B fails when written (after the checks); A is not left behind."""
    import reliefvalve_lti.plotting as plotting
    from reliefvalve_lti.errors import OutputError

    def fail(fig, path, **kw):
        raise OutputError(f"--png: {path!r} cannot be written: disk full")
    monkeypatch.setattr(plotting, "write_image", fail)
    rc = main(["simulate", "step", "--t-end", "0.06", "--csv", str(tmp_path / "a.csv"),
               "--png", str(tmp_path / "b.png")])
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if ln.startswith("reliefvalve: error:")]   # a first run also warns
    assert rc == 2 and len(errors) == 1 and "disk full" in errors[0], err             # that it compiles
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("text", [None, "# a README without the generated block\n"])
def test_figures_checks_its_readme_before_computing(text, capsys, tmp_path):
    readme = tmp_path / "README.md"
    if text is not None:
        readme.write_text(text)
    rc = main(["figures", "--only", "core", "--out", str(tmp_path / "out"), "--readme", str(readme)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--readme" in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv", [["locus", "--range", "0mm:1mm:5"], ["poles", "--set", "d_r2=0"]])
def test_a_non_positive_value_is_shown_as_a_number(argv, capsys):
    """The message shows the value as the user would write it (0.0), not numpy's repr."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "value 0.0" in err and "np." not in err, err


@pytest.mark.parametrize("cmd", ["sweep", "uncertainty", "recommend", "report"])
def test_a_flow_range_beyond_the_rating_is_refused_as_a_flow_is(cmd, capsys, tmp_path):
    """--flow-range up to 1000 L/min on a valve rated 90 L/min: refused like --flow 1000L/min
    (more than 4 times the rated flow), one line naming --flow-range, nothing written."""
    argv = SUBCOMMANDS[cmd] + ["--flow-range", "10:1000L/min"]
    if cmd in WRITES:
        argv += ["--out", str(tmp_path / "out")]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1, err
    assert "--flow-range: 1000 L/min is 11.1 times the rated flow 90 L/min" in err
    assert not (tmp_path / "out").exists()


def test_a_flow_range_beyond_the_rating_runs_when_allowed(capsys):
    rc = main(["sweep", "--param", "d_r2=0.5mm:1mm:2", "--flows", "2", "--flow-range", "10:400L/min",
               "--allow-implausible", "--json"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err


def test_a_warning_is_printed_once_per_command(capsys, tmp_path):
    """The small-opening warning of a flow range far above the rating is raised by two analyses of
    the report (modes and the loop view): one line."""
    rc = main(["report", "--flow-range", "10:2000L/min", "--allow-implausible", "--quiet",
               "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 0
    lines = [ln for ln in err.splitlines() if ln.startswith("reliefvalve: warning: the main opening is not small")]
    assert len(lines) == 1, err


def test_a_report_failing_late_removes_the_folder_it_created(capsys, tmp_path, monkeypatch):
    """An error after the output folder was made (here the orifice step of the report): the empty
    folder it created goes again; a folder that was there before stays."""
    import sys
    import reliefvalve_lti.valve_report  # noqa: F401  (the module, not the function of the same name)
    from reliefvalve_lti.errors import SimulationError

    def fail(*args, **kwargs):
        raise SimulationError("a late failure")
    monkeypatch.setattr(sys.modules["reliefvalve_lti.valve_report"], "recommend", fail)
    new, old = tmp_path / "new", tmp_path / "old"
    old.mkdir()
    for out in (new, old):
        assert main(["report", "--out", str(out), "--quiet"]) == 2
        assert "a late failure" in capsys.readouterr().err
    assert not new.exists() and old.is_dir() and not os.listdir(old)


def test_a_line_beyond_the_modal_accuracy_names_what_helps(capsys):
    """A 3 m line behind a 5 L source volume: the dissipative line's modes level off at 2.3 % error
    (above the 2 % target) however many are taken; the one line names the lossless line model,
    with which the same circuit is analysed."""
    rc = main(["circuit", "--line-length", "3m", "--source-volume", "5L"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "best 0.0228: the modal form of the dissipative line's friction has an error floor" in err
    assert "--line-model lossless" in err
    assert main(["circuit", "--line-length", "3m", "--source-volume", "5L", "--line-model", "lossless"]) == 0


@pytest.mark.parametrize("call, needle", [
    (lambda rv: rv.pressure_ripple(n_harmonics=0), "n_harmonics: 0 must be a whole number of harmonics"),
    (lambda rv: rv.bandwidth(omega_range=(10, 1)), "omega_range: (10, 1) must be two increasing positive"),
    (lambda rv: rv.approximation_errors(keys=["foo"]), "keys: ['foo'] not among the approximations eq29"),
    (lambda rv: rv.poles(rv.ValveParameters.batch(d_r2=[])), "ParameterBatch: no designs"),
    (lambda rv: rv.poles(circuit="2m"), "circuit: expected a Circuit, got str '2m'"),
    (lambda rv: rv.state_space(circuit="2m"), "circuit: expected a Circuit, got str '2m'"),
    (lambda rv: rv.valve_report(out=None), "--out: None is not a folder path"),
])
def test_library_bad_arguments_raise_the_package_s_errors(call, needle):
    """Arguments that used to end in an IndexError, numpy's 'Number of samples, -39' or a bare
    KeyError: a ReliefValveError naming the argument."""
    import reliefvalve_lti as rv
    from reliefvalve_lti.errors import ReliefValveError
    with pytest.raises(ReliefValveError) as exc:
        call(rv)
    assert needle in str(exc.value)


@pytest.mark.parametrize("call, needle", [
    (lambda rv: rv.immunity(band=(1e5, 1e4)), "band: (100000.0, 10000.0) must be two increasing positive"),
    (lambda rv: rv.classify(tol=-0.1), "tol: -0.1 must be a relative tolerance >= 0"),
    (lambda rv: rv.normalisation_curves(n=0), "n: 0 must be a whole number of points, at least 2"),
    (lambda rv: rv.recommend(min_damping=0.1, n_grid=1), "n_grid: 1 must be a whole number of diameters"),
])
def test_library_arguments_no_longer_accepted_silently(call, needle):
    """A reversed band gave the default band's value, a negative tolerance 'neither', n=0 and a
    one-point grid no error: now a ReliefValveError naming the argument."""
    import reliefvalve_lti as rv
    from reliefvalve_lti.errors import ReliefValveError
    with pytest.raises(ReliefValveError) as exc:
        call(rv)
    assert needle in str(exc.value)
