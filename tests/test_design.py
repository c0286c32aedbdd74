"""The 'design' report section (reliefvalve_lti.reproduction.design) on reduced grids."""
import matplotlib.image as mpimg
import numpy as np
import pytest

from reliefvalve_lti import ValveParameters, recommend
from reliefvalve_lti.steady_state import default_flow_range


@pytest.mark.slow
def test_report_section_design(tmp_path, monkeypatch):
    """The 'design' report section on reduced grids: its three figures, its recommendation (equal to a
    direct recommend() call) and its verdict row with computed numbers."""
    from reliefvalve_lti.reproduction import Context
    from reliefvalve_lti.reproduction import design as section
    monkeypatch.setattr(section, "GRID", {"tradeoff_d_r2": 7, "flows": 3, "map_linear": 8, "map_nonlinear": 3})
    monkeypatch.setattr(section, "UNCERTAINTY_SAMPLES", 8)
    monkeypatch.setattr(section, "UNCERTAINTY_CANDIDATES", np.array([0.3e-3, 0.8e-3]))
    ctx = Context(tmp_path, quiet=True)
    s = section.build(ctx)
    assert set(s.figures) == {"tradeoff_dr2.png", "stability_map_dr2_VA.png", "uncertainty_dr2.png"}
    # each figure at its size (figsize x 110 dpi) with something drawn on it
    sizes = {"tradeoff_dr2.png": (836, 1210), "stability_map_dr2_VA.png": (528, 1320),
             "uncertainty_dr2.png": (836, 1485)}
    for name in s.figures:
        img = mpimg.imread(tmp_path / name)
        assert img.shape[:2] == sizes[name], name
        assert float(img[..., :3].std()) > 0.05, name
    lo, hi = default_flow_range(ValveParameters())
    assert (lo, hi) == pytest.approx((10 / 60e3, 120 / 60e3), rel=1e-12)   # Table 3 opens its main stage at 1.22 L/min
    r = recommend(min_damping=section.REQUIRED_DAMPING, max_ripple=section.MAX_RIPPLE, flow_range=(lo, hi),
                  ripple_flows=section.RIPPLE_FLOWS)
    assert r.summary() in s.body and r.summary() in s.readme
    (v,) = s.verdicts
    assert v.verdict == "differs" and "0.2 mm" in v.toolkit
    sweep = ctx.cache["design_tradeoff"]
    assert f"{sweep.worst('min_damping')[0]:.4f}" in s.body
    import matplotlib.pyplot as plt
    plt.close("all")
