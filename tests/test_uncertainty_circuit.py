"""The uncertainty study of the valve in its circuit: every sample is the coupled valve + line
model (checked sample by sample against ``evaluate_linear`` with that sample's valve and line),
factors on the line's length, the simulator behind the line, and the CLI's line options."""
import json

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, batch
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.cli import main
from reliefvalve_lti.errors import ParameterError
from reliefvalve_lti.uncertainty import (DEFAULT_DISTRIBUTIONS, Uniform, apply_factors, uncertainty_study)

VALVE = ValveParameters(V_A=100e-6)
"""The valve's own inlet chamber behind a line (100 mL; Table 3 otherwise)."""
LINE = Circuit(line_length=2.0)
DISTS = dict(DEFAULT_DISTRIBUTIONS, line_length=Uniform(0.8, 1.2))


def _sample(res, k, i):
    """Candidate k, sample i as (valve, circuit), rebuilt from the sampled factors."""
    names = list(res.names)
    valve_idx = [j for j, nm in enumerate(names) if nm != "line_length"]
    p = apply_factors(res.params, [names[j] for j in valve_idx], res.factors[i:i + 1, valve_idx],
                      extra={"d_r2": [res.d_r2[k]]})[0]
    f_len = res.factors[i, names.index("line_length")] if "line_length" in names else 1.0
    return p, Circuit(line_length=LINE.line_length * f_len)


@pytest.fixture(scope="module")
def study():
    return uncertainty_study(VALVE, d_r2=[0.8e-3, 1.6e-3], samples=12, seed=5, circuit=LINE, distributions=DISTS,
                             progress=False)


def test_each_sample_is_the_coupled_model_of_its_valve_and_line(study):
    res = study
    assert res.circuit is LINE and "line_length" in res.names
    lengths = res.factors[:, res.names.index("line_length")]
    assert lengths.min() >= 0.8 and lengths.max() <= 1.2 and np.ptp(lengths) > 0.2
    for k, i in ((0, 0), (1, 7), (0, 11)):
        p, c = _sample(res, k, i)
        ref = batch.evaluate_linear(p, flow=VALVE.rated_flow, circuit=c)
        assert res.metrics["min_damping"][k, i] == pytest.approx(float(ref["min_damping"]), rel=1e-12, abs=1e-15)
        assert res.metrics["max_real_part"][k, i] == pytest.approx(float(ref["max_real_part"]), rel=1e-12)
    # the line's lightly damped wave modes: smaller damping than the isolated valve's in every sample
    iso = uncertainty_study(VALVE, d_r2=[0.8e-3, 1.6e-3], samples=12, seed=5, progress=False)
    assert np.all(res.metrics["min_damping"] < iso.metrics["min_damping"][:, :])
    d = res.to_dict()
    assert d["circuit"]["line_length"] == 2.0 and "circuit" not in iso.to_dict()


def test_line_factor_needs_a_circuit_and_one_circuit():
    with pytest.raises(ParameterError, match="line_length is a factor on the inlet line; it needs circuit="):
        uncertainty_study(VALVE, d_r2=[0.8e-3], samples=4, distributions=DISTS, progress=False)
    with pytest.raises(ParameterError, match="one circuit"):
        uncertainty_study(VALVE, d_r2=[0.8e-3], samples=4, circuit=Circuit(line_length=[1.0, 2.0]), progress=False)


def test_simulated_samples_behind_the_line():
    """With nonlinear=True each sample is simulated behind its line: the batch metrics equal a
    single simulate_step of that sample's valve and line, run to the same end time."""
    from reliefvalve_lti.simulation import simulate_step
    res = uncertainty_study(VALVE, d_r2=[0.8e-3], samples=3, seed=2, circuit=LINE, distributions=DISTS,
                            nonlinear=True, progress=False)
    for i in range(3):
        p, c = _sample(res, 0, i)
        te = float(batch.simulation_end_time(p, flow=VALVE.rated_flow, circuit=c))
        m = simulate_step(p, flow=VALVE.rated_flow, circuit=c, t_step=batch.SIM_T_STEP, t_end=te).metrics
        assert res.metrics["ripple"][0, i] == pytest.approx(m["ripple"], rel=1e-6)
        assert res.metrics["chatter"][0, i] == m["chatter"]
        assert res.metrics["pilot_seat_impacts"][0, i] == m["pilot_seat_impacts"]


def test_cli_uncertainty_with_a_line(capsys):
    argv = ["uncertainty", "--samples", "6", "--seed", "5", "--d-r2", "0.8mm", "--line-length", "2m",
            "--set", "V_A=100mL", "--line-length-tolerance", "0.2", "--quiet"]
    assert main(argv + ["--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["circuit"]["line_length"] == 2.0 and "line_length" in d["names"]
    lib = uncertainty_study(VALVE, d_r2=[0.8e-3], samples=6, seed=5, circuit=LINE, distributions=DISTS,
                            progress=False)
    # the same numbers (to the ulp of V_A that the CLI's "100mL" and 100e-6 may differ by)
    assert np.allclose(d["metrics"]["min_damping"], lib.metrics["min_damping"], rtol=1e-9, atol=1e-15)
    assert main(argv) == 0
    assert "behind a line 2 m x 16 mm bore" in capsys.readouterr().out


@pytest.mark.parametrize("extra, needle", [
    (["--line-length-tolerance", "0.1"], "--line-length-tolerance: needs a line"),
    (["--line-length", "2m", "--line-length-tolerance", "1.5"], "must be a fraction between 0 and 1"),
    (["--line-length", "2m", "--line-length-tolerance", "x"], "must be a fraction between 0 and 1"),
    (["--line-length=-2m"], "--line-length: '-2m' must be positive"),
])
def test_cli_uncertainty_bad_line_options(extra, needle, capsys):
    assert main(["uncertainty", "--samples", "4", "--quiet"] + extra) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and needle in err, err
