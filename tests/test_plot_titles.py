"""Plot titles name the valve: variant, flow and the parameters changed from Table 3
(reliefvalve_lti.plotting.titles.case_title), for the Bode, pole-zero, locus, step and map plots."""
import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from reliefvalve_lti import ValveParameters  # noqa: E402
from reliefvalve_lti.plotting.titles import case_title, changed_parameters  # noqa: E402
from reliefvalve_lti.units import from_lpm  # noqa: E402


@pytest.fixture(autouse=True)
def close_all():
    yield
    plt.close("all")


@pytest.mark.parametrize("params, kw, expected", [
    (ValveParameters(d_r2=0.6e-3), dict(model="original", flow=1.5e-3), "original valve, 90 L/min, d_r2 = 0.6 mm"),
    (None, dict(model="contrast", flow=from_lpm(40.0)), "contrast valve (no R2), 40 L/min, Table 3"),
    # the contrast valve has no R2: its diameter is not "changed" for it
    (ValveParameters(d_r2=0.6e-3), dict(model="contrast"), "contrast valve (no R2), Table 3"),
    # Table 3's units: mL for volumes, N/mm for springs, MPa for the bulk modulus
    (ValveParameters(V_A=0.75e-3, k_2=30e3, E=1.2e9), dict(flow=1.5e-3),
     "90 L/min, k_2 = 30 N/mm, V_A = 750 mL, E = 1200 MPa"),
    (ValveParameters(V_A=0.75e-3, k_2=30e3, E=1.2e9, d_r2=1e-3), dict(max_changes=2),
     "k_2 = 30 N/mm, V_A = 750 mL, 2 more changed"),
    (ValveParameters(d_r2=0.6e-3), dict(model="original", exclude=("d_r2",)), "original valve, Table 3 otherwise"),
    (ValveParameters(rated_flow=from_lpm(40.0)), dict(flow=from_lpm(40.0)), "40 L/min, Table 3"),
])
def test_case_title(params, kw, expected):
    assert case_title(params, **kw) == expected


def test_changed_parameters_in_field_order():
    p = ValveParameters(d_r2=0.6e-3, x_0=3e-3, delta_1=5e-6)
    assert changed_parameters(p) == ["x_0 = 3 mm", "delta_1 = 5 um", "d_r2 = 0.6 mm"]


def test_step_plot_title_names_scenario_valve_and_change():
    from reliefvalve_lti.simulation import simulate_step, simulate_ramp
    r = simulate_step(ValveParameters(d_r2=0.6e-3), dt_out=1e-3)
    lines = r.plot()
    assert lines["p_s"].axes.get_title() == "step 0 -> 90 L/min: original valve, d_r2 = 0.6 mm"
    r = simulate_ramp(model="contrast", t_ramp=0.2, t_hold=0.02, dt_out=1e-3)
    lines = r.plot(title="")
    assert lines["p_s"].axes.get_title() == ""
    lines = r.plot()
    assert lines["p_s"].axes.get_title() == "ramp 0 -> 90 L/min: contrast valve (no R2), Table 3"
    texts = [t.get_text() for t in lines["p_s"].axes.texts]
    assert "ramp starts" in texts and "flow step" not in texts


def test_locus_plot_titles():
    from reliefvalve_lti.locus import parameter_locus
    from reliefvalve_lti.plotting.frequency import plot_locus_damping
    loc = parameter_locus(ValveParameters(V_A=0.75e-3), name="d_r2", values=np.linspace(0.3e-3, 1.2e-3, 10),
                          flow=from_lpm(60.0))
    drawn = loc.plot()
    assert drawn["points"].axes.get_title() == ("poles of the full model as d_r2 varies (0.3 to 1.2 mm)\n"
                                                "original valve, 60 L/min, V_A = 750 mL")
    d = plot_locus_damping(loc)
    assert d["damping"].axes.get_title() == "least damping as d_r2 varies\noriginal valve, 60 L/min, V_A = 750 mL"
    q = parameter_locus(name="flow", values=from_lpm(np.linspace(30, 120, 5)), model="contrast")
    assert q.plot()["points"].axes.get_title().endswith("\ncontrast valve (no R2), Table 3 otherwise")


def test_map_title_leaves_out_the_axes():
    from reliefvalve_lti.stability_map import linear_stability_map
    m = linear_stability_map(ValveParameters(k_2=30e3), x=("d_r2", np.linspace(0.3e-3, 1.2e-3, 4)),
                             y=("V_A", np.array([0.5e-3, 1.5e-3])), flow=from_lpm(60.0), progress=False)
    drawn = m.plot()
    assert drawn["mesh"].axes.get_title() == "linear view: original valve, 60 L/min, k_2 = 30 N/mm"
    m = linear_stability_map(x=("d_r2", np.linspace(0.3e-3, 1.2e-3, 4)), y=("flow", from_lpm(np.array([30., 90.]))),
                             progress=False)
    assert m.plot()["mesh"].axes.get_title() == "linear view: original valve, Table 3 otherwise"


def test_bode_and_pole_map_titles_with_the_valve():
    import control
    from reliefvalve_lti.loops import bode_data
    from reliefvalve_lti.plotting.frequency import plot_bode, plot_pole_zero_map
    data = bode_data({"1/(s+1)": control.tf([1], [1, 1])}, np.logspace(-1, 1, 20), title="a loop")
    drawn = plot_bode(data)
    assert next(iter(drawn.values()))[0].axes.get_title() == "a loop"          # no valve given: the data's title
    drawn = plot_bode(data, params=ValveParameters(d_r2=0.6e-3), model="original", flow=1.5e-3)
    assert next(iter(drawn.values()))[0].axes.get_title() == "a loop\noriginal valve, 90 L/min, d_r2 = 0.6 mm"
    drawn = plot_pole_zero_map({"a": ([-1 + 2j, -1 - 2j], [])}, params=None, flow=from_lpm(40.0))
    assert drawn["a"]["poles"].axes.get_title() == "poles and zeros (zoom)\n40 L/min, Table 3"


def test_a_long_response_title_goes_on_two_lines_at_a_comma():
    """The small valve (six changes) gets its step title on two lines of at most 80 characters,
    broken after a comma; a short title stays one line."""
    import os
    import matplotlib.pyplot as plt
    from reliefvalve_lti import ValveParameters, simulate_step
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    small = ValveParameters.from_toml(os.path.join(root, "examples", "small_valve.toml"))
    lines = simulate_step(small, t_end=0.08, dt_out=1e-4).plot()
    title = next(iter(lines.values())).axes.figure.axes[0].get_title()
    rows = title.split("\n")
    assert len(rows) == 2 and all(len(r) <= 80 for r in rows) and rows[0].endswith(",")
    assert rows[1] == "3 more changed"
    short = simulate_step(t_end=0.08, dt_out=1e-4).plot()
    assert "\n" not in next(iter(short.values())).axes.figure.axes[0].get_title()
    plt.close("all")
