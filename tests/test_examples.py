"""The example design script and parameter files run as documented."""
import os
import runpy

import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.cli import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")


def test_choose_orifice_script(capsys):
    mod = runpy.run_path(os.path.join(EX, "choose_orifice.py"))
    assert mod["main"]([]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("drill d_r2 = 0.65 mm +/- 0.01 mm")
    # checked directly: both ends of the band (0.64, 0.66 mm) meet the requirement, the upper end of
    # the next size's band (0.71 mm) does not
    assert out[1].startswith("d_r2 = 0.640 mm") and out[1].endswith("(meets 0.107)")
    assert out[2].startswith("d_r2 = 0.660 mm") and out[2].endswith("(meets 0.107)")
    assert out[3].startswith("d_r2 = 0.710 mm") and out[3].endswith("(misses 0.107)")


def test_choose_orifice_script_exits_1_when_no_size_meets(capsys):
    mod = runpy.run_path(os.path.join(EX, "choose_orifice.py"))
    assert mod["main"]([os.path.join(EX, "table3.toml"), "0.2"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("no available size") and "the best worst-case damping is" in out[0]


def test_table3_file_is_table3():
    """The example file spells Table 3 in mL, mm^2, um, L/min: read back, it is Table 3 exactly (a report
    from it says 'exactly Table 3', not that V_A = 0.0015 differs from 0.0015)."""
    p = ValveParameters.from_toml(os.path.join(EX, "table3.toml"))
    assert p.differences() == {} and p == ValveParameters()


def test_small_orifice_file(capsys):
    assert main(["params", "--json", "--params", os.path.join(EX, "small_orifice.toml"), "--set", "d_r2=0.6mm"]) == 0
    import json
    d = json.loads(capsys.readouterr().out)
    assert d["parameters"]["d_r2"] == pytest.approx(0.6e-3) and d["parameters"]["V_A"] == pytest.approx(0.5e-3)
    assert d["flow"] == pytest.approx(1e-3)


def _python_block(text, after):
    """The first ```python block after the heading text ``after``."""
    return text.split(after, 1)[1].split("```python", 1)[1].split("```", 1)[0]


def test_readme_library_example_runs(capsys):
    """The README's short example: the operating point at the rated 90 L/min (p_s = 23.12 MPa,
    report row "Table 4 p_s"), the main stage open, and the recommended d_r2 (0.7078 mm, as
    `reliefvalve recommend --min-damping 0.107 --flow-range 30:120L/min`)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        code = _python_block(fh.read(), "## Library example")
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["op"].main_open and ns["op"].p_s == pytest.approx(23.12e6, rel=2e-4)
    assert ns["rec"].d_r2 == pytest.approx(0.7078e-3, rel=1e-3)
    assert capsys.readouterr().out.splitlines()[0].startswith("23.1")
    plt.close("all")


def test_getting_started_library_example_runs():
    """The longer tour on docs/getting_started.md (it was the README's example) runs as printed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(os.path.join(ROOT, "docs", "getting_started.md"), encoding="utf-8") as fh:
        code = _python_block(fh.read(), "## From Python")
    ns = {}
    exec(compile(code, "getting_started.md", "exec"), ns)
    assert ns["op"].main_open and ns["rec"].d_r2 == pytest.approx(0.7078e-3, rel=1e-3)
    assert ns["m"].min_damping.shape == (100, 100)
    plt.close("all")
