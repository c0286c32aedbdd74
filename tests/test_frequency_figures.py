"""Figures of the frequency section: the plotted data equal the computed responses (read back from the Axes)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import control  # noqa: E402

from reliefvalve_lti import ValveParameters, state_space, RATED_FLOW  # noqa: E402
from reliefvalve_lti.loops import loop_transfer_functions, approximate_loops  # noqa: E402
from reliefvalve_lti.margins import transmission_zeros, coupled_analysis  # noqa: E402
from reliefvalve_lti.normalisation import eq40, eq41, dr2_ranges, normalisation_roots  # noqa: E402
from reliefvalve_lti.reproduction import Context  # noqa: E402
from reliefvalve_lti.reproduction import frequency as sec  # noqa: E402

P = ValveParameters()


def lines_by_label(ax):
    return {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}


def check_bode(fig, systems, hz=False):
    a_mag, a_ph = fig.axes[:2]
    mags, phs = lines_by_label(a_mag), lines_by_label(a_ph)
    assert set(systems) <= set(mags) and set(systems) <= set(phs)
    for label, sys in systems.items():
        x = mags[label].get_xdata()
        w = x * 2 * np.pi if hz else x
        m, ph, _ = control.frequency_response(sys, w)
        np.testing.assert_allclose(mags[label].get_ydata(), 20 * np.log10(m), rtol=1e-9, atol=1e-9)
        d = np.mod(phs[label].get_ydata() - np.degrees(ph) + 180, 360) - 180
        assert np.max(np.abs(d)) < 1e-7
        np.testing.assert_array_equal(phs[label].get_xdata(), x)
    unit = "Hz" if hz else "rad/s"
    assert f"[{unit}]" in a_ph.get_xlabel() and "[dB]" in a_mag.get_ylabel() and "[deg]" in a_ph.get_ylabel()


def test_fig07_pilot_loops():
    fig, data = sec.make_fig07(P, flow=RATED_FLOW)
    L = loop_transfer_functions()
    check_bode(fig, {"original (with R2), exact": L["pilot-original"], "contrast (no R2), exact": L["pilot-contrast"],
                     "original, Eq. (29) with omega_a of Eq. (30)": approximate_loops()["eq29"]})
    assert data.omega[0] == 1.0 and data.omega[-1] == 1e6
    plt.close(fig)


def test_fig08_main_loops_and_hz_option():
    fig, data = sec.make_fig08(P, flow=RATED_FLOW)
    L = loop_transfer_functions()
    systems = {"original (with R2), exact": L["main-original"], "contrast (no R2), exact": L["main-contrast"]}
    check_bode(fig, systems)
    plt.close(fig)
    fig2, ax = plt.subplots(2, 1)
    data.plot(ax=ax, hz=True)
    check_bode(fig2, systems, hz=True)
    plt.close(fig2)


@pytest.fixture(scope="module")
def ranges():
    return dr2_ranges()


@pytest.mark.parametrize("cond, key", [("I", "eq45"), ("II", "eq49")])
def test_fig11_fig12_conditions(cond, key, ranges):
    d = sec.condition_dr2(P, flow=RATED_FLOW, ranges=ranges)[cond]
    if cond == "I":
        assert d >= ranges.condition_I_min
    else:
        assert d <= ranges.condition_II_max
    fig, data = sec.make_fig_condition(P, flow=RATED_FLOW, condition=cond, d_r2=d)
    p = P.replace(d_r2=d)
    L = loop_transfer_functions(p)
    label = [k for k in data.response if k.startswith("original, Eq.")][0]
    check_bode(fig, {"original (with R2), exact": L["main-original"], "contrast (no R2), exact": L["main-contrast"],
                     label: approximate_loops(p)[key]})
    assert f"{d * 1e3:.3g} mm" in fig.axes[0].get_title()
    ratio = float(normalisation_roots(p).ratio)
    assert f"{ratio:.3g}" in fig.axes[0].get_title()
    plt.close(fig)


@pytest.mark.parametrize("which", ["alpha", "beta"])
def test_fig09_fig10_normalisation(which):
    fig, curves = sec.make_fig_normalisation(P, flow=RATED_FLOW, which=which)
    ax = fig.axes[0]
    ln = lines_by_label(ax)
    curve = [v for k, v in ln.items() if k.startswith("Eq. (4")][0]
    x, y = curve.get_xdata(), curve.get_ydata()
    f = eq40 if which == "alpha" else eq41
    ok = np.isfinite(y)
    np.testing.assert_allclose(y[ok], f(x[ok], curves.K), rtol=1e-12)
    exact = ln["exact roots of the cubic Eq. (35)"]
    # every plotted exact root lies on the curve of its equation
    np.testing.assert_allclose(f(exact.get_xdata(), curves.K), exact.get_ydata(), rtol=1e-7)
    design = [v for k, v in ln.items() if k.startswith("this design")][0]
    r = normalisation_roots()
    assert design.get_ydata()[0] == pytest.approx(r.ratio)
    xd = r.omega_alpha / r.omega_c if which == "alpha" else r.omega_beta / r.omega_h1
    assert design.get_xdata()[0] == pytest.approx(xd)
    assert "[-]" in ax.get_xlabel() and "omega_c" in ax.get_ylabel().replace("\\", "")
    plt.close(fig)


def test_pole_zero_map():
    fig, systems = sec.make_pole_map(P, flow=RATED_FLOW)
    a_pz, a_md = fig.axes[:2]
    colls = {c.get_label(): c for c in a_pz.collections}
    for m, label in (("original", "original (with R2)"), ("contrast", "contrast (no R2)")):
        sys = state_space(model=m)[0, 0]
        pts = colls[f"{label}: poles"].get_offsets()
        np.testing.assert_allclose(np.sort_complex(pts[:, 0] + 1j * pts[:, 1]),
                                   np.sort_complex(np.linalg.eigvals(sys.A)), rtol=1e-9)
        z = colls[f"{label}: zeros of $p_s/Q$"].get_offsets()
        np.testing.assert_allclose(np.sort(np.abs(z[:, 0] + 1j * z[:, 1])), np.sort(np.abs(transmission_zeros(sys))),
                                   rtol=1e-9)
    md = {c.get_label(): c for c in a_md.collections}["original (with R2)"].get_offsets()
    pl = np.linalg.eigvals(state_space()[0, 0].A)
    np.testing.assert_allclose(np.sort(md[:, 1]), np.sort(-pl.real / np.abs(pl)), rtol=1e-9)
    assert "[rad/s]" in a_pz.get_xlabel() and "[rad/s]" in a_pz.get_ylabel() and "[rad/s]" in a_md.get_xlabel()
    plt.close(fig)


def test_locus_figure():
    fig, loc, drawn = sec.make_locus(P, flow=RATED_FLOW, values=np.geomspace(0.1e-3, 2e-3, 120))
    for ln, b in zip(drawn["branches"], loc.branches):
        np.testing.assert_array_equal(ln.get_xdata(), b.real)
        np.testing.assert_array_equal(ln.get_ydata(), b.imag)
    dmp = drawn["damping"]
    np.testing.assert_allclose(dmp.get_xdata(), loc.values * 1e3)
    np.testing.assert_allclose(dmp.get_ydata(), loc.min_damping)
    assert "[mm]" in fig.axes[-1].get_xlabel() or "[mm]" in dmp.axes.get_xlabel()
    assert len(drawn["boundaries"]) == 1
    plt.close(fig)


@pytest.mark.slow
def test_section_writes_its_figures(tmp_path):
    ctx = Context(tmp_path, quiet=True)
    s = sec.build(ctx)
    expected = ["fig07_bode_pilot.png", "fig08_bode_main.png", "fig09_normalisation_alpha.png",
                "fig10_normalisation_beta.png", "fig11_bode_main_condition1.png", "fig12_bode_main_condition2.png",
                "poles_original_vs_contrast.png", "pole_locus_dr2.png"]
    assert s.key == "frequency" and sorted(s.figures) == sorted(expected)
    for name in expected:
        img = plt.imread(tmp_path / name)                 # a decodable PNG with a drawn (not blank) figure
        assert img.ndim == 3 and min(img.shape[:2]) >= 400
        assert float(np.mean(img[..., :3] < 0.5)) > 0.005
        assert f"({name})" in s.body
    items = {v.item: v for v in s.verdicts}
    assert items["Contrast valve unstable (Secs. 4.3.3, 5.3)"].verdict == "differs"
    assert items["Eqs. (40)-(41) from Eqs. (37)-(39)"].verdict == "reproduced"
    assert all(v.verdict in ("reproduced", "differs") for v in s.verdicts)
    for v in s.verdicts:
        if v.verdict == "differs":
            assert any(ch.isdigit() for ch in v.toolkit + v.reason), v.item
    assert s.readme.count("\n- ") >= 3
    z = coupled_analysis().qualities.stability          # least damping of the coupled original valve
    assert z == pytest.approx(0.1076, abs=5e-5) and f"{z:.4f}" in s.readme


def test_condition_designs_exist_when_a_condition_holds_nowhere():
    """With a larger chamber B and a softer main spring K_h1/K_m1 = 6.95 and Condition II holds nowhere
    (omega_alpha/omega_c -> K/(K+1) = 0.87 misses Eq. (46) by more than 10 %): Fig. 12 then falls back to
    omega_c/omega_1 = 0.05."""
    p = P.replace(V_B="5 mL", k_1="5 N/mm")
    r = dr2_ranges(p)
    assert r.thresholds.condition_II_max == 0.0 and np.isnan(r.condition_II_max)
    d = sec.condition_dr2(p, flow=RATED_FLOW, ranges=r)
    assert np.isfinite(d["I"]) and d["I"] >= r.condition_I_min
    assert float(normalisation_roots(p.replace(d_r2=d["II"])).ratio) == pytest.approx(0.05, rel=1e-9)
    assert sec._range_II(r.thresholds, r).startswith("nowhere")
