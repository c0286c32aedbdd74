"""Fuzzing the command line in-process: random but realistic argument lists.

Whatever a user types, ``main(argv)`` returns 0, 1 or 2, never lets a traceback escape, and a
non-zero exit prints exactly one line on stderr.  Subcommands, options and values are drawn by
hypothesis: numbers with and without units, wrong units, odd spacing, quotes, empty strings,
huge and tiny values, parameter names right and wrong.  The heavy subcommands (the report, maps
and sweeps on big grids, uncertainty with many samples) are left to their own tests; here they
get only small sizes.
"""
import contextlib
import io
import os
import tempfile

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from reliefvalve_lti.cli import main

NUMBERS = st.one_of(
    st.sampled_from(["0", "1", "-1", "0.8", "90", "1e-9", "1e9", "1e308", "-0", ".5", "5.", "nan", "inf",
                     "-inf", "1e", "1..2", "0x10", "1_000", "٣"]),
    st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
    st.integers(-10 ** 12, 10 ** 12).map(str),
)
UNITS = st.sampled_from(["", "mm", " mm", "m", "L/min", " l/s", "L/min ", "MPa", "bar", "Pa", "kg", "deg",
                         "furlongz", "mL", "m^3/s", "m**3/s", "N/mm", "s", "ms", "1/s", "%", "'", '"',
                         " ; rm -rf /", "__import__('os')", "()", "mm mm", "µm"])
QUANTITY = st.one_of(
    st.builds(lambda n, u, pad: f"{pad}{n}{u}{pad}", NUMBERS, UNITS, st.sampled_from(["", " ", "  ", "\t"])),
    st.sampled_from(["", " ", "'90 L/min'", '"0.8 mm"', "90 L/min 3", "L/min", "==", "=", ":", "::",
                     "1:2", "1:2:3", "0.5mm:1mm:3", "10:120L/min", "10:120L/min:4", "2mm:0.2mm:3",
                     "0.1mm:2mm:0", "a:b:c", "1:2:1e9"]),
)
NAMES = st.sampled_from(["d_r2", "V_A", "V_B", "k_2", "x_0", "y_0", "d_2", "E", "rho", "alpha", "f_2",
                         "flow", "dr2", "", "d_r2 ", "D_R2", "__class__"])
SETTING = st.builds(lambda n, q: f"{n}={q}", NAMES, QUANTITY) | QUANTITY
MODEL = st.sampled_from(["original", "contrast", "both", "", "Original", "x"])

OUT_DIR = tempfile.mkdtemp(prefix="reliefvalve-fuzz-")
"""Where the drawn --png paths point (a file in it is made once, to stand in a path's way)."""
open(os.path.join(OUT_DIR, "file"), "w").close()
PNGS = st.sampled_from([os.path.join(OUT_DIR, n) for n in
                        ("a.png", "b.PNG", "missing/c.png", "file/d.png", "e.jpg", "f", "g.png.tmp", "")]
                       + [OUT_DIR, "", "/dev/null", "/proc/x.png"])
"""--png values: writable, in a new folder, under a file, other extensions, a folder, unwritable
(every ``--png`` takes only a .png name)."""


@pytest.fixture(scope="module", autouse=True)
def _remove_out_dir():
    yield
    import shutil
    shutil.rmtree(OUT_DIR, ignore_errors=True)

COMMON = [("--flow", QUANTITY), ("--set", SETTING), ("--allow-implausible", None), ("--json", None)]
"""Options of every analysis subcommand (values drawn by the strategy; None: a flag)."""

SUBCOMMANDS = {
    "params": [("--toml", None)],
    "operating-point": [],
    "coefficients": [],
    "poles": [("--model", MODEL)],
    "static": [("--range", QUANTITY)],
    "loops": [],
    "margins": [("--model", MODEL)],
    "condition": [("--tolerance", QUANTITY)],
    "locus": [("--param", NAMES), ("--range", st.sampled_from(["0.5mm:1mm:3", "1mm:2mm:2", "0:1:2", "x"])),
              ("--model", MODEL)],
    "sweep": [("--param", st.sampled_from(["d_r2=0.5mm:1mm:2", "V_A=1L:2L:2", "d_r2=1:2:2", "k=1:2:2"])),
              ("--flows", st.sampled_from(["1", "2", "0", "-1", "x"])), ("--flow-range", QUANTITY),
              ("--model", MODEL), ("--executor", st.sampled_from(["serial", "threads", "gpu"])),
              ("--quiet", None)],
    "map": [("--x", st.sampled_from(["d_r2=0.5mm:1mm:2", "V_A=1L:2L:2", "d_r2=x", "flow=30:90L/min:2"])),
            ("--y", st.sampled_from(["flow=30:90L/min:2", "d_r2=0.5mm:1mm:2", "flow=0:1:2", ""])),
            ("--model", MODEL), ("--executor", st.sampled_from(["serial", "threads"])), ("--quiet", None),
            ("--png", PNGS)],
    "uncertainty": [("--samples", st.sampled_from(["2", "3", "0", "-4", "x", "1e9"])),
                    ("--seed", st.sampled_from(["0", "1", "-1", "x"])),
                    ("--d-r2", st.sampled_from(["0.4mm,0.8mm", "0.8mm", "", "x", "-1mm"])),
                    ("--flows", st.sampled_from(["1", "2", "0"])), ("--executor", st.sampled_from(["serial"])),
                    ("--quiet", None)],
    "recommend": [("--min-damping", st.sampled_from(["0.05", "0.1", "-1", "2", "x", "nan", ""])),
                  ("--flow-range", QUANTITY), ("--flows", st.sampled_from(["2", "3", "0"])),
                  ("--d-r2-range", st.sampled_from(["0.3mm:1mm", "1mm:0.3mm", "x", "0:1"])),
                  ("--grid", st.sampled_from(["4", "0", "x"]))],
    "simulate step": [("--t-end", st.sampled_from(["0.06", "60 ms", "0", "-1", "x", "1e9"])),
                      ("--t-step", st.sampled_from(["0.05", "50ms", "1", "-1"])),
                      ("--model", MODEL), ("--rtol", st.sampled_from(["1e-6", "0", "x", "1"])),
                      ("--png", PNGS)],
}
"""Each subcommand with its own options (heavy ones limited to small sizes)."""

SAFE_DEFAULTS = {"sweep": ["--flows", "2", "--param", "d_r2=0.5mm:1mm:2", "--executor", "serial", "--quiet"],
                 "map": ["--x", "d_r2=0.5mm:1mm:2", "--y", "flow=30:90L/min:2", "--executor", "serial",
                         "--quiet"],
                 "uncertainty": ["--samples", "2", "--flows", "2", "--d-r2", "0.8mm", "--executor", "serial",
                                 "--quiet"],
                 "recommend": ["--min-damping", "0.05", "--flows", "2", "--grid", "4"],
                 "simulate step": ["--t-end", "0.06"],
                 "locus": ["--range", "0.5mm:1mm:3"]}
"""Small sizes prepended so that a drawn list cannot ask for a long computation by omission
(a later option of the same name overrides them, as argparse does)."""


@st.composite
def argument_lists(draw):
    name = draw(st.sampled_from(sorted(SUBCOMMANDS)))
    argv = name.split() + list(SAFE_DEFAULTS.get(name, []))
    options = COMMON + SUBCOMMANDS[name]
    for _ in range(draw(st.integers(0, 4))):
        opt, values = draw(st.sampled_from(options))
        argv.append(opt)
        if values is not None and draw(st.integers(0, 9)) > 0:   # sometimes the value is missing
            argv.append(draw(values))
    if draw(st.integers(0, 19)) == 0:
        argv.append(draw(st.sampled_from(["--bogus", "-x", "extra", "--", "--help=x"])))
    return argv


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as exc:   # argparse's --help exits 0 through SystemExit inside main
            status = exc.code
    return status, out.getvalue(), err.getvalue()


@pytest.mark.slow
@settings(max_examples=300, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(argv=argument_lists())
def test_no_traceback_and_a_one_line_error(argv):
    """Exit 0, 1 or 2; no exception escapes; a non-zero exit says one line on stderr."""
    status, out, err = _run(argv)
    assert status in (0, 1, 2), (argv, status, err)
    assert "Traceback" not in err, (argv, err)
    if status != 0:
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1, (argv, err)
    # nothing half-written: no temporary file is left next to a --png target
    left = [os.path.join(d, f) for d, _, files in os.walk(OUT_DIR) for f in files if f.endswith(".tmp.png")
            or (f.startswith(".") and ".tmp" in f)]
    assert not left, (argv, left)
