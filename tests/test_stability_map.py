"""Two-parameter stability maps: the public contract, point-by-point agreement with per-design
evaluation by two independent routes, the stability boundary, the nonlinear view and the plots."""
import matplotlib.image as mpimg
import numpy as np
import pytest

import reliefvalve_lti as rv
from reliefvalve_lti import ValveParameters, linear_stability_map, nonlinear_stability_map
from reliefvalve_lti.errors import ParameterError, ReliefValveError, OperatingPointError
from reliefvalve_lti.linear_model import poles
from reliefvalve_lti.nonlinear_model import jacobian
from reliefvalve_lti.study import axis_values

D_R2 = np.array([0.2e-3, 0.3e-3, 0.5e-3, 0.8e-3, 1.6e-3])
V_A = np.array([5e-6, 20e-6, 100e-6, 1.5e-3])
FLOWS = np.array([0.5, 10.0, 60.0, 120.0]) / 60e3      # 0.5 L/min: main poppet seated (Table 3 opens at 1.22)


def _per_design(p, flow):
    """Per-design route: the core's poles() at one parameter set and flow."""
    pl = poles(p, flow=flow)
    return pl.real.max(), np.min(-pl.real / np.abs(pl))


@pytest.fixture(scope="module")
def map_va():
    return linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("V_A", V_A), executor="serial")


@pytest.fixture(scope="module")
def map_flow():
    return linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS), executor="serial")


def test_public_contract_shapes(map_va):
    m = rv.linear_stability_map(ValveParameters(), x=("d_r2", D_R2), y=("flow", FLOWS[1:]), model="original")
    assert m.max_real_part.shape == (3, 5) and m.min_damping.shape == (3, 5)
    assert map_va.max_real_part.shape == (len(V_A), len(D_R2))
    assert map_va.x_name == "d_r2" and map_va.y_name == "V_A"


def test_map_agrees_point_by_point_with_per_design_poles(map_va):
    base = ValveParameters()
    for i, va in enumerate(V_A):
        for j, d in enumerate(D_R2):
            mr, z = _per_design(base.replace(d_r2=d, V_A=va), rv.RATED_FLOW)
            assert map_va.max_real_part[i, j] == pytest.approx(mr, rel=1e-9, abs=1e-9)
            assert map_va.min_damping[i, j] == pytest.approx(z, rel=1e-9, abs=1e-12)


def test_map_agrees_with_the_numeric_jacobian_route(map_flow):
    """Independent route: eigenvalues of the numeric Jacobian of the nonlinear Eqs. (8)-(18)."""
    base = ValveParameters()
    for i in (1, 3):
        for j in (0, 3):
            A, _ = jacobian(base.replace(d_r2=D_R2[j]), flow=FLOWS[i])
            ev = np.linalg.eigvals(A)
            assert map_flow.min_damping[i, j] == pytest.approx(np.min(-ev.real / np.abs(ev)), rel=1e-6, abs=1e-8)
            assert map_flow.max_real_part[i, j] == pytest.approx(ev.real.max(), rel=1e-6)


def test_seated_main_stage_is_nan_not_an_error(map_flow):
    assert not map_flow.main_open[0].any() and map_flow.main_open[1:].all()
    assert np.isnan(map_flow.min_damping[0]).all() and np.isfinite(map_flow.min_damping[1:]).all()
    with pytest.raises(OperatingPointError):            # the core route refuses the same point
        poles(ValveParameters(), flow=FLOWS[0])


def test_flow_map_matches_per_design(map_flow):
    base = ValveParameters()
    for i in range(1, len(FLOWS)):
        for j, d in enumerate(D_R2):
            mr, z = _per_design(base.replace(d_r2=d), FLOWS[i])
            assert map_flow.min_damping[i, j] == pytest.approx(z, rel=1e-9, abs=1e-12)


def test_stability_boundary_lies_between_opposite_signs():
    d = np.linspace(0.2e-3, 0.4e-3, 9)
    m = linear_stability_map(x=("d_r2", d), y=("flow", [90 / 60e3]), executor="serial")
    assert not m.stable[0, 0] and m.stable[0, -1]     # Table 3 at 90 L/min: 0.2 mm unstable, 0.4 mm stable
    (xb, yb), = m.boundary()
    j = int(np.searchsorted(d, xb))
    assert m.max_real_part[0, j - 1] > 0 > m.max_real_part[0, j]
    # the boundary estimate is close to the true crossing (per-design bisection)
    lo, hi = d[j - 1], d[j]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _per_design(ValveParameters().replace(d_r2=mid), 90 / 60e3)[0] > 0 else (lo, mid)
    assert xb == pytest.approx(lo, rel=2e-2)


def test_the_orifice_stabilises_only_with_a_small_chamber_A(map_va):
    """Finding (computed): with V_A = 20 mL the contrast valve is unstable and d_r2 = 0.3 mm stabilises;
    with Table 3's 1.5 L the smallest orifice is the unstable one."""
    i20, i15 = 1, 3
    assert map_va.stable[i20, 1] and not map_va.stable[i20, 4]
    pc = poles(ValveParameters().replace(V_A=20e-6), flow=rv.RATED_FLOW, model="contrast")
    assert pc.real.max() > 0
    assert not map_va.stable[i15, 0] and map_va.stable[i15, 1:].all()


def test_axis_errors_name_the_culprit():
    with pytest.raises(ParameterError, match="did you mean 'd_r2'"):
        linear_stability_map(x=("dr2", D_R2), y=("flow", FLOWS[1:]))
    with pytest.raises(ParameterError, match="both axes"):
        linear_stability_map(x=("d_r2", D_R2), y=("d_r2", D_R2))
    with pytest.raises(ParameterError, match="must be positive"):
        linear_stability_map(x=("d_r2", [-1e-3, 1e-3]), y=("flow", FLOWS[1:]))
    with pytest.raises(ReliefValveError, match="contrast valve has no orifice"):
        linear_stability_map(x=("d_r2", D_R2), y=("flow", FLOWS[1:]), model="contrast")
    with pytest.raises(ParameterError, match=r"^y: expected \(name, values\)"):
        linear_stability_map(x=("d_r2", D_R2), y="flow")
    assert axis_values("V_A", ["20 mL", "1.5 L"])[1] == pytest.approx([20e-6, 1.5e-3])


def test_contrast_map_over_volumes():
    m = linear_stability_map(x=("V_A", V_A), y=("flow", [90 / 60e3]), model="contrast", executor="serial")
    for j, va in enumerate(V_A):
        pl = poles(ValveParameters().replace(V_A=va), flow=90 / 60e3, model="contrast")
        assert m.max_real_part[0, j] == pytest.approx(pl.real.max(), rel=1e-9)


def test_export(map_flow, tmp_path):
    d = map_flow.to_dict()
    assert np.array(d["min_damping"], dtype=float).shape == (4, 5)
    assert d["units"]["y"] == "m**3/s"
    text = map_flow.to_csv(tmp_path / "m.csv")
    lines = text.splitlines()
    assert lines[0].split(",")[:3] == ["d_r2", "flow", "max_real_part"]
    assert len(lines) == 1 + 20
    assert (tmp_path / "m.csv").read_text() == text


def test_linear_plot_draws_the_map_data(map_va):
    drawn = map_va.plot()
    np.testing.assert_array_equal(np.asarray(drawn["mesh"].get_array()).reshape(map_va.min_damping.shape),
                                  map_va.min_damping)
    assert drawn["boundary"] is not None                 # the map crosses the stability boundary
    ax = drawn["mesh"].axes
    assert "[mm]" in ax.get_xlabel() and "[mL]" in ax.get_ylabel()
    drawn = map_va.plot(quantity="max_real_part")
    np.testing.assert_array_equal(np.asarray(drawn["mesh"].get_array()).reshape(map_va.min_damping.shape),
                                  map_va.max_real_part)
    import matplotlib.pyplot as plt
    plt.close("all")


def test_linear_axis_of_a_volume_starts_at_zero_not_below():
    """Cells extend half a step beyond the end values; a volume from 1 mL in steps of 300 mL would put
    the first cell's lower edge at -149 mL: clipped at 0 (no negative V_A on the axis)."""
    va = np.linspace(1e-6, 3e-3, 11)
    m = linear_stability_map(ValveParameters(), x=("d_r2", D_R2[2:]), y=("V_A", va), executor="serial")
    ax = m.plot()["mesh"].axes
    lo, hi = ax.get_ylim()
    assert lo == 0.0                                            # mL; the first cell is [0, 150] mL
    assert hi == pytest.approx(3000 + 150 - 0.05)               # the last edge half a step beyond 3000 mL
    x_lo, _ = ax.get_xlim()
    assert x_lo == pytest.approx(0.5 - 0.15)                     # d_r2 from 0.5 mm in 0.3 mm steps: not clipped
    import matplotlib.pyplot as plt
    plt.close("all")


# -- nonlinear view --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def nl_map():
    return nonlinear_stability_map(ValveParameters(), x=("d_r2", [0.2e-3, 0.35e-3, 1.2e-3]),
                                   y=("V_A", [5e-6, 1.5e-3]), executor="serial")


def test_nonlinear_map_shows_sustained_oscillation_where_linear_is_unstable(nl_map):
    lin = linear_stability_map(ValveParameters(), x=("d_r2", nl_map.x_values), y=("V_A", nl_map.y_values),
                               executor="serial")
    assert nl_map.ripple.shape == (2, 3) and nl_map.ok.all()
    assert (~lin.stable).any() and lin.stable.any()
    np.testing.assert_array_equal(nl_map.ripple > 1e3, ~lin.stable)     # 1 kPa separates the two
    assert np.all(nl_map.ripple[0][~lin.stable[0]] > 0.01 * 23e6)      # V_A = 5 mL: MPa-size limit cycles
    np.testing.assert_array_equal(nl_map.sustained[0], ~lin.stable[0])


def test_nonlinear_map_equals_direct_simulation(nl_map):
    """Each point is a plain simulate_batch run of that design alone (independent of its neighbours)."""
    from reliefvalve_lti.simulation import simulate_batch
    from reliefvalve_lti.batch import simulation_end_time
    for i, j in ((0, 1), (1, 2)):
        p = ValveParameters().replace(d_r2=nl_map.x_values[j], V_A=nl_map.y_values[i])
        te = simulation_end_time(p, flow=rv.RATED_FLOW)
        res = simulate_batch([p], flow=rv.RATED_FLOW, t_step=0.05, t_end=te)
        assert nl_map.ripple[i, j] == pytest.approx(res.metrics["ripple"][0], rel=1e-12, abs=1e-6)
        assert nl_map.reach_time[i, j] == pytest.approx(res.metrics["reach_time"][0], rel=1e-12)


def test_nonlinear_plot_crosses_the_chattering_points_and_keeps_every_legend_entry(nl_map):
    """A cross at each point whose chatter flag is set (the flags of the map, and a pattern set
    here), none without flags; with a failed point and the linear boundary overlaid, the legend
    of the nonlinear panel lists all three."""
    import dataclasses
    import matplotlib.pyplot as plt
    from reliefvalve_lti.plotting.design import plot_nonlinear_map, plot_stability_maps
    assert nl_map.chatter is not None and nl_map.chatter.shape == nl_map.ripple.shape
    drawn = plot_nonlinear_map(nl_map)
    assert (drawn["chatter"] is None) == (not nl_map.chatter.any())
    pattern = np.array([[True, False, True], [False, False, True]])
    ripple = nl_map.ripple.copy()
    ripple[1, 0] = np.nan                                      # a failed run: no cross there
    m = dataclasses.replace(nl_map, chatter=pattern | np.array([[False] * 3, [True, False, False]]),
                            ripple=ripple, ok=np.isfinite(ripple))
    drawn = plot_nonlinear_map(m)
    xs, ys = drawn["chatter"].get_data()
    assert len(xs) == 3
    np.testing.assert_allclose(sorted(xs), sorted(nl_map.x_values[[0, 2, 2]] * 1e3))      # d_r2 [mm]
    np.testing.assert_allclose(sorted(ys), sorted(nl_map.y_values[[0, 0, 1]] * 1e6))      # V_A [mL]
    lin = linear_stability_map(ValveParameters(), x=("d_r2", nl_map.x_values), y=("V_A", nl_map.y_values),
                               executor="serial")
    axes, _ = plot_stability_maps(lin, m)
    labels = [t.get_text() for t in axes[1].get_legend().get_texts()]
    assert labels == ["no result", "a poppet chatters", "linear stability boundary"]
    assert plot_nonlinear_map(dataclasses.replace(m, chatter=None))["chatter"] is None
    plt.close("all")


def test_panel_titles_of_a_valve_far_from_table3_are_wrapped(nl_map):
    """The case of a valve with many changed parameters is wrapped between its items at 70
    characters a line, so that the title stays within its panel (one line was cut off)."""
    import dataclasses
    import matplotlib.pyplot as plt
    from reliefvalve_lti.plotting.design import plot_nonlinear_map
    far = ValveParameters().replace(k_1=2.0e4, k_2=3.0e4, m_1=0.05, m_2=0.01, d_1=7e-3, d_2=1.5e-3)
    m = dataclasses.replace(nl_map, params=far)
    fig, ax = plt.subplots()
    plot_nonlinear_map(m, ax=ax)
    lines = ax.get_title().split("\n")
    assert len(lines) >= 3 and max(len(line) for line in lines) <= 70, lines
    assert all(line.endswith(",") for line in lines[:-2]), lines      # broken between items only
    assert "k_2 = 30 N/mm" in ax.get_title()
    plt.close("all")


def test_nonlinear_plot_and_side_by_side(nl_map, tmp_path):
    lin = linear_stability_map(ValveParameters(), x=("d_r2", nl_map.x_values), y=("V_A", nl_map.y_values))
    from reliefvalve_lti.plotting.design import plot_stability_maps, save_stability_maps
    axes, drawn = plot_stability_maps(lin, nl_map)
    shown = np.asarray(drawn[1]["mesh"].get_array()).reshape(nl_map.ripple.shape)
    np.testing.assert_allclose(shown, np.maximum(nl_map.ripple, 1e3) / 1e6)
    assert "MPa" in drawn[1]["colorbar"].ax.get_ylabel()
    out = save_stability_maps(lin, nl_map, tmp_path / "maps.png")
    img = mpimg.imread(tmp_path / "maps.png")
    assert img.shape[:2] == (528, 1320) and out.endswith("maps.png")     # two panels, 12 x 4.8 in at 110 dpi
    assert float(img[..., :3].std()) > 0.05
    d = nl_map.to_dict()
    assert d["units"]["ripple"] == "Pa" and d["units"]["x"] == "m" and d["units"]["y"] == "m**3"
    np.testing.assert_array_equal(np.array(d["ripple"], dtype=float), nl_map.ripple)
    assert nl_map.to_csv().splitlines()[0].startswith("d_r2,V_A,ripple")
    import matplotlib.pyplot as plt
    plt.close("all")




def test_circuit_map_cells_are_centred_on_the_values():
    """plot_circuit_map: along its log line-length axis the cell edges are the geometric midpoints
    (0.3 m times r^(k - 1/2), r the ratio of the 4 lengths from 0.3 to 10 m), along a linear
    d_r2 axis starting near zero none is below 0 mm; the requested contour levels inside the range are drawn."""
    import matplotlib.pyplot as plt
    from reliefvalve_lti.plotting.circuit import plot_circuit_map
    lengths = np.geomspace(0.3, 10.0, 4)
    d_r2 = np.linspace(0.05e-3, 2.0e-3, 5)                         # steps of 0.4875 mm: the first edge would be -0.19 mm
    z = np.linspace(-0.02, 0.05, 20).reshape(5, 4)
    ax = plot_circuit_map(lengths, d_r2, z, levels=[0.0, 0.03, 0.9])
    mesh = ax.collections[0]
    coords = mesh.get_coordinates()                                # (n_d + 1, n_L + 1, 2) cell corners
    r = (10.0 / 0.3) ** (1 / 3)
    np.testing.assert_allclose(coords[0, :, 0], 0.3 * r ** (np.arange(5) - 0.5), rtol=1e-12)
    np.testing.assert_allclose(coords[:, 0, 1], [0.0, 0.29375, 0.78125, 1.26875, 1.75625, 2.24375], rtol=1e-12, atol=1e-15)
    contours = [c for c in ax.collections[1:] if hasattr(c, "levels")]
    assert len(contours) == 1 and list(contours[0].levels) == [0.0, 0.03]   # 0.9 is above the map's 0.05
    plot_circuit_map(lengths[:1], d_r2, z[:, :1])                  # one line length: cells, no contour, no error
    plt.close("all")
