"""Shared pieces of the command-line interface: common options, parameter resolution,
output (tables, JSON, CSV) and the one-line error convention (exit status 2)."""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
from typing import TYPE_CHECKING, Iterable

from ..errors import ReliefValveError
from ..units import to_si

if TYPE_CHECKING:                      # annotations only: not imported when the parser is built
    import numpy as np
    from ..parameters import ValveParameters

# numpy, the parameter set and the writers are imported inside the functions that use them:
# building the parser (``reliefvalve --help``) imports none of them.

__all__ = ["common_parser", "resolve", "resolve_circuit", "emit_json", "emit_table", "write_csv", "parse_flow",
           "CLIError", "atomic_write_text", "check_png", "check_file", "check_outputs", "output_folder", "parse_range", "describe_circuit", "CIRCUIT_OPTIONS", "CIRCUIT_COMMANDS"]

CIRCUIT_OPTIONS = {"line_length": "--line-length", "line_diameter": "--line-diameter",
                   "source_volume": "--source-volume", "line_model": "--line-model"}
"""Circuit field -> its command-line option (shared by every subcommand)."""

CIRCUIT_COMMANDS = ("poles", "margins", "locus", "map", "sweep", "uncertainty", "recommend", "report", "circuit",
                    "hysteresis", "simulate step", "simulate ramp", "explore")
"""The subcommands that analyse the valve in its circuit (they set ``circuit_ok``); the others
analyse the isolated valve and refuse a line option."""


class CLIError(ReliefValveError):
    """An error in the command line itself (bad option value)."""


def common_parser() -> argparse.ArgumentParser:
    """Options shared by the analysis subcommands: --flow, --params, --set, --json."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("common options")
    g.add_argument("--flow", metavar="Q", default=None,
                   help="flow Q_p - Q_L, with a unit (e.g. '90 L/min'); a bare number is m^3/s "
                        "(default: the valve's rated_flow, 90 L/min for Table 3)")
    g.add_argument("--params", metavar="FILE.toml", default=None,
                   help="parameter file (TOML, values may carry units); overrides Table 3")
    g.add_argument("--set", metavar="NAME=VALUE", action="append", default=[],
                   help="override one parameter, e.g. --set d_r2=1.2mm (repeatable; overrides the file; "
                        "a bare number is SI)")
    g.add_argument("--allow-implausible", action="store_true",
                   help="accept parameter values outside the plausible range (e.g. a bare d_r2=0.8, i.e. 0.8 m) "
                        "and operating points outside the model's assumptions (flow above 4 x rated_flow, "
                        "p_s above 63 MPa, openings not small against the port diameters)")
    g.add_argument("--json", action="store_true", help="print JSON (SI units) instead of a table")
    g = p.add_argument_group("the valve in its circuit (" + ", ".join(CIRCUIT_COMMANDS) + "; with a line, "
                             "V_A is the valve's own inlet chamber, e.g. --set V_A=100mL; a [circuit] table in "
                             "--params gives defaults)")
    g.add_argument("--line-length", metavar="L", default=None,
                   help="length of the inlet line from the pump, e.g. '7.5 m' (a bare number is m); without it "
                        "the valve is analysed alone")
    g.add_argument("--line-diameter", metavar="D", default=None,
                   help="bore of the inlet line, e.g. '16 mm' (a bare number is m; default 16 mm)")
    g.add_argument("--source-volume", metavar="V", default=None,
                   help="pump-side volume before the line, e.g. '0.1 L' (a bare number is m^3; default 0)")
    g.add_argument("--line-model", choices=["dissipative", "lossless"], default=None,
                   help="line model (default dissipative: laminar frequency-dependent friction with the "
                        "turbulent correction)")
    return p


def parse_flow(text, name="--flow") -> float:
    """A flow string (``'90 L/min'``, bare number = m^3/s) in m^3/s, validated positive."""
    q = to_si(name, text, "m**3/s")
    if not math.isfinite(q) or q <= 0:
        raise CLIError(f"{name}: value {text!r} must be a positive, finite flow (e.g. '90 L/min')")
    if q > 1.0:
        raise CLIError(f"{name}: value {text!r} is {q:g} m^3/s, implausibly large; a bare number is m^3/s: "
                       f"did you mean '{text} L/min'?")
    return q


def check_png(path, option="--png"):
    """A ``--png`` file, checked before anything runs: a name ending in .png (any case), and
    :func:`check_file`.  Returns ``path`` (``None`` stays ``None``); a :class:`CLIError` names the
    option and the path otherwise."""
    if path is None:
        return None
    if not path.strip() or not path.lower().endswith(".png"):
        raise CLIError(f"{option}: {path!r} must be a file name ending in .png")
    return check_file(path, option)


def check_file(path, option):
    """An output file, checked before anything runs: not a folder, in a folder that exists, or can
    be created, and is writable.  Returns ``path`` (``None`` stays ``None``); a :class:`CLIError`
    names the option and the path otherwise."""
    if path is None:
        return None
    if not path.strip():
        raise CLIError(f"{option}: the file name is empty")
    if os.path.isdir(path) or path.endswith((os.sep, "/")):
        raise CLIError(f"{option}: {path!r} is a folder; give a file name")
    folder = os.path.dirname(os.path.abspath(path))
    probe = folder
    while not os.path.exists(probe) and os.path.dirname(probe) != probe:
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise CLIError(f"{option}: {path!r} cannot be written: {probe!r} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise CLIError(f"{option}: {path!r} cannot be written: no permission in folder {probe!r}")
    return path


@contextlib.contextmanager
def output_folder(path):
    """Around a command that writes into the folder ``path``: a folder it created and left empty
    because it failed (bad input found late, an interruption) is removed again."""
    existed = os.path.exists(path)
    try:
        yield path
    except BaseException:
        if not existed:
            with contextlib.suppress(OSError):
                os.rmdir(path)          # only an empty folder
        raise


OUTPUT_FILES = {"png": "--png", "csv": "--csv", "results": "--results"}
"""Output-file options of the subcommands (attribute -> option), checked by :func:`check_outputs`."""


def check_outputs(args):
    """Check every output file the command line names (:data:`OUTPUT_FILES`) before anything runs."""
    for attr, option in OUTPUT_FILES.items():
        path = getattr(args, attr, None)
        if isinstance(path, str):
            (check_png if attr == "png" else check_file)(path, option)


def atomic_write_text(path, text):
    """Write ``text`` to ``path`` atomically (:func:`reliefvalve_lti.export.atomic_write_text`)."""
    from ..export import atomic_write_text as write
    return write(path, text)


def parse_range(option: str, text: str, unit: str, default_unit: str | None = None) -> "np.ndarray":
    """Parse ``A:B:N`` (units on A and/or B, e.g. ``0.3mm:2mm:100``, ``10:120L/min:50``) into
    N values in SI ``unit``.  A unit written only on B applies to A too; with no unit,
    ``default_unit`` (or SI).  Raises :class:`CLIError` naming ``option``."""
    parts = text.split(":")
    if len(parts) != 3:
        raise CLIError(f"{option}: {text!r} is not A:B:N (e.g. 0.3mm:2mm:100)")
    a, b, n = (s.strip() for s in parts)
    try:
        count = int(n)
    except ValueError:
        raise CLIError(f"{option}: N in {text!r} must be a whole number, got {n!r}") from None
    if count < 2 or count > 100_000:
        raise CLIError(f"{option}: N in {text!r} must be between 2 and 100000, got {count}")
    import re
    num = re.compile(r"^\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*$")
    b_unit = "" if num.match(b) else re.sub(r"^\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", "", b).strip()
    if num.match(a) and b_unit:
        a = f"{a} {b_unit}"
    elif num.match(a) and default_unit:
        a = f"{a} {default_unit}"
    if num.match(b) and default_unit:
        b = f"{b} {default_unit}"
    lo, hi = to_si(option, a, unit), to_si(option, b, unit)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo == hi:
        raise CLIError(f"{option}: {text!r} must give two different finite ends")
    import numpy as np
    return np.linspace(lo, hi, count)


def _parse_sets(items: Iterable[str]) -> dict:
    from ..parameters import resolve_name
    out = {}
    for item in items:
        if "=" not in item:
            raise CLIError(f"--set: {item!r} is not NAME=VALUE (e.g. d_r2=1.2mm)")
        name, value = item.split("=", 1)
        name = resolve_name(name.strip(), "--set")
        out[name] = value.strip()
    return out


def resolve_circuit(args, *, line_axes=()):
    """The circuit of the command line: the ``[circuit]`` table of ``--params`` < ``--line-length``,
    ``--line-diameter``, ``--source-volume``, ``--line-model``; None when no line is given.

    A subcommand that analyses the isolated valve (no ``circuit_ok`` default) refuses a line
    option (its ``[circuit]`` table is not used).  ``line_axes`` are the circuit axes of a study
    (``"line_length"``, ``"line_diameter"``): with one, a circuit is always built, and an axis over
    ``line_length`` needs no ``--line-length``.  Lengths and bores are checked for plausibility
    unless ``--allow-implausible``.
    """
    from ..circuit import circuit_from_mapping, load_circuit
    given = {k: getattr(args, k, None) for k in CIRCUIT_OPTIONS}
    given = {k: v for k, v in given.items() if v is not None}
    if getattr(args, "circuit_ok", False):
        for k, unit in (("line_length", "m"), ("line_diameter", "m"), ("source_volume", "m**3")):
            if k in given:
                v = to_si(CIRCUIT_OPTIONS[k], given[k], unit)
                if not math.isfinite(v) or v < 0 or (v == 0 and k != "source_volume"):
                    need = ">= 0" if k == "source_volume" else "positive"
                    raise CLIError(f"{CIRCUIT_OPTIONS[k]}: {given[k]!r} must be {need} and finite ({k} [{unit}])")
                given[k] = v
    if not getattr(args, "circuit_ok", False):
        if given:
            k = next(iter(given))
            raise CLIError(f"{CIRCUIT_OPTIONS[k]}: {getattr(args, 'command', None) or 'this subcommand'} analyses "
                           f"the isolated valve; a line applies to {', '.join(CIRCUIT_COMMANDS)}")
        return None
    table = load_circuit(args.params) if getattr(args, "params", None) else None
    values = {k: v for k, v in (table.to_dict() if table is not None else {}).items() if v is not None}
    values.update(given)
    if not given and table is None and not line_axes:
        return None
    if "line_length" not in values:
        if "line_length" not in line_axes:
            raise CLIError("--line-length: a circuit needs a line length, e.g. '7.5 m' (or a [circuit] table "
                           "in --params)")
        values["line_length"] = 1.0                        # placeholder: the axis gives every point its length
    circuit = circuit_from_mapping(values, source="the command line" if given else args.params)
    if not getattr(args, "allow_implausible", False):
        import numpy as np
        from ..study import check_axis_values
        for name in ("line_length", "line_diameter"):
            if name not in line_axes or name not in given:
                check_axis_values(name, np.atleast_1d(getattr(circuit, name)),
                                  option=CIRCUIT_OPTIONS[name] if name in given else name)
    return circuit


def describe_circuit(circuit, line_axes=()) -> str:
    """The circuit in words (m, mm, L) for a title; a length on an axis is not stated."""
    if "line_length" in line_axes or "line_diameter" in line_axes:
        from ..units import to_mm
        bore = "varied bore" if "line_diameter" in line_axes else f"{to_mm(circuit.line_diameter):.3g} mm bore"
        length = "varied length" if "line_length" in line_axes else f"{circuit.line_length:.4g} m"
        return (f"line of {length} x {bore} ({circuit.line_model}), source volume "
                f"{circuit.source_volume * 1e3:.3g} L")
    return circuit.describe()


def resolve(args, *, check: bool = True, line_axes=()) -> tuple[ValveParameters, float]:
    """Effective parameters and flow; sets ``args.circuit`` (:func:`resolve_circuit`).

    Parameters: Table 3 < parameter file < ``--set``.  Flow: ``--flow``, else the valve's
    ``rated_flow`` (from the file or ``--set rated_flow=...``).  Unless ``--allow-implausible``
    is given, the operating point at that flow is checked with
    :func:`reliefvalve_lti.steady_state.check_plausible` (``check=False`` skips it, for
    subcommands that run no analysis).  ``args.circuit`` is the circuit of the line options
    (None: the isolated valve).
    """
    from ..parameters import ValveParameters, load_parameter_file, resolve_name
    from ..steady_state import check_plausible
    args.circuit = resolve_circuit(args, line_axes=line_axes)
    values = {}
    if getattr(args, "params", None):
        values = load_parameter_file(args.params)
        values = {resolve_name(k, args.params): v for k, v in values.items()}
    sets = _parse_sets(getattr(args, "set", []) or [])
    allow = getattr(args, "allow_implausible", False)
    base = ValveParameters()
    if values:
        base = ValveParameters.from_mapping(values, allow_implausible=allow, source=args.params)
    params = ValveParameters.from_mapping(sets, base=base, allow_implausible=allow) if sets else base
    flow_text = getattr(args, "flow", None)
    flow = parse_flow(flow_text) if flow_text is not None else params.rated_flow
    if check:
        check_plausible(params, flow=flow, allow_implausible=allow)
    return params, flow


def emit_json(obj, stream=None):
    """Print ``obj`` as JSON (NaN/inf become null)."""
    stream = sys.stdout if stream is None else stream
    from ..export import json_safe
    json.dump(json_safe(obj), stream, indent=2, allow_nan=False)
    stream.write("\n")


def emit_table(rows, headers=None, stream=None, title=None):
    """Print rows as an aligned plain-text table."""
    stream = sys.stdout if stream is None else stream
    rows = [[str(c) for c in r] for r in rows]
    if headers:
        rows = [list(headers)] + rows
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))] if rows else []
    if title:
        stream.write(title + "\n")
    for k, r in enumerate(rows):
        stream.write("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() + "\n")
        if headers and k == 0:
            stream.write("  ".join("-" * w for w in widths) + "\n")


def write_csv(path, header, columns):
    """Write columns (equal-length sequences) under ``header`` as CSV, atomically."""
    from ..export import write_csv as _write_csv
    _write_csv(path, dict(zip(header, columns)))
