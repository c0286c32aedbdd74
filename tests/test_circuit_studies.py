"""Design studies of the valve in its circuit: line length and bore as axes of the map, the sweep,
the locus and the recommendation; the circuit options of the command line."""
import json

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.batch import evaluate_linear
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.errors import ParameterError, ReliefValveError
from reliefvalve_lti.linear_model import poles, state_space
from reliefvalve_lti.locus import parameter_locus
from reliefvalve_lti.lti import damping_ratio
from reliefvalve_lti.recommend import recommend
from reliefvalve_lti.stability_map import linear_stability_map
from reliefvalve_lti.study import axis_unit, axis_values, check_axis_values
from reliefvalve_lti.sweep import parameter_sweep

P = ValveParameters().replace(V_A=100e-6)          # the valve's own 100 mL inlet chamber
C = Circuit(line_length=1.0)                          # rigid 16 mm dissipative line (length replaced by the axes)
LENGTHS = np.array([0.4, 1.0, 2.5, 6.0])
D_R2 = np.array([0.5e-3, 0.9e-3, 1.6e-3])


def _direct(p, circuit, flow=None):
    """Least damping and largest real part of one design through control.interconnect (state_space)."""
    ev = state_space(p, circuit=circuit, flow=flow).poles()
    return float(np.min(damping_ratio(ev))), float(np.max(ev.real))


def test_map_over_line_length_matches_per_design_interconnect():
    """Each point of a map line length x d_r2 equals the per-design python-control model
    (valve and modal line joined by control.interconnect), to 1e-9."""
    m = linear_stability_map(P, x=("line_length", LENGTHS), y=("d_r2", D_R2), circuit=C, executor="serial")
    assert m.min_damping.shape == (3, 4) and m.x_unit == "m" and m.circuit is C
    for i, d in enumerate(D_R2):
        for j, L in enumerate(LENGTHS):
            z, mr = _direct(P.replace(d_r2=d), C.replace(line_length=L))
            assert m.min_damping[i, j] == pytest.approx(z, abs=1e-9)
            assert m.max_real_part[i, j] == pytest.approx(mr, rel=1e-7, abs=1e-6)
    # both stable and unstable designs in this small map (the quarter-wave coupling near the pilot mode)
    assert m.stable.any() and (~m.stable).any()
    d = m.to_dict()
    assert d["circuit"]["line_diameter"] == pytest.approx(0.016) and d["units"]["x"] == "m"


def test_map_is_independent_of_chunks_and_workers():
    """The chunked, threaded map (chunks sharing their lines through the modal-line cache) is
    identical, bit for bit, to one serial evaluation of all points."""
    kw = dict(x=("d_r2", D_R2), y=("line_length", LENGTHS), circuit=C)
    ref = linear_stability_map(P, executor="serial", chunk_size=10_000, **kw)
    for ex, cs in (("threads", 2), ("serial", 5)):
        m = linear_stability_map(P, executor=ex, chunk_size=cs, **kw)
        assert np.array_equal(m.min_damping, ref.min_damping)
        assert np.array_equal(m.least_damped_frequency, ref.least_damped_frequency)


def test_map_over_line_diameter_and_the_isolated_valve_unchanged():
    """A bore axis; and circuit=None gives exactly evaluate_linear of the isolated valve."""
    bores = np.array([10e-3, 16e-3, 25e-3])
    m = linear_stability_map(P, x=("line_diameter", bores), y=("d_r2", [0.8e-3]), circuit=Circuit(line_length=3.0),
                             executor="serial")
    for j, b in enumerate(bores):
        z, _ = _direct(P.replace(d_r2=0.8e-3), Circuit(line_length=3.0, line_diameter=b))
        assert m.min_damping[0, j] == pytest.approx(z, abs=1e-9)
    iso = linear_stability_map(P, x=("d_r2", D_R2), y=("flow", [90 / 60e3]), executor="serial")
    ref = evaluate_linear(ValveParameters.batch(P, d_r2=D_R2), flow=90 / 60e3)
    assert np.array_equal(iso.min_damping[0], ref["min_damping"]) and iso.circuit is None
    assert "circuit" not in iso.to_dict()


def test_circuit_axes_need_a_circuit_and_have_units():
    assert axis_unit("line_length") == "m" and axis_unit("line_diameter") == "m"
    assert axis_values("line_diameter", ["16 mm"])[1][0] == pytest.approx(0.016)
    with pytest.raises(ParameterError, match="line_length.*circuit"):
        linear_stability_map(P, x=("line_length", LENGTHS), y=("d_r2", D_R2))
    with pytest.raises(ParameterError, match="line_diameter"):
        parameter_sweep(P, name="line_diameter", values=[0.01, 0.02], flows=[1.5e-3])
    with pytest.raises(ReliefValveError, match="line_length"):
        parameter_locus(P, name="line_length", values=[0.5, 1.0])
    with pytest.raises(ParameterError, match="did you mean mm"):
        check_axis_values("line_diameter", np.array([16.0]), option="--x")
    with pytest.raises(ReliefValveError, match="line_lengths"):
        recommend(P, min_damping=0.0, line_lengths=[1.0, 2.0])


def test_sweep_over_line_length_with_flows():
    """Sweep of the line length over two flows: the worst case over the flows of each length is
    the smaller of the two per-design damping ratios."""
    flows = np.array([60 / 60e3, 90 / 60e3])
    s = parameter_sweep(P, name="line_length", values=LENGTHS[:3], flows=flows, circuit=C, executor="serial")
    assert set(s.metrics) == {"max_real_part", "min_damping", "least_damped_frequency"} and s.unit == "m"
    for j, L in enumerate(LENGTHS[:3]):
        zs = [_direct(P, C.replace(line_length=L), flow=q)[0] for q in flows]
        assert s.worst("min_damping")[j] == pytest.approx(min(zs), abs=1e-9)


def test_locus_over_line_length_finds_the_boundary():
    """Locus over the line length (every point with the same number of line modes): the
    stability boundary found by bisection is where the per-design largest real part changes sign."""
    loc = parameter_locus(P, name="line_length", values=np.linspace(0.5, 1.5, 6), circuit=C)
    assert loc.poles.shape == (6, 7 + 2 * loc.line_order) and loc.unit == "m"
    b = loc.stability_boundaries()
    assert b
    v = b[0]["value"]
    below = _direct(P, C.replace(line_length=v * (1 - 1e-4)))[1]
    above = _direct(P, C.replace(line_length=v * (1 + 1e-4)))[1]
    assert np.sign(below) != np.sign(above)
    assert loc.to_dict()["line_order"] == loc.line_order


def test_recommend_over_a_range_of_line_lengths():
    """The largest d_r2 stable at every length of 0.3-0.5 m (90 L/min): stable at all lengths,
    unstable at some length just above; re-checked per design."""
    lengths = [0.3, 0.4, 0.5]
    r = recommend(P, min_damping=0.0, circuit=C, line_lengths=lengths, flow_range=(1.5e-3, 1.5e-3), n_flows=1,
                  d_r2_range=(0.3e-3, 2.0e-3), n_grid=18)
    assert r.verified and r.limited_by == "requirement"
    z_rec = min(_direct(P.replace(d_r2=r.d_r2), C.replace(line_length=L))[0] for L in lengths)
    z_above = min(_direct(P.replace(d_r2=r.d_r2_above), C.replace(line_length=L))[0] for L in lengths)
    assert z_rec >= 0 > z_above
    assert r.achieved["min_damping"] == pytest.approx(z_rec, abs=1e-9)
    # one length alone admits at least as large an orifice as the worst case over the range
    r1 = recommend(P, min_damping=0.0, circuit=C.replace(line_length=0.3), flow_range=(1.5e-3, 1.5e-3), n_flows=1,
                   d_r2_range=(0.3e-3, 2.0e-3), n_grid=18)
    assert r1.d_r2 >= r.d_r2 - 1e-6
    assert r.to_dict()["line_lengths"] == lengths


# -- command line ---------------------------------------------------------------------------
def _run(capsys, argv):
    from reliefvalve_lti.cli import main
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_map_over_line_length_json_and_table(capsys):
    argv = ["map", "--x", "line_length=0.4m:6m:4:log", "--y", "d_r2=0.5mm:1.6mm:3", "--set", "V_A=100mL",
            "--quiet", "--executor", "serial"]
    rc, out, err = _run(capsys, argv + ["--json"])
    assert rc == 0, err
    d = json.loads(out)["linear"]
    assert d["x_name"] == "line_length" and d["x_values"][0] == pytest.approx(0.4)      # SI [m]
    ref = linear_stability_map(P, x=("line_length", np.geomspace(0.4, 6.0, 4)), y=("d_r2", np.linspace(0.5e-3, 1.6e-3, 3)),
                               circuit=C, executor="serial")
    np.testing.assert_allclose(d["min_damping"], ref.min_damping, rtol=0, atol=1e-12)
    rc, out, err = _run(capsys, argv)
    assert rc == 0 and "varied length x 16 mm bore" in out and "d_r2 x line_length" in out


def test_cli_line_options_on_the_analysis_subcommands(capsys, tmp_path):
    """poles, margins, locus, sweep, recommend with a line (and a [circuit] table file)."""
    rc, out, err = _run(capsys, ["poles", "--line-length", "2 m", "--set", "V_A=100mL", "--json"])
    assert rc == 0, err
    d = json.loads(out)
    ref = poles(P, circuit=Circuit(line_length=2.0))
    assert d["circuit"]["line_length"] == 2.0 and len(d["poles"]) == ref.size
    assert d["least_damping"] == pytest.approx(float(np.min(damping_ratio(ref))), abs=1e-9)
    f = tmp_path / "v.toml"
    f.write_text('V_A = "100 mL"\n[circuit]\nline_length = "2 m"\nline_diameter = "16 mm"\n')
    rc, out2, err = _run(capsys, ["poles", "--params", str(f), "--json"])
    assert rc == 0 and json.loads(out2)["poles"] == d["poles"]
    rc, out, err = _run(capsys, ["poles", "--params", str(f)])
    assert rc == 0 and "line 2 m x 16 mm bore" in out and "verdict: UNSTABLE" in out
    rc, out, err = _run(capsys, ["margins", "--params", str(f), "--model", "original"])
    assert rc == 0 and "Minor loop" in out and "UNSTABLE" in out
    rc, out, err = _run(capsys, ["locus", "--params", str(f), "--param", "line_length", "--range", "0.5m:1.5m:6"])
    assert rc == 0 and "stability boundary at line_length" in out
    rc, out, err = _run(capsys, ["sweep", "--params", str(f), "--param", "d_r2=0.5mm:1.6mm:3", "--flows", "1",
                                 "--flow", "90L/min", "--quiet", "--json"])
    assert rc == 0 and set(json.loads(out)["metrics"]) == {"max_real_part", "min_damping", "least_damped_frequency"}
    rc, out, err = _run(capsys, ["recommend", "--params", str(f), "--min-damping", "0", "--line-lengths",
                                 "0.3m,0.4m,0.5m", "--flow-range", "90:90L/min", "--flows", "1", "--grid", "18",
                                 "--d-r2-range", "0.3mm:2mm", "--json"])
    assert rc == 0, err
    rec = recommend(P, min_damping=0.0, circuit=Circuit(line_length=2.0), line_lengths=[0.3, 0.4, 0.5],
                    flow_range=(1.5e-3, 1.5e-3), n_flows=1, d_r2_range=(0.3e-3, 2e-3), n_grid=18)
    assert json.loads(out)["d_r2"] == pytest.approx(rec.d_r2, abs=1e-12)


@pytest.mark.parametrize("argv, culprit", [
    (["poles", "--line-length=-2m"], "--line-length"),
    (["poles", "--line-length", "2 L"], "--line-length"),
    (["poles", "--line-length", "2m", "--line-diameter", "16"], "did you mean mm"),
    (["poles", "--line-diameter", "16mm"], "needs a line length"),
    (["simulate", "step", "--line-length", "2m", "--method", "LSODA"], "--method"),
    (["simulate", "ramp", "--line-length=-2m"], "--line-length"),
    (["simulate", "step", "--line-length", "2m", "--line-diameter", "16"], "did you mean mm"),
    (["recommend", "--min-damping", "0", "--line-lengths", "1m,2m"], "--line-lengths"),
    (["condition", "--line-length", "2m"], "isolated valve"),
    (["static", "--source-volume", "1L"], "isolated valve"),
    (["coefficients", "--line-model", "lossless"], "isolated valve"),
])
def test_cli_bad_line_input_exits_2_with_one_line(capsys, argv, culprit):
    rc, out, err = _run(capsys, argv)
    assert rc == 2 and out == "" and err.count("\n") == 1 and culprit in err
