"""`reliefvalve figures` for valves other than Table 3: pilot-stage changes, another rating, other
volumes.  Every figure is written, REPORT.md says the paper comparison does not apply where it
compares with Table 4, and every file follows the umask (0644 under 022)."""
import os
import stat

import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.cli import main
from test_figures_command import EXPECTED, table_shape_errors   # (same folder)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

VALVES = {
    "pilot preload x_0 = 3 mm": ["--set", "x_0=3mm"],
    "pilot spring k_2 = 30 N/mm": ["--set", "k_2=30N/mm"],
    "pilot seat d_2 = 2.5 mm": ["--set", "d_2=2.5mm"],
    "inlet volume V_A = 0.75 L": ["--set", "V_A=0.75L"],
    "small valve rated 40 L/min (file)": ["--params", os.path.join(ROOT, "examples", "small_valve.toml")],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(VALVES))
def test_figures_for_another_valve(name, tmp_path, capsys):
    out = tmp_path / "figs"
    old = os.umask(0o022)
    try:
        status = main(["figures", *VALVES[name], "--out", str(out), "--quiet"])
    finally:
        os.umask(old)
    err = capsys.readouterr().err
    assert status == 0, err
    # every figure but the one of the section about the paper's own numbers (Table 3 only)
    expected = [f for k, names in EXPECTED.items() if k != "calibration" for f in names] + ["REPORT.md"]
    for f in expected:
        assert (out / f).is_file(), f
        assert stat.S_IMODE(os.stat(out / f).st_mode) == 0o644, f
    report = (out / "REPORT.md").read_text()
    assert "**Parameter set differs from Table 3:**" in report
    assert "The comparison with the paper's Table 4 does not apply" in report
    assert "| Table 4 p_s |" not in report            # no Table 4 verdicts for another valve
    assert "does not apply to another parameter set" in report           # the calibration section
    assert table_shape_errors(report) == []
    if "40 L/min" in name:                            # its own rating in the headings and labels, not Table 3's
        assert "### Flow step 0 -> 40 L/min at 50 ms" in report and "0 -> 90 L/min" not in report
        assert "| value (this valve, 40 L/min) |" in report and "Table 3, 90 L/min" not in report


def test_the_valves_differ_from_table3():
    """Each case really is another valve (the file's rating included)."""
    small = ValveParameters.from_toml(os.path.join(ROOT, "examples", "small_valve.toml"))
    assert small.rated_flow == pytest.approx(40 / 60e3, rel=1e-12)
    assert {"d_1", "d_2", "V_A", "rated_flow"} <= set(small.differences())


@pytest.mark.slow
def test_circuit_dynamics_section_for_another_valve(tmp_path):
    """The section "The valve in its circuit: nonlinear dynamics" alone for the small valve (40 L/min,
    examples/small_valve.toml): no verdict rows and the paper's columns "do not apply", the step rows
    are simulate_step(..., circuit=) runs of this valve at its rated flow, both figures are written."""
    import numpy as np
    from reliefvalve_lti.circuit import Circuit
    from reliefvalve_lti.reproduction import Context
    from reliefvalve_lti.reproduction import circuit_dynamics as cd
    from reliefvalve_lti.reproduction.circuit import BORE, CHAMBER
    from reliefvalve_lti.simulation import WINDOW, simulate_step
    from reliefvalve_lti.units import to_mpa
    small = ValveParameters.from_toml(os.path.join(ROOT, "examples", "small_valve.toml"))
    ctx = Context(tmp_path, params=small, quiet=True)
    sec = cd.build(ctx)
    assert sec.verdicts == []
    assert "The comparison with the paper's response times and fluctuation amplitudes does not apply" in sec.body
    assert "does not apply |" in sec.body and "paper" not in sec.readme
    c = Circuit.equal_volume(small.V_A, line_diameter=BORE)
    r = simulate_step(small.replace(V_A=CHAMBER), model="contrast", flow=small.rated_flow, circuit=c, t_end=cd.STEP_END)
    m = r.metrics
    pump = float(np.ptp(r.p_pump[r.t >= r.t[-1] - WINDOW]))
    lumped = simulate_step(small, model="contrast")
    row = (f"| contrast (no R2), Fig. 17 | {m['reach_time'] * 1e3:.2f} ms | {lumped.metrics['reach_time'] * 1e3:.2f} ms "
           f"| does not apply | {to_mpa(m['ripple']):#.3g} MPa | {to_mpa(pump):#.3g} MPa |")
    assert row in sec.body, row
    for name in ("circuit_dynamics_steps.png", "circuit_dynamics_bifurcation.png"):
        assert (tmp_path / name).is_file() and name in sec.figures
    h = ctx.cache["circuit_dynamics"]["hysteresis"]
    assert h.params == small.replace(V_A=CHAMBER) and f"**{h.verdict}**" in sec.body
