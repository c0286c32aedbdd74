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
    p.add_argument("--line-length", metavar="L", default=None, help="line length, e.g. '7.5 m'")
    p.add_argument("--line-diameter", metavar="D", default=None, help="line bore (default 16 mm)")
    p.add_argument("--source-volume", metavar="V", default=None, help="pump-side volume (default 0)")
    p.add_argument("--line-model", choices=["dissipative", "lossless"], default=None,
                   help="line model (default dissipative)")
    p.set_defaults(func=cmd_circuit)


def _circuit(args):
    from ..circuit import circuit_from_mapping, load_circuit
    from ..errors import ParameterError
    base = load_circuit(args.params) if args.params else None
    values = base.to_dict() if base is not None else {}
    values = {k: v for k, v in values.items() if v is not None}
    for key in ("line_length", "line_diameter", "source_volume", "line_model"):
        v = getattr(args, key)
        if v is not None:
            values[key] = v
    if "line_length" not in values:
        raise ParameterError("--line-length: a circuit needs a line length, e.g. '7.5 m' (or a [circuit] table)")
    return circuit_from_mapping(values, source="the command line")


def cmd_circuit(args):
    from ..circuit_stability import circuit_stability
    from ..units import to_mm
    params, flow = resolve(args)
    circuit = _circuit(args)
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
