"""``reliefvalve circuit``: the valve fed through an inlet line, both stability verdicts."""
from __future__ import annotations

from .common import resolve, emit_json, emit_table


def register(sub, common):
    p = sub.add_parser("circuit", parents=[common],
                       help="stability of the valve fed through an inlet line: eigenvalues and Nyquist",
                       description="The valve (V_A = its own inlet chamber) fed by an ideal-flow pump through a "
                                   "source volume and an inlet line. Prints the verdicts of the eigenvalue route "
                                   "(coupled state space with the modal line model) and of the Nyquist route "
                                   "(exact line, minor-loop gain Z_valve * Y_line), the critical mode and the "
                                   "minor-loop margins, for the original and contrast valves. A [circuit] table "
                                   "in --params supplies defaults.")
    p.set_defaults(func=cmd_circuit, circuit_ok=True)


def cmd_circuit(args):
    from ..circuit_stability import circuit_stability
    from ..units import to_mm
    from ..errors import ParameterError
    params, flow = resolve(args)
    circuit = args.circuit
    if circuit is None:
        raise ParameterError("--line-length: a circuit needs a line length, e.g. '7.5 m' (or a [circuit] table)")
    results = {m: circuit_stability(params, circuit=circuit, flow=flow, model=m) for m in ("original", "contrast")}
    if args.json:
        emit_json({m: r.to_dict() for m, r in results.items()})
        return 0
    word = {True: "stable", False: "unstable", None: "n/a"}
    rows = []
    for m, r in results.items():
        rows.append([m, word[r.stable_eigen], word[r.stable_nyquist], f"{r.least_damping:.4g}",
                     f"{r.critical_frequency:.5g}", r.critical_kind, f"{r.gain_margin:.3g}", f"{r.phase_margin:.3g}",
                     str(r.line_order)])
    emit_table(rows, ["model", "eigenvalues", "Nyquist", "least damping", "critical mode [rad/s]", "kind",
                      "minor-loop GM", "PM [deg]", "line modes"],
               title=f"valve (V_A = {params.V_A * 1e6:.4g} mL) behind a {circuit.line_length:.4g} m x "
                     f"{to_mm(circuit.line_diameter):.3g} mm {circuit.line_model} line, source volume "
                     f"{circuit.source_volume * 1e6:.4g} mL")
    return 0
