"""Property tests over random valid parameter sets and flows (hypothesis)."""
import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck

from reliefvalve_lti import ValveParameters, operating_point, state_matrices, jacobian
from reliefvalve_lti.steady_state import static_residuals, SmallOpeningWarning
from reliefvalve_lti.parameters import PARAMETER_NAMES

BASE = ValveParameters()
SCALED = [n for n in PARAMETER_NAMES if n not in ("alpha", "beta", "C_r1", "C_d1", "C_d2", "C_v1", "C_v2",
                                                 "y_max", "x_max", "restitution")]   # the stops: None by default


@st.composite
def valve_and_flow(draw):
    changes = {n: getattr(BASE, n) * draw(st.floats(0.5, 2.0)) for n in SCALED}
    for n in ("C_r1", "C_d1", "C_d2", "C_v1", "C_v2"):
        changes[n] = draw(st.floats(0.5, 1.0))
    changes["alpha"] = np.radians(draw(st.floats(15, 45)))
    changes["beta"] = np.radians(draw(st.floats(8, 30)))
    params = BASE.replace(**changes)
    flow = draw(st.floats(0.05, 200.0)) / 60e3
    return params, flow


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(valve_and_flow())
def test_steady_state_converges(pf):
    params, flow = pf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SmallOpeningWarning)
        op = operating_point(params, flow)
    r = static_residuals(params, flow, p_s=op.p_s, p_c=op.p_c, x=op.x, y=op.y)
    assert np.isfinite(op.p_s) and op.p_s >= op.p_c > 0 and op.x > 0 and op.y >= 0
    assert abs(r["flow_eq1"]) <= 1e-10 * flow
    assert abs(r["force_pilot_eq5"]) <= 1e-9 * params.k_2 * (op.x + params.x_0)
    if op.main_open:
        assert abs(r["force_main_eq2"]) <= 1e-9 * params.k_1 * (op.y + params.y_0) + 1e-9 * abs(params.A_1 * op.p_s)


@settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(valve_and_flow(), st.sampled_from(["original", "contrast"]))
def test_linear_routes_agree(pf, model):
    params, flow = pf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SmallOpeningWarning)
        op = operating_point(params, flow)
        if not op.main_open:
            return
        A_num, B_num = jacobian(params, flow=flow, model=model)
        A_sym = state_matrices(params, flow=flow, model=model).A
    mask = A_sym != 0
    rel = np.max(np.abs(A_num[mask] - A_sym[mask]) / np.abs(A_sym[mask]))
    assert rel < 1e-8
    assert np.max(np.abs(A_num[~mask]), initial=0) < 1e-9 * np.max(np.abs(A_sym))


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(pf=valve_and_flow())
def test_toml_round_trip_of_every_field(tmp_path_factory, pf):
    """Every field, rated_flow included (it is scaled with the others in SCALED), survives
    to_toml -> from_toml to 1e-9."""
    params, _ = pf
    f = tmp_path_factory.mktemp("toml") / "p.toml"
    f.write_text(params.to_toml())
    back = ValveParameters.from_toml(f, allow_implausible=True)
    assert "rated_flow" in SCALED
    for n in PARAMETER_NAMES:
        want = getattr(params, n)
        assert getattr(back, n) == (None if want is None else pytest.approx(want, rel=1e-9)), n


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(valve_and_flow(), st.floats(5.0, 40.0), st.sampled_from(["preload", "stiffness"]))
def test_set_cracking_pressure_is_exact(pf, mpa, by):
    """set_cracking_pressure then cracking_pressures gives the pressure back (Eq. 5, x = 0)."""
    from reliefvalve_lti.steady_state import set_cracking_pressure, cracking_pressures
    params, _ = pf
    p = set_cracking_pressure(params, pressure=mpa * 1e6, by=by)
    assert cracking_pressures(p).pilot == pytest.approx(mpa * 1e6, rel=1e-12)
