"""Chatter, seat impacts and the dominant frequency in the design studies (sweep, map,
uncertainty): the batch metrics against single runs of the simulator, the worst case over the
flows, the Wilson interval of P(chatter), the CSV / JSON keys and the CLI columns.

The chattering design is the one of ``tests/test_stops.py``: the contrast valve with
V_A = 15 mL at 30 L/min (its pilot hits its seat every cycle); Table 3's V_A = 1.5 L does not
chatter there."""
import json
import math

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, batch
from reliefvalve_lti.units import from_lpm

SMALL, LARGE = 15e-6, 1.5e-3
Q30 = from_lpm(30.0)


@pytest.fixture(scope="module")
def two_volumes():
    return batch.nonlinear_metrics(ValveParameters.batch(V_A=[SMALL, LARGE]), flow=Q30, model="contrast")


def test_nonlinear_metrics_carry_chatter_like_single_runs(two_volumes):
    """Each key of NONLINEAR_METRICS is returned; the impact counts, the chatter flag and the
    dominant frequency equal those of simulate_step run to the same end time."""
    from reliefvalve_lti.simulation import simulate_step
    out = two_volumes
    assert set(out) == set(batch.NONLINEAR_METRICS)
    te = batch.simulation_end_time(ValveParameters.batch(V_A=[SMALL, LARGE]), flow=Q30)
    for k, va in enumerate((SMALL, LARGE)):
        m = simulate_step(ValveParameters(V_A=va), model="contrast", flow=Q30, t_end=float(te[k])).metrics
        for key in ("main_seat_impacts", "pilot_seat_impacts", "chatter"):
            assert out[key][k] == m[key], (va, key)
        if math.isnan(m["dominant_frequency"]):
            assert math.isnan(out["dominant_frequency"][k])
        else:
            assert out["dominant_frequency"][k] == pytest.approx(m["dominant_frequency"], rel=1e-9)
    assert list(out["chatter"]) == [1.0, 0.0]
    assert out["pilot_seat_impacts"][0] >= 50                  # every cycle (tests/test_stops.py: 63)
    # the chattering run's spectral peak is its sustained oscillation (zero crossings), within 0.5 %
    assert out["dominant_frequency"][0] == pytest.approx(out["oscillation_frequency"][0], rel=5e-3)


def test_metric_info_describes_the_new_metrics():
    from reliefvalve_lti.simulation.metrics import CHATTER_IMPACTS, METRIC_UNITS
    for key in ("dominant_frequency", "main_seat_impacts", "pilot_seat_impacts"):
        assert batch.METRIC_INFO[key][0] == METRIC_UNITS[key]
    assert f" {CHATTER_IMPACTS} or more times" in batch.METRIC_INFO["chatter"][1]
    assert batch.METRIC_INFO["chatter"][2] == "max"            # any chattering flow makes the worst case


def test_sweep_worst_case_chatters_if_any_flow_does(tmp_path):
    """V_A swept at two flows: the small volume chatters at 30 L/min; the worst case over the
    flows is the largest flag, the CSV and JSON hold the new columns."""
    from reliefvalve_lti.sweep import parameter_sweep
    res = parameter_sweep(ValveParameters(), name="V_A", values=[SMALL, LARGE], flows=[Q30, from_lpm(90.0)],
                          model="contrast", nonlinear=True, progress=False)
    ch = res.metrics["chatter"]
    assert ch.shape == (2, 2) and ch[0, 0] == 1.0              # (flow, value)
    assert list(res.worst("chatter")) == [float(np.nanmax(ch[:, 0])), float(np.nanmax(ch[:, 1]))]
    assert res.worst("chatter")[0] == 1.0 and res.worst("pilot_seat_impacts")[0] >= 50
    d = res.to_dict()
    assert d["units"]["chatter"] == "1" and d["units"]["pilot_seat_impacts"] == "count"
    assert d["worst_case"]["chatter"][0] == 1.0
    res.to_csv(tmp_path / "s.csv")
    header = (tmp_path / "s.csv").read_text().splitlines()[0].split(",")
    assert {"chatter", "dominant_frequency", "pilot_seat_impacts", "main_seat_impacts"} <= set(header)


def test_nonlinear_map_holds_chatter(tmp_path):
    from reliefvalve_lti.stability_map import nonlinear_stability_map
    nm = nonlinear_stability_map(ValveParameters(), x=("V_A", [SMALL, LARGE]), y=("flow", [Q30]), model="contrast",
                                 progress=False)
    assert nm.chatter.tolist() == [[True, False]]
    assert nm.chatter_fraction == 0.5
    assert nm.pilot_seat_impacts[0, 0] >= 50
    d = nm.to_dict()
    assert d["chatter"] == [[1.0, 0.0]] and d["units"]["dominant_frequency"] == "rad/s"
    nm.to_csv(tmp_path / "m.csv")
    header = (tmp_path / "m.csv").read_text().splitlines()[0].split(",")
    assert "chatter" in header and "pilot_seat_impacts" in header


def test_probability_of_chatter_and_its_wilson_interval():
    """P(chatter) counts the flags over the completed runs; the interval is Wilson's score
    interval (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    from reliefvalve_lti.uncertainty import UncertaintyResult
    c = np.array([[1.0, 0.0, 1.0, np.nan], [0.0, 0.0, 0.0, 0.0]])
    res = UncertaintyResult(d_r2=np.array([0.4e-3, 0.8e-3]), names=["E"], factors=np.ones((4, 1)),
                            metrics={"min_damping": np.zeros((2, 4)), "max_real_part": -np.ones((2, 4)),
                                     "chatter": c}, flows=np.array([Q30]), seed=0)
    p, lo, hi = res.probability_chatter()
    assert p.tolist() == [pytest.approx(2 / 3), 0.0]
    z, n = 1.959964, 3
    centre = (2 / 3 + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(2 / 9 / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert lo[0] == pytest.approx(centre - half) and hi[0] == pytest.approx(centre + half)
    assert lo[1] == 0.0 and hi[1] == pytest.approx(z * z / (4 + z * z))    # Wilson at 0 of 4: 0.490
    assert res.to_dict()["probability_chatter"][0] == pytest.approx(2 / 3)


def test_probability_of_chatter_needs_the_simulator():
    from reliefvalve_lti.errors import ReliefValveError
    from reliefvalve_lti.uncertainty import uncertainty_study
    res = uncertainty_study(ValveParameters(), d_r2=[0.8e-3], samples=4, seed=1, progress=False)
    with pytest.raises(ReliefValveError, match="nonlinear=True"):
        res.probability_chatter()
    assert "probability_chatter" not in res.to_dict()


def test_uncertainty_study_keeps_the_step_metrics():
    from reliefvalve_lti.uncertainty import NONLINEAR_KEYS, uncertainty_study
    res = uncertainty_study(ValveParameters(V_A=SMALL), d_r2=[0.8e-3], samples=4, seed=3, flows=[Q30],
                            nonlinear=True, sim_flow=Q30, progress=False)
    assert set(NONLINEAR_KEYS) <= set(res.metrics)
    assert res.metrics["chatter"].shape == (1, 4)
    p, lo, hi = res.probability_chatter()
    assert p[0] == float(np.mean(res.metrics["chatter"][0] == 1.0))
    assert lo[0] <= p[0] <= hi[0]


def test_cli_sweep_and_map_show_chatter(capsys):
    from reliefvalve_lti.cli import main
    assert main(["sweep", "--param", "V_A=15mL:1.5L:2", "--flows", "1", "--flow-range", "30L/min:30L/min",
                 "--model", "contrast", "--nonlinear", "--quiet"]) == 0
    out = capsys.readouterr().out
    lines = [ln.split() for ln in out.splitlines()]
    header = next(ln for ln in lines if ln and ln[0] == "V_A")
    assert header[-1] == "chatters"
    rows = [ln for ln in lines if ln and ln[0] in ("15", "1500")]
    assert [r[-1] for r in rows] == ["yes", "no"]
    assert main(["map", "--x", "V_A=15mL:1.5L:2", "--y", "flow=30L/min:40L/min:2", "--model", "contrast",
                 "--nonlinear", "--json", "--quiet"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["nonlinear"]["chatter"][0][0] == 1.0 and d["nonlinear"]["units"]["chatter"] == "1"


def test_results_file_of_fewer_step_metrics_is_refused(tmp_path, monkeypatch):
    """A results file written when the studies kept fewer step metrics (an earlier version) is
    refused instead of resuming chunks that lack the new keys; a linear study's file is unaffected."""
    from reliefvalve_lti.errors import ReliefValveError
    from reliefvalve_lti.study import run_points
    base, path = ValveParameters(), tmp_path / "nl.jsonl"
    kw = dict(fields={"V_A": np.array([LARGE])}, flows=np.array([Q30]), task="nonlinear", model="contrast",
              results_file=path, study={"kind": "test"}, progress=False, executor="serial")
    old = ("reach_time", "settling_time", "ripple", "oscillation_frequency", "final_p_s", "sim_ok")
    with monkeypatch.context() as m:
        m.setattr(batch, "NONLINEAR_METRICS", old)
        assert set(run_points(base, **kw)) == set(old)
    with pytest.raises(ReliefValveError, match="different study"):
        run_points(base, **kw)
    lin = dict(kw, task="linear", results_file=tmp_path / "lin.jsonl")
    first = run_points(base, **lin)
    with monkeypatch.context() as m:
        m.setattr(batch, "NONLINEAR_METRICS", old)
        again = run_points(base, **lin)                         # resumed: every chunk from the file
    assert again["min_damping"].tolist() == first["min_damping"].tolist()
