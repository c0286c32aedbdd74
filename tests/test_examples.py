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
    assert "meets min damping >= 0.107" in out[0]
    # checked directly: the recommendation meets the requirement, 5 % above it does not
    assert out[1].endswith("(meets 0.107)") and out[2].endswith("(misses 0.107)")


def test_table3_file_is_table3():
    p = ValveParameters.from_toml(os.path.join(EX, "table3.toml"))
    base = ValveParameters()
    for name, (a, b) in p.differences(base).items():
        assert a == pytest.approx(b, rel=1e-12), name


def test_small_orifice_file(capsys):
    assert main(["params", "--json", "--params", os.path.join(EX, "small_orifice.toml"), "--set", "d_r2=0.6mm"]) == 0
    import json
    d = json.loads(capsys.readouterr().out)
    assert d["parameters"]["d_r2"] == pytest.approx(0.6e-3) and d["parameters"]["V_A"] == pytest.approx(0.5e-3)
    assert d["flow"] == pytest.approx(1e-3)


def test_readme_library_example_runs():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        text = fh.read()
    code = text.split("## Library example", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["op"].main_open and ns["rec"].d_r2 == pytest.approx(0.7078e-3, rel=1e-3)
    assert ns["m"].min_damping.shape == (100, 100)
    plt.close("all")
