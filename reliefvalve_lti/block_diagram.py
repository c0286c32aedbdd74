"""System block diagrams of the original and contrast valves (Figs. 5 and 6) as
``control.interconnect`` systems connected by named signals.

The figures are missing from the text; they are reconstructed here from the
linearised Eqs. (19)-(27) in the element form the paper uses (first-order inertial
elements with the break frequencies of the reconstructed Table 2, and the poppets'
mass-spring oscillation elements).  All signals are deviations from the operating
point, in SI units.

Dynamic blocks
--------------
=================  ================================================  =============  ===========
block              transfer function                                 signals        equations
=================  ================================================  =============  ===========
``chamber_A``      ``1 / ((K_A + K_C)(s/omega_3 + 1))``              q_A -> p_s     (19)(20)(23)
``main_poppet``    ``1 / (m_1 s^2 + f_1 s + K_m1)``                  F_1 -> y, v_y  (24)
``chamber_B``      ``1 / (G_r (s/omega_7 + 1))``  (original only)    q_B -> p_b     (21)(25)
``chamber_C``      ``1 / ((K_C + K_E + G_r)(s/omega_8 + 1))``        q_C -> p_c     (20)-(22)(26)
                   contrast: ``1 / ((K_C + K_E)(s/omega_4c + 1))``,
                   chambers B and C merged (volume V_B + V_C)
``pilot_poppet``   ``1 / (m_2 s^2 + f_2 s + K_m2)``                  F_2 -> x, v_x  (27)
=================  ================================================  =============  ===========

``v_y = dy/dt`` and ``v_x = dx/dt`` are outputs of the poppet blocks, so the
displacement flows ``A_1 s y`` and ``A_2 s x`` need no improper block.

Summing junctions (static gain blocks)
--------------------------------------
``junction_A``: ``q_A = Q - K_B y - A_1 v_y + K_C p_c`` (the external input ``Q = Q_p - Q_L``
enters here); ``junction_F1``: ``F_1 = (A_1 - K_D y_x) p_s - A_1 p_b`` (contrast:
``- A_1 p_c``); ``junction_B``: ``q_B = A_1 v_y + G_r p_c``; ``junction_C``:
``q_C = K_C p_s + G_r p_b - K_F x - A_2 v_x`` (contrast: ``K_C p_s + A_1 v_y - K_F x -
A_2 v_x``); ``junction_F2``: ``F_2 = (A_2 - K_G x_x) p_c``.

Circuits (the text's reading of Figs. 5 and 6)
----------------------------------------------
* Circuit 1: chamber A and the main poppet (``p_s -> F_1 -> y -> q_A -> p_s``).
* Circuit 2: the pilot-valve pressure control chamber C and the pilot poppet
  (``p_c -> F_2 -> x -> q_C -> p_c``).
* Circuit 3: the main poppet and the main spring chamber (``y -> q_B -> p_b -> F_1 -> y``);
  in the contrast valve the main spring chamber is chamber C itself.
Circuits 1 and 3 share the main-valve mass-spring element; the original valve has
the extra first-order inertial element ``chamber_B`` (R2 with chamber B).

:meth:`BlockDiagram.open_loop` cuts the diagram where the paper opens its loops and
returns the loop gain; it is the third route (beside the symbolic layer and the
state-space model) to the loops of Eqs. (28), (31), (32), (34).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .coefficients import coefficients
from .errors import ReliefValveError
from .linear_model import check_model
from .parameters import resolve_params
from .steady_state import operating_point, OperatingPoint, resolve_flow
from .export import json_ready

__all__ = ["Block", "BlockDiagram", "block_diagram", "CIRCUITS"]

CIRCUITS = {
    1: ("chamber A and main poppet", ["junction_A", "chamber_A", "junction_F1", "main_poppet"]),
    2: ("pilot pressure control chamber C and pilot poppet", ["junction_C", "chamber_C", "junction_F2", "pilot_poppet"]),
    3: ("main poppet and main spring chamber", ["junction_F1", "main_poppet", "junction_B", "chamber_B"]),
}
"""Circuits of Figs. 5-6: number -> (description, blocks of the original valve)."""

_OUTPUTS = {"original": ["p_s", "p_b", "p_c", "y", "x"], "contrast": ["p_s", "p_c", "y", "x"]}

# Where the paper opens each loop: (signal cut, input of the block where it is cut, blocks kept)
_LOOPS = {
    "pilot-original": ("p_c", "junction_F2", ["junction_C", "chamber_C", "junction_B", "chamber_B", "junction_F2",
                                               "pilot_poppet"]),
    "pilot-contrast": ("p_c", "junction_F2", ["junction_C", "chamber_C", "junction_F2", "pilot_poppet"]),
    "main-original": ("p_s", "junction_F1", ["junction_A", "chamber_A", "junction_F1", "main_poppet", "junction_B",
                                              "chamber_B"]),
    "main-contrast": ("p_s", "junction_F1", ["junction_A", "chamber_A", "junction_F1", "main_poppet"]),
}


@dataclass(frozen=True)
class Block:
    """One block of the diagram.

    Attributes
    ----------
    name : str
    kind : str
        ``"element"`` (dynamic) or ``"junction"`` (static gains).
    inputs, outputs : list of str
        Signal names.
    expression : str
        Its law in the paper's symbols.
    equations : str
        The equations it implements.
    gains : dict
        For a junction, ``{input: gain}`` (SI); for an element, its parameters.
    """

    name: str
    kind: str
    inputs: list
    outputs: list
    expression: str
    equations: str
    gains: dict = field(default_factory=dict)


@dataclass
class BlockDiagram:
    """The reconstructed block diagram of one valve variant.

    Attributes
    ----------
    model : str
        ``"original"`` (Fig. 5) or ``"contrast"`` (Fig. 6).
    blocks : dict
        ``{name: Block}``.
    systems : dict
        ``{name: control.StateSpace}`` with named inputs and outputs.
    system : control.LinearICSystem
        The interconnection, input ``Q`` [m^3/s], outputs ``p_s p_b p_c y x``
        (contrast without ``p_b``) [Pa, m].
    circuits : dict
        ``{number: (description, blocks)}`` for this variant.
    """

    model: str
    blocks: dict
    systems: dict
    system: object
    circuits: dict

    @property
    def signals(self) -> list:
        """Every named signal of the diagram (sorted)."""
        sig = set()
        for b in self.blocks.values():
            sig.update(b.inputs)
            sig.update(b.outputs)
        return sorted(sig)

    def connections(self) -> list:
        """``(signal, source block, destination block)`` for every arrow (``Q`` has source ``"input"``)."""
        out = []
        for b in self.blocks.values():
            for s in b.inputs:
                src = [o.name for o in self.blocks.values() if s in o.outputs] or ["input"]
                out.extend((s, a, b.name) for a in src)
        return sorted(out)

    def closed_loop(self, output: str = "p_s"):
        """The closed-loop transfer ``output / Q`` as a SISO ``control.StateSpace``."""
        outs = _OUTPUTS[self.model]
        if output not in outs:
            raise ReliefValveError(f"output: {output!r} is not one of {', '.join(outs)}")
        return self.system[outs.index(output), 0]

    def open_loop(self, name: str):
        """The loop of Eqs. (28), (31), (32) or (34) obtained by cutting this diagram.

        The pilot loops cut ``p_c`` at the input of ``junction_F2`` with the main
        stage held (``p_s = y = dy/dt = 0``); the main loops cut ``p_s`` at the
        input of ``junction_F1`` with ``p_c`` held (contrast: ``p_b = p_c`` held).

        Returns
        -------
        control.StateSpace
            The loop gain ``L = -(returned signal)/(injected signal)`` [-].
        """
        import control
        if name not in _LOOPS:   # the names of loops.LOOP_NAMES (not imported: loops sits above this module)
            raise ReliefValveError(f"loop: {name!r} is not one of {', '.join(_LOOPS)}")
        if not name.endswith(self.model):
            raise ReliefValveError(f"loop: {name!r} does not belong to the {self.model} valve's diagram")
        sig, at, keep = _LOOPS[name]
        cut = sig + "_cut"
        syslist = []
        for k in keep:
            s = self.systems[k]
            if k == at:
                names = [cut if n == sig else n for n in s.input_labels]
                s = control.ss(s.A, s.B, s.C, s.D, inputs=names, outputs=s.output_labels, name=k)
            syslist.append(s)
        # inputs fed by no kept block (the held signals) stay at zero deviation
        ic = control.interconnect(syslist, inplist=[cut], outlist=[sig], inputs=[cut], outputs=[sig],
                                  check_unused=False, name=f"loop-{name}")
        return -ic

    def summary(self) -> list:
        """Rows ``(block, kind, inputs, outputs, expression, equations)``."""
        return [(b.name, b.kind, ", ".join(b.inputs), ", ".join(b.outputs), b.expression, b.equations)
                for b in self.blocks.values()]

    @json_ready
    def to_dict(self) -> dict:
        return {"model": self.model,
                "blocks": {k: {"kind": b.kind, "inputs": b.inputs, "outputs": b.outputs, "expression": b.expression,
                               "equations": b.equations, "gains": {g: float(v) for g, v in b.gains.items()}}
                           for k, b in self.blocks.items()},
                "signals": self.signals,
                "connections": [list(c) for c in self.connections()],
                "circuits": {str(k): {"description": d, "blocks": bl} for k, (d, bl) in self.circuits.items()}}


def _element(name, num, den, inp, out, velocity=False):
    """A dynamic block ``num/den`` (den degree 1 or 2) as a named StateSpace."""
    import control
    if velocity:
        # 1/(m s^2 + f s + K): states (y, v); outputs y and v = dy/dt
        m, f, K = den
        A = np.array([[0.0, 1.0], [-K / m, -f / m]])
        B = np.array([[0.0], [num / m]])
        C = np.eye(2)
        D = np.zeros((2, 1))
        return control.ss(A, B, C, D, inputs=[inp], outputs=out, states=[f"{name}.{o}" for o in out], name=name)
    # num / (a s + b)
    a, b = den
    return control.ss([[-b / a]], [[1.0]], [[num / a]], [[0.0]], inputs=[inp], outputs=out,
                      states=[f"{name}.state"], name=name)


def _junction(name, gains: dict, out):
    import control
    return control.ss(np.zeros((0, 0)), np.zeros((0, len(gains))), np.zeros((1, 0)),
                      np.array([list(gains.values())], dtype=float), inputs=list(gains), outputs=[out], name=name)


def block_diagram(params=None, *, flow=None, model: str = "original",
                  op: OperatingPoint | None = None) -> BlockDiagram:
    """Build the block diagram of Fig. 5 (original) or Fig. 6 (contrast).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow ``Q_p - Q_L`` [m^3/s], default the operating flow
        (:func:`~reliefvalve_lti.steady_state.resolve_flow`).
    model : {"original", "contrast"}
    op : OperatingPoint, optional
        Precomputed operating point.

    Returns
    -------
    BlockDiagram
        With ``.system`` the ``control.interconnect`` result (input ``Q``).

    Examples
    --------
    >>> bd = block_diagram()
    >>> sorted(bd.blocks)[:3]
    ['chamber_A', 'chamber_B', 'chamber_C']
    >>> bd.system.nstates
    7
    """
    import control
    check_model(model)
    p = resolve_params(params)
    if op is None:
        op = operating_point(p, flow=resolve_flow(p, flow))
    op.require_main_open("the block diagram")
    c = coefficients(p, op=op)
    v = {k: float(np.asarray(val)) for k, val in c.items()}
    A1, A2 = p.A_1, p.A_2
    KA, KB, KC, KD, KE, KF, KG, Gr = (v[k] for k in "K_A K_B K_C K_D K_E K_F K_G G_r".split())
    blocks, systems = {}, {}

    def add(block, sys):
        blocks[block.name] = block
        systems[block.name] = sys

    # chamber A: (K_A + K_C)(s/omega_3 + 1) p_s = q_A                                     Eqs. (19), (20), (23)
    add(Block("chamber_A", "element", ["q_A"], ["p_s"], "1/((K_A + K_C)(s/omega_3 + 1))", "Eqs. (19), (20), (23)",
              {"K_A + K_C": KA + KC, "omega_3": v["omega_3"]}),
        _element("chamber_A", 1.0, ((KA + KC) / v["omega_3"], KA + KC), "q_A", ["p_s"]))
    add(Block("junction_A", "junction", ["Q", "y", "v_y", "p_c"], ["q_A"], "q_A = Q - K_B y - A_1 v_y + K_C p_c",
              "Eqs. (19), (20), (23)", {"Q": 1.0, "y": -KB, "v_y": -A1, "p_c": KC}),
        _junction("junction_A", {"Q": 1.0, "y": -KB, "v_y": -A1, "p_c": KC}, "q_A"))
    # main poppet: (m_1 s^2 + f_1 s + K_m1) y = F_1                                          Eq. (24)
    add(Block("main_poppet", "element", ["F_1"], ["y", "v_y"], "1/(m_1 s^2 + f_1 s + K_m1)", "Eq. (24)",
              {"m_1": p.m_1, "f_1": v["f_1"], "K_m1": v["K_m1"]}),
        _element("main_poppet", 1.0, (p.m_1, v["f_1"], v["K_m1"]), "F_1", ["y", "v_y"], velocity=True))
    other = "p_b" if model == "original" else "p_c"
    add(Block("junction_F1", "junction", ["p_s", other], ["F_1"], f"F_1 = (A_1 - K_D y_x) p_s - A_1 {other}",
              "Eq. (24)", {"p_s": A1 - KD * op.y, other: -A1}),
        _junction("junction_F1", {"p_s": A1 - KD * op.y, other: -A1}, "F_1"))
    if model == "original":
        # chamber B with R2: G_r (s/omega_7 + 1) p_b = A_1 v_y + G_r p_c                     Eqs. (21), (25)
        add(Block("chamber_B", "element", ["q_B"], ["p_b"], "1/(G_r (s/omega_7 + 1))", "Eqs. (21), (25)",
                  {"G_r": Gr, "omega_7": v["omega_7"]}),
            _element("chamber_B", 1.0, (Gr / v["omega_7"], Gr), "q_B", ["p_b"]))
        add(Block("junction_B", "junction", ["v_y", "p_c"], ["q_B"], "q_B = A_1 v_y + G_r p_c", "Eqs. (21), (25)",
                  {"v_y": A1, "p_c": Gr}),
            _junction("junction_B", {"v_y": A1, "p_c": Gr}, "q_B"))
        # chamber C: (K_C + K_E + G_r)(s/omega_8 + 1) p_c = q_C                             Eqs. (20)-(22), (26)
        g = KC + KE + Gr
        add(Block("chamber_C", "element", ["q_C"], ["p_c"], "1/((K_C + K_E + G_r)(s/omega_8 + 1))",
                  "Eqs. (20)-(22), (26)", {"K_C + K_E + G_r": g, "omega_8": v["omega_8"]}),
            _element("chamber_C", 1.0, (g / v["omega_8"], g), "q_C", ["p_c"]))
        jc = {"p_s": KC, "p_b": Gr, "x": -KF, "v_x": -A2}
        add(Block("junction_C", "junction", list(jc), ["q_C"], "q_C = K_C p_s + G_r p_b - K_F x - A_2 v_x",
                  "Eqs. (20)-(22), (26)", jc), _junction("junction_C", jc, "q_C"))
    else:
        # merged chamber B + C: (K_C + K_E)(s/omega_4c + 1) p_c = q_C                        Eqs. (20), (22), (25)+(26)
        g = KC + KE
        add(Block("chamber_C", "element", ["q_C"], ["p_c"], "1/((K_C + K_E)(s/omega_4c + 1)), volume V_B + V_C",
                  "Eqs. (20), (22), (25) + (26) without R2", {"K_C + K_E": g, "omega_4c": v["omega_4c"]}),
            _element("chamber_C", 1.0, (g / v["omega_4c"], g), "q_C", ["p_c"]))
        jc = {"p_s": KC, "v_y": A1, "x": -KF, "v_x": -A2}
        add(Block("junction_C", "junction", list(jc), ["q_C"], "q_C = K_C p_s + A_1 v_y - K_F x - A_2 v_x",
                  "Eqs. (20), (22), (25) + (26) without R2", jc), _junction("junction_C", jc, "q_C"))
    # pilot poppet: (m_2 s^2 + f_2 s + K_m2) x = (A_2 - K_G x_x) p_c                          Eq. (27)
    add(Block("junction_F2", "junction", ["p_c"], ["F_2"], "F_2 = (A_2 - K_G x_x) p_c", "Eq. (27)",
              {"p_c": A2 - KG * op.x}), _junction("junction_F2", {"p_c": A2 - KG * op.x}, "F_2"))
    add(Block("pilot_poppet", "element", ["F_2"], ["x", "v_x"], "1/(m_2 s^2 + f_2 s + K_m2)", "Eq. (27)",
              {"m_2": p.m_2, "f_2": v["f_2"], "K_m2": v["K_m2"]}),
        _element("pilot_poppet", 1.0, (p.m_2, v["f_2"], v["K_m2"]), "F_2", ["x", "v_x"], velocity=True))
    outs = _OUTPUTS[model]
    system = control.interconnect(list(systems.values()), inplist=["Q"], outlist=outs, inputs=["Q"], outputs=outs,
                                  name=f"block-diagram-{model}")
    circuits = dict(CIRCUITS)
    if model == "contrast":
        circuits[3] = ("main poppet and the merged main spring / pilot chamber",
                       ["junction_F1", "main_poppet", "junction_C", "chamber_C"])
    return BlockDiagram(model, blocks, systems, system, circuits)
