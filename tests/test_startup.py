"""Fast start: the package loads its names on first access (PEP 562), the CLI registers only
the subcommand it runs, and no run-time command imports sympy (the numeric functions of the
symbolic layer are generated into reliefvalve_lti/generated_expressions.py)."""
import json
import os
import subprocess
import sys

import pytest

import reliefvalve_lti
from reliefvalve_lti import cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAVY = ("sympy", "pint", "control", "scipy.optimize", "matplotlib", "numba")


def _loaded_after(code):
    """Run ``code`` in a fresh interpreter; return the heavy modules then in sys.modules."""
    probe = (f"import sys\n{code}\n"
             f"import json; print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))")
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_public_name_resolves():
    """Each name of __all__ loads from its submodule and is that submodule's object."""
    import importlib
    assert len(reliefvalve_lti.__all__) == len(set(reliefvalve_lti.__all__)), "a name is listed twice"
    for name in reliefvalve_lti.__all__:
        module = importlib.import_module(f"reliefvalve_lti.{reliefvalve_lti._WHERE[name]}")
        assert getattr(reliefvalve_lti, name) is getattr(module, name), name


def test_dir_lists_public_names_and_submodules():
    names = dir(reliefvalve_lti)
    assert set(reliefvalve_lti.__all__) <= set(names)
    assert {"symbolic", "generated_expressions", "units", "cli", "plotting", "reproduction"} <= set(names)


def test_unknown_attribute_raises_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        reliefvalve_lti.no_such_name  # noqa: B018


def test_submodules_load_on_attribute_access():
    assert reliefvalve_lti.symbolic.__name__ == "reliefvalve_lti.symbolic"


def test_import_loads_no_heavy_dependency():
    """``import reliefvalve_lti`` imports none of sympy, pint, python-control, scipy.optimize,
    matplotlib, numba."""
    assert _loaded_after("import reliefvalve_lti") == []


def test_function_named_like_its_module_stays_the_function():
    """``reliefvalve_lti.coefficients`` and ``.block_diagram`` are the functions (as with eager
    imports), also after their modules were imported by another route."""
    code = ("import reliefvalve_lti.coefficients, reliefvalve_lti.block_diagram\n"
            "import reliefvalve_lti as rv\n"
            "assert callable(rv.coefficients) and callable(rv.block_diagram)\n"
            "assert rv.coefficients()['omega_1'] > 0")
    assert _loaded_after(code) == []


@pytest.mark.parametrize("argv", [["--help"], ["operating-point", "--json"], ["coefficients"], ["poles"],
                                  ["coefficients", "--set", "d_r2=1.2", "--allow-implausible"],
                                  ["loops", "--json"]])
def test_cli_commands_import_no_heavy_dependency(argv):
    """The numeric commands run without sympy, pint (no unit in the command line), python-control,
    matplotlib or numba."""
    code = ("import contextlib, io\nfrom reliefvalve_lti.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()):\n    rc = main({argv!r})\nassert rc == 0, rc")
    assert _loaded_after(code) == []


def test_unit_strings_load_pint_on_demand():
    assert _loaded_after("from reliefvalve_lti import ValveParameters\nValveParameters().replace(d_r2='1.2 mm')") \
        == ["pint"]


def test_symbolic_display_is_the_command_that_imports_sympy():
    """Showing the derivation (the symbolic module) is what loads sympy."""
    assert "sympy" in _loaded_after("import reliefvalve_lti as rv\nrv.symbolic.table1()")


def test_command_table_matches_the_registrations():
    """cli.COMMANDS names, for each subcommand, the module that registers it."""
    from reliefvalve_lti.cli.common import common_parser
    found = {}
    for name in cli.MODULES:
        parser = cli._Parser(prog="reliefvalve")
        sub = parser.add_subparsers(dest="command", parser_class=cli._Parser)
        cli._modules((name,))[0].register(sub, common_parser())
        found.update({command: name for command in sub.choices})
    assert found == cli.COMMANDS


def test_one_module_parser_gives_the_same_subcommand_help():
    """The parser built for one command line shows that command's help exactly as the whole parser."""
    full = cli.build_parser()
    for command in ("poles", "simulate", "margins", "sweep"):
        part = cli._parser_for([command, "--help"])
        assert part._subparsers._group_actions[0].choices[command].format_help() == \
            full._subparsers._group_actions[0].choices[command].format_help()


@pytest.mark.parametrize("argv", [["--help"], ["--version"]])
def test_help_imports_neither_numpy_nor_the_simulator(argv):
    """``reliefvalve --help`` builds the whole parser from CLI modules whose top-level imports are
    light: no numpy, no simulation package (the solver defaults shown in the help come from
    ``reliefvalve_lti.solver_defaults``), no parameter module."""
    code = ("import contextlib, io, sys\nfrom reliefvalve_lti.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()) as out:\n    rc = main({argv!r})\n"
            "assert rc == 0, rc\n"
            "import json; print(json.dumps([m for m in ('numpy', 'reliefvalve_lti.simulation', "
            "'reliefvalve_lti.parameters', 'reliefvalve_lti.study') if m in sys.modules]))")
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []


def test_solver_defaults_are_the_simulators():
    """The light module's defaults are the very objects the simulator uses and documents."""
    from reliefvalve_lti import simulation, solver_defaults
    for name in solver_defaults.__all__:
        assert getattr(simulation, name) is getattr(solver_defaults, name), name
    assert simulation.DEFAULT_RTOL == 1e-6 and simulation.DEFAULT_DT_FIXED == 1e-6   # the paper's step, Sec. 5.1


def test_plot_axes_in_display_units_need_no_pint():
    """The design plots' axes (volumes in mL, diameters in mm, flows in L/min, stiffnesses in N/mm)
    convert with exact factors: drawing them does not import pint; the values are pint's."""
    code = ("from reliefvalve_lti.plotting.design import display\n"
            "v, lab = display('V_A', [1.5e-3])\nassert abs(v[0] - 1500.0) < 1e-9 and lab.endswith('[mL]'), (v, lab)\n"
            "v, lab = display('flow', [1.5e-3], 'm**3/s')\nassert abs(v[0] - 90.0) < 1e-12 and 'L/min' in lab\n"
            "v, lab = display('k_2', [4.0e4])\nassert v[0] == 40.0 and lab.endswith('[N/mm]'), lab\n"
            "display('d_r2', [0.8e-3]); display('m_1', [0.03]); display('rho', [870.0]); display('alpha', [0.3])")
    assert "pint" not in _loaded_after(code)
