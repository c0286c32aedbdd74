"""Block diagrams of Figs. 5-6 (control.interconnect): the interconnection, symbolic and
state-space routes agree."""
import json

import numpy as np
import pytest
import control
from scipy.optimize import linear_sum_assignment

from reliefvalve_lti import ValveParameters, state_space, MODELS, ReliefValveError, MainStageClosedError
from reliefvalve_lti.block_diagram import block_diagram, CIRCUITS
from reliefvalve_lti.loops import loop_transfer_functions, LOOP_NAMES
from reliefvalve_lti.margins import transmission_zeros

W = np.logspace(0, 6, 1201)   # 1 to 1e6 rad/s, the acceptance band


def matched(a, b):
    a, b = np.asarray(a, dtype=complex), np.asarray(b, dtype=complex)
    assert a.shape == b.shape
    cost = np.abs(a[:, None] - b[None, :]) / np.abs(b)[None, :]
    i, j = linear_sum_assignment(cost)
    return float(np.max(cost[i, j]))


CASES = [(ValveParameters(), 90e-3 / 60), (ValveParameters().replace(d_r2="0.3 mm", V_B="1.2 mL"), 40e-3 / 60)]


@pytest.fixture(scope="module", params=[(m, k) for m in MODELS for k in range(len(CASES))],
                ids=lambda mk: f"{mk[0]}-case{mk[1]}")
def diagram(request):
    model, k = request.param
    p, q = CASES[k]
    return block_diagram(p, flow=q, model=model), state_space(p, flow=q, model=model), p, q


def test_closed_loop_equals_state_space(diagram):
    """Q -> p_s of the interconnection equals the core state-space model: poles, zeros and
    frequency response within 1e-6 relative over 1 to 1e6 rad/s."""
    bd, ss, _, _ = diagram
    cl = bd.closed_loop("p_s")
    ref = ss[0, 0]
    a = np.asarray(cl(1j * W)).ravel()
    b = np.asarray(ref(1j * W)).ravel()
    assert np.max(np.abs(a - b) / np.abs(b)) < 1e-6
    assert matched(cl.poles(), np.linalg.eigvals(ref.A)) < 1e-6
    assert matched(transmission_zeros(cl), transmission_zeros(ref)) < 1e-6
    assert cl.nstates == ref.nstates


def test_every_output_equals_state_space(diagram):
    bd, ss, _, _ = diagram
    a = np.asarray(bd.system(1j * W))
    b = np.asarray(ss(1j * W))
    assert a.shape == b.shape
    assert np.max(np.abs(a - b) / np.abs(b)) < 1e-6
    assert bd.system.output_labels == ss.output_labels and bd.system.input_labels == ["Q"]


def test_loops_cut_from_the_diagram_equal_the_symbolic_loops(diagram):
    """Third route: cutting the diagram where the paper opens its loops gives Eqs. (28), (31),
    (32), (34) as solved symbolically."""
    bd, _, p, q = diagram
    L = loop_transfer_functions(p, flow=q)
    for name in LOOP_NAMES:
        if not name.endswith(bd.model):
            continue
        ol = bd.open_loop(name)
        a = np.asarray(ol(1j * W)).ravel()
        b = np.asarray(L[name](1j * W)).ravel()
        assert np.max(np.abs(a - b) / np.abs(b)) < 1e-6, name
        assert matched(ol.poles(), L[name].poles()) < 1e-6


def test_structure_named_signals(diagram):
    bd, _, _, _ = diagram
    produced = {o for b in bd.blocks.values() for o in b.outputs}
    consumed = {i for b in bd.blocks.values() for i in b.inputs}
    assert consumed - produced == {"Q"}                 # every internal signal has a source
    assert {"chamber_A", "main_poppet", "chamber_C", "pilot_poppet"} <= set(bd.blocks)
    assert ("chamber_B" in bd.blocks) == (bd.model == "original")
    for b in bd.blocks.values():
        sys = bd.systems[b.name]
        assert sys.input_labels == b.inputs and sys.output_labels == b.outputs
    assert ("Q", "input", "junction_A") in bd.connections()
    assert set(bd.circuits) == {1, 2, 3}
    for _, blocks in bd.circuits.values():
        assert set(blocks) <= set(bd.blocks)
    json.dumps(bd.to_dict())


def test_junction_gains_are_table1(diagram):
    from reliefvalve_lti import coefficients
    bd, _, p, q = diagram
    c = coefficients(p, flow=q)
    g = bd.blocks["junction_A"].gains
    assert g["y"] == pytest.approx(-float(c["K_B"])) and g["v_y"] == pytest.approx(-p.A_1)
    assert g["p_c"] == pytest.approx(float(c["K_C"]))
    if bd.model == "original":
        assert bd.blocks["junction_B"].gains["p_c"] == pytest.approx(p.G_r)


def test_circuits_constant():
    assert CIRCUITS[1][1][1] == "chamber_A" and "chamber_B" in CIRCUITS[3][1]


def test_bad_input():
    bd = block_diagram()
    with pytest.raises(ReliefValveError, match="contrast"):
        bd.open_loop("main-contrast")
    with pytest.raises(ReliefValveError, match="loop"):
        bd.open_loop("main-orig")
    with pytest.raises(ReliefValveError, match="output"):
        bd.closed_loop("p_q")
    with pytest.raises(ReliefValveError, match="model"):
        block_diagram(model="Original")
    with pytest.raises(MainStageClosedError):
        block_diagram(flow=0.5e-3 / 60)
