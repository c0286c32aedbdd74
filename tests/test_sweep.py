"""Parameter sweeps and the orifice trade-off (reliefvalve_lti.sweep): per-design values against
the core's poles(), worst cases over the flows, the Table 3 findings, exports and the figure."""
import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, orifice_tradeoff, parameter_sweep
from reliefvalve_lti.errors import ReliefValveError, ParameterError
from reliefvalve_lti.linear_model import poles


@pytest.fixture(scope="module")
def sweep():
    return orifice_tradeoff(d_r2=np.linspace(0.2e-3, 2.0e-3, 10), flows=np.array([10.0, 50.0, 90.0, 120.0]) / 60e3,
                            executor="serial")


def test_sweep_worst_case_and_per_design_values(sweep):
    assert sweep.metrics["min_damping"].shape == (4, 10)
    z = np.empty((4, 10))
    for i, q in enumerate(sweep.flows):
        for j, d in enumerate(sweep.values):
            pl = poles(ValveParameters().replace(d_r2=d), flow=q)
            z[i, j] = np.min(-pl.real / np.abs(pl))
    np.testing.assert_allclose(sweep.metrics["min_damping"], z, rtol=1e-9)
    np.testing.assert_allclose(sweep.worst("min_damping"), z.min(axis=0), rtol=1e-9)
    np.testing.assert_array_equal(sweep.worst_flow("min_damping"), sweep.flows[np.argmin(z, axis=0)])
    np.testing.assert_array_equal(sweep.at_flow("min_damping", 90 / 60e3), sweep.metrics["min_damping"][2])


def test_tradeoff_findings_at_table3(sweep):
    """Computed findings: at Table 3 the smallest orifice is the least damped, the bandwidth of T
    grows with d_r2 and the high-frequency attenuation of T falls with it."""
    z = sweep.worst("min_damping")
    assert z[0] < 0 < z[1:].min()
    bw = sweep.worst("flow_bandwidth")
    assert bw[0] < bw[3] and bw[-1] > 2 * bw[0]
    imm = sweep.worst("flow_immunity")
    assert imm[1] > imm[-1] + 3.0


def test_sweep_any_parameter_and_errors():
    s = parameter_sweep(name="V_A", values=["20 mL", "1.5 L"], flows=[90 / 60e3], executor="serial")
    assert s.values == pytest.approx([20e-6, 1.5e-3])
    with pytest.raises(ParameterError, match="give the values"):
        parameter_sweep(name="V_A")
    with pytest.raises(ReliefValveError, match="no orifice R2"):
        parameter_sweep(name="d_r2", values=[1e-3], model="contrast")
    with pytest.raises(ParameterError, match="flows"):
        parameter_sweep(values=[1e-3], flows=[-1.0])


def test_tradeoff_plot_draws_the_worst_cases(sweep):
    axes, lines = sweep.plot()
    np.testing.assert_allclose(lines["min_damping"].get_ydata(), sweep.worst("min_damping"))
    np.testing.assert_allclose(lines["flow_bandwidth"].get_ydata(), sweep.worst("flow_bandwidth"))
    np.testing.assert_allclose(lines["min_damping@rated"].get_ydata(), sweep.at_flow("min_damping", 90 / 60e3))
    np.testing.assert_allclose(lines["min_damping"].get_xdata(), sweep.values * 1e3)
    assert "[mm]" in axes[2].get_xlabel()
    for ax in axes:
        assert ax.get_ylabel() and ax.get_title()
    import matplotlib.pyplot as plt
    plt.close("all")


def test_sweep_exports(sweep, tmp_path):
    d = sweep.to_dict()
    assert d["units"]["bandwidth"] == "rad/s" and d["unit"] == "m"
    np.testing.assert_array_equal(d["worst_case"]["min_damping"], sweep.worst("min_damping"))
    np.testing.assert_array_equal(d["worst_case"]["flow_bandwidth"], sweep.worst("flow_bandwidth"))
    text = sweep.to_csv(tmp_path / "s.csv")
    assert (tmp_path / "s.csv").read_text() == text
    lines = text.splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["d_r2", "flow", "main_open"] and len(lines) == 1 + 40
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    # long format, one row per (flow, value), SI: the values and the metrics round-trip
    np.testing.assert_allclose(rows[:, 0], np.tile(sweep.values, 4), rtol=1e-12)
    np.testing.assert_allclose(rows[:, 1], np.repeat(sweep.flows, 10), rtol=1e-12)
    np.testing.assert_allclose(rows[:, header.index("min_damping")], sweep.metrics["min_damping"].ravel(),
                               rtol=1e-9)


def test_tradeoff_plot_dashes_the_valve_s_own_rated_flow():
    """A valve rated 60 L/min: the dashed curves are at 60 L/min (its rating), not at 90."""
    import matplotlib.pyplot as plt
    from reliefvalve_lti import ValveParameters, orifice_tradeoff
    t = orifice_tradeoff(ValveParameters().replace(rated_flow="60 L/min"), d_r2=np.linspace(0.5e-3, 1.5e-3, 3),
                         flows=np.array([30.0, 60.0, 100.0]) / 60e3)
    axes, lines = t.plot()
    labels = [ln.get_label() for ln in axes[0].lines]
    assert any(lab.endswith("at 60 L/min") for lab in labels) and not any("90 L/min" in lab for lab in labels)
    np.testing.assert_array_equal(lines["min_damping@rated"].get_ydata(), t.at_flow("min_damping", 60 / 60e3))
    plt.close("all")
