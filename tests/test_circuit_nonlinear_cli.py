"""The simulator in the design studies and on the command line for the valve in its circuit:
the nonlinear map and sweep with a line (and a line axis), ``simulate step|ramp`` with the line
options, ``map --nonlinear`` with a line, a valve other than Table 3 in a line."""
import json
import math

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.batch import SIM_T_STEP, nonlinear_metrics, simulation_end_time
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.cli import main
from reliefvalve_lti.simulation import simulate_ramp, simulate_step
from reliefvalve_lti.stability_map import nonlinear_stability_map
from reliefvalve_lti.steady_state import operating_point
from reliefvalve_lti.sweep import parameter_sweep
from reliefvalve_lti.units import to_si

P = ValveParameters().replace(V_A=100e-6)               # the valve's own 100 mL inlet chamber
C = Circuit(line_length=1.0)                            # rigid 16 mm dissipative line
Q = 90 / 60e3
# a pilot stage other than Table 3 (d_2 3 -> 3.6 mm, k_2 40 -> 52 kN/m): settles behind a 1 m line
PILOT = P.replace(d_2=3.6e-3, k_2=52e3)
METRICS = ("ripple", "reach_time", "settling_time", "oscillation_frequency", "final_p_s")


def _run(capsys, argv):
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def _same(a, b):
    """Equal metrics (NaN where the metric is undefined in both)."""
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12, abs=1e-12)


@pytest.mark.slow
def test_nonlinear_map_with_line_axis_equals_point_by_point_simulations():
    """A 2 x 3 map (d_r2 x line_length) of the valve in its circuit: each point is
    simulate_step(..., circuit=) of that design and line (step 0 -> 90 L/min at 50 ms)."""
    lengths, d_r2 = [2.0, 5.0, 7.5], [0.6e-3, 1.2e-3]
    m = nonlinear_stability_map(P, x=("line_length", lengths), y=("d_r2", d_r2), circuit=C, t_end=0.15,
                                executor="serial")
    assert m.ok.all() and m.circuit is C
    for i, d in enumerate(d_r2):
        for j, L in enumerate(lengths):
            r = simulate_step(P.replace(d_r2=d), flow=Q, t_step=SIM_T_STEP, t_end=0.15,
                              circuit=C.replace(line_length=L))
            for k in ("ripple", "reach_time", "settling_time", "oscillation_frequency"):
                assert _same(getattr(m, k)[i, j], r.metrics[k]), (k, d, L)
    d = m.to_dict()
    assert d["circuit"]["line_length"] == 1.0 and d["x_name"] == "line_length"
    csv = m.to_csv().splitlines()
    assert csv[0].startswith("line_length,d_r2,ripple") and len(csv) == 7
    drawn = m.plot()
    ax = drawn["mesh"].axes
    assert "behind a line of varied length x 16 mm bore" in ax.get_title()
    import matplotlib.pyplot as plt
    plt.close(ax.figure)


def test_end_time_counts_the_line_volume():
    """Default end time with a line: the charging bound V_A p/(E Q) scaled by
    V_eq/V_A, V_eq = V_A + V_line (rigid pipe) + V_source (batch.simulation_end_time)."""
    c = Circuit(line_length=7.5, source_volume=0.5e-3)
    V_eq = P.V_A + math.pi * 0.016 ** 2 / 4 * 7.5 + 0.5e-3
    bound = V_eq * 0.98 * operating_point(P, flow=Q, warn=False).p_s / (P.E * Q)
    dur = max(0.2, math.ceil((4.0 * bound + 0.02) / 0.05 - 1e-9) * 0.05)
    assert simulation_end_time(P, flow=Q, circuit=c) == pytest.approx(SIM_T_STEP + dur, abs=1e-12)
    assert simulation_end_time(P, flow=Q) == pytest.approx(0.25, abs=1e-12)      # isolated: unchanged


def test_nonlinear_metrics_broadcast_a_batch_of_lines():
    """nonlinear_metrics: a circuit with a line_length array broadcasts against the designs,
    each entry equal to its own simulate_step run."""
    out = nonlinear_metrics(PILOT, flow=Q, t_end=0.12, circuit=Circuit(line_length=np.array([1.0, 3.0])))
    assert out["ripple"].shape == (2,) and out["sim_ok"].all()
    for j, L in enumerate([1.0, 3.0]):
        r = simulate_step(PILOT, flow=Q, t_step=SIM_T_STEP, t_end=0.12, circuit=C.replace(line_length=L))
        for k in METRICS:
            assert _same(out[k][j], r.metrics[k]), (k, L)


def test_sweep_nonlinear_with_a_line():
    """parameter_sweep(nonlinear=True, circuit=): the coupled poles and the simulated step of the
    valve in its circuit (nonlinear_metrics at every (value, flow))."""
    s = parameter_sweep(PILOT, name="line_length", values=[1.0, 2.0], flows=[Q], circuit=C, nonlinear=True,
                        executor="serial")
    assert {"min_damping", "ripple", "reach_time", "final_p_s"} <= set(s.metrics)
    ref = nonlinear_metrics(PILOT, flow=Q, circuit=Circuit(line_length=np.array([1.0, 2.0])))
    for k in METRICS:
        for j in range(2):
            assert _same(s.metrics[k][0, j], ref[k][j]), k


def test_cli_simulate_step_with_a_line_matches_the_library(capsys):
    """simulate step --line-length 7.5m --json: final p_s and the pump-pressure trace as the library's."""
    rc, out, err = _run(capsys, ["simulate", "step", "--line-length", "7.5m", "--set", "V_A=100mL",
                                 "--t-end", "80ms", "--json"])
    assert rc == 0, err
    d = json.loads(out)
    r = simulate_step(P, t_end=0.08, circuit=Circuit(line_length=7.5))
    # "100mL" goes through the unit registry (V_A within 1 ulp of 1e-4 m^3): agreement to 1e-9
    assert d["metrics"]["final_p_s"] == pytest.approx(r.metrics["final_p_s"], rel=1e-9)
    assert d["traces"]["p_pump"][-1] == pytest.approx(r.p_pump[-1], rel=1e-9)
    assert d["traces"]["p_s"][-1] == pytest.approx(r.p_s[-1], rel=1e-9)
    assert d["circuit"]["line_length"] == 7.5 and d["units"]["p_pump"] == "Pa"
    for k in ("main_seat_impacts", "pilot_seat_impacts", "chatter", "dominant_frequency"):
        assert k in d["metrics"]


def test_cli_simulate_table_csv_and_png_with_a_line(capsys, tmp_path):
    """The table shows final_p_pump (mean over the last 20 ms) beside final_p_s, the impact counts
    and chatter; the CSV has the p_pump column; the PNG is written."""
    csv, png = tmp_path / "t.csv", tmp_path / "t.png"
    rc, out, err = _run(capsys, ["simulate", "step", "--set", "V_A=100mL", "--set", "d_2=3.6mm", "--set",
                                 "k_2=52kN/m", "--line-length", "1 m", "--t-end", "300ms", "--csv", str(csv),
                                 "--png", str(png)])
    assert rc == 0, err
    r = simulate_step(PILOT, t_end=0.3, circuit=C)
    tail = r.t >= r.t[-1] - 0.02
    rows = {ln.split()[0]: ln.split()[1:] for ln in out.splitlines() if ln.strip()}
    assert float(rows["final_p_pump"][0]) == pytest.approx(r.p_pump[tail].mean() / 1e6, rel=1e-3)
    assert float(rows["final_p_s"][0]) == pytest.approx(r.metrics["final_p_s"] / 1e6, rel=1e-3)
    assert "main_seat_impacts" in rows and rows["chatter"][0] == "no"
    assert "behind a line 1 m x 16 mm bore" in out
    head = csv.read_text().splitlines()[0]
    assert head.startswith("t [s],flow [m^3/s],p_s [Pa],p_pump [Pa]")
    assert png.stat().st_size > 10_000


def test_non_table3_pilot_in_a_line_settles_at_its_steady_state():
    """A pilot stage other than Table 3 behind a 1 m line settles at the steady state of the
    valve (operating_point p_s; the line carries the same flow), within 0.1 %."""
    r = simulate_step(PILOT, t_end=0.3, circuit=C)
    p_op = operating_point(PILOT, flow=Q, warn=False).p_s
    assert r.metrics["final_p_s"] == pytest.approx(p_op, rel=1e-3)
    assert r.metrics["chatter"] == 0.0
    assert abs(p_op - operating_point(P, flow=Q, warn=False).p_s) > 1e6      # the pilot change is visible


def test_cli_simulate_ramp_with_a_line(capsys):
    """simulate ramp --line-length: the library's simulate_ramp(..., circuit=)."""
    rc, out, err = _run(capsys, ["simulate", "ramp", "--set", "V_A=100mL", "--line-length", "1m",
                                 "--t-ramp", "50ms", "--t-hold", "30ms", "--json"])
    assert rc == 0, err
    from reliefvalve_lti.cli import build_parser
    from reliefvalve_lti.cli.common import resolve
    p_cli, _ = resolve(build_parser().parse_args(["simulate", "ramp", "--set", "V_A=100mL", "--line-length", "1m"]))
    r = simulate_ramp(p_cli, t_ramp=0.05, t_hold=0.03, circuit=C)      # the CLI's V_A (one ulp off 1e-4 m^3)
    d = json.loads(out)
    assert d["metrics"]["final_p_s"] == pytest.approx(r.metrics["final_p_s"], rel=1e-9)
    assert d["traces"]["p_pump"][-1] == pytest.approx(r.p_pump[-1], rel=1e-9)


def test_cli_map_nonlinear_with_a_line_matches_the_library(capsys, tmp_path):
    """map --nonlinear --line-length: the ripple map's CSV is nonlinear_stability_map(..., circuit=)."""
    f = tmp_path / "m.csv"
    rc, out, err = _run(capsys, ["map", "--x", "line_length=1:3:2", "--y", "d_r2=0.6mm:1.2mm:2", "--set",
                                 "V_A=100mL", "--line-length", "1m", "--nonlinear", "--quiet", "--executor", "serial",
                                 "--csv", str(f)])
    assert rc == 0, err
    assert "largest ripple" in out and "behind a line of varied length" in out
    got = np.genfromtxt(tmp_path / "m_nonlinear.csv", delimiter=",", names=True)
    # the library with the CLI's parsed values (the chattering points amplify a 1-ulp change of V_A)
    p = ValveParameters().replace(V_A=to_si("V_A", "100mL", "m**3"))
    m = nonlinear_stability_map(p, x=("line_length", np.unique(got["line_length"])),
                                y=("d_r2", np.unique(got["d_r2"])), circuit=C, executor="serial")
    want = np.genfromtxt(m.to_csv().splitlines(), delimiter=",", names=True)
    assert got.dtype.names == want.dtype.names and got.size == 4
    for k in got.dtype.names:
        np.testing.assert_allclose(got[k], want[k], rtol=1e-12, equal_nan=True)
