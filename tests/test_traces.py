"""Reading measured traces: units through pint, one-line errors naming file, line and culprit."""
import numpy as np
import pytest

from reliefvalve_lti.errors import ReliefValveError, UnitError
from reliefvalve_lti.traces import Trace, TraceError, read_trace, flow_profile_from_samples

GOOD = "t [s],p_s [MPa]\n0,0\n0.001,1.5\n0.002,3\n0.003,4.5\n"

# (id, file text, exception class, text the message must contain); "{f}" is the file path
MALFORMED = [
    ("empty", "", TraceError, "is empty"),
    ("comments-only", "# nothing\n# here\n", TraceError, "is empty"),
    ("no-unit", "t [s],p_s\n0,1\n1,2\n2,3\n3,4\n", TraceError, "line 1: column 2 header 'p_s' has no unit in brackets"),
    ("empty-brackets", "t [s],p_s []\n0,1\n1,2\n2,3\n3,4\n", TraceError, "column 'p_s' has empty brackets"),
    ("unknown-column", "t [s],p_z [MPa]\n0,1\n1,2\n2,3\n3,4\n", TraceError, "line 1: unknown column 'p_z'"),
    ("duplicate-column", "t [s],p_s [MPa],p_s [bar]\n0,1,1\n1,2,2\n2,3,3\n3,4,4\n", TraceError,
     "column 'p_s' appears twice"),
    ("no-time", "Q [L/min],p_s [MPa]\n0,1\n1,2\n2,3\n3,4\n", TraceError, "line 1: no time column"),
    ("no-channel", "t [s],Q [L/min]\n0,1\n1,2\n2,3\n3,4\n", TraceError, "line 1: no measured channel"),
    ("unknown-unit", "t [s],p_s [furlongz]\n0,1\n1,2\n2,3\n3,4\n", UnitError,
     "line 1: unit 'furlongz' of column 'p_s' is not a unit pint knows"),
    ("wrong-dimension", "t [s],p_s [mm]\n0,1\n1,2\n2,3\n3,4\n", UnitError,
     "line 1: unit 'mm' of column 'p_s' has the wrong dimension"),
    ("time-wrong-dimension", "t [MPa],p_s [MPa]\n0,1\n1,2\n2,3\n3,4\n", UnitError,
     "unit 'MPa' of column 't' has the wrong dimension"),
    ("code-in-unit", "t [s],p_s [__import__('os').getcwd()]\n0,1\n1,2\n2,3\n3,4\n", UnitError,
     "of column 'p_s' cannot be read"),
    ("nan-row", "t [s],p_s [MPa]\n0,1\n1,2\n2,nan\n3,4\n", TraceError, "line 4: column 'p_s' is nan"),
    ("inf-row", "# header next\nt [s],p_s [MPa]\n0,1\n1,inf\n2,3\n3,4\n", TraceError, "line 4: column 'p_s' is inf"),
    ("empty-cell", "t [s],p_s [MPa]\n0,1\n1,\n2,3\n3,4\n", TraceError, "line 3: column 'p_s' holds an empty cell"),
    ("text-cell", "t [s],p_s [MPa]\n0,1\n1,2\n2,abc\n3,4\n", TraceError, "line 4: column 'p_s' holds 'abc', not a number"),
    ("short-row", "t [s],p_s [MPa]\n0,1\n1\n2,3\n3,4\n", TraceError, "line 3: 1 fields, expected 2"),
    ("non-monotonic", "t [s],p_s [MPa]\n0,1\n0.2,2\n0.1,3\n0.3,4\n", TraceError,
     "line 4: time 0.1 s does not increase (previous 0.2 s)"),
    ("repeated-time", "t [ms],p_s [MPa]\n0,1\n1,2\n1,3\n3,4\n", TraceError, "line 4: time 0.001 s does not increase"),
    ("too-short", "t [s],p_s [MPa]\n0,1\n1,2\n", TraceError, "has 2 data lines; expected at least 4"),
    ("semicolons", "t [s];p_s [MPa]\n0;1\n1;2\n2;3\n3;4\n", TraceError, "line 1: the header 't [s];p_s [MPa]' is not comma"),
]


@pytest.mark.parametrize("case", MALFORMED, ids=[c[0] for c in MALFORMED])
def test_malformed_files_are_rejected_with_the_right_message(case, tmp_path):
    _, text, exc_type, needle = case
    f = tmp_path / "trace.csv"
    f.write_text(text)
    with pytest.raises(exc_type) as exc:
        read_trace(f)
    msg = str(exc.value)
    assert needle in msg, msg
    assert "\n" not in msg and str(f) in msg          # one line, names the file
    assert isinstance(exc.value, ReliefValveError)     # the CLI turns it into exit 2


def test_spreadsheet_bom_and_crlf_are_accepted(tmp_path):
    f = tmp_path / "excel.csv"
    f.write_bytes(b"\xef\xbb\xbft [s],p_s [MPa]\r\n0,1\r\n1,2\r\n2,3\r\n3,4\r\n")
    tr = read_trace(f)
    np.testing.assert_array_equal(tr["p_s"], [1e6, 2e6, 3e6, 4e6])


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(TraceError, match="does not exist"):
        read_trace(tmp_path / "nope.csv")
    with pytest.raises(TraceError, match="is a directory"):
        read_trace(tmp_path)


def test_units_are_converted_to_si(tmp_path):
    """bar, ms, L/min, um and psi through pint: 1 bar = 1e5 Pa, 1 L/min = 1/60000 m^3/s, 1 psi = 6894.757 Pa."""
    f = tmp_path / "t.csv"
    f.write_text("# a comment\nt [ms], Q [L/min] ,p_s [bar],x [um],y [mm],p_c [psi]\n"
                 "0,0,0,0,0,0\n1,90,10,50,0.1,100\n2,90,20,100,0.2,200\n3,90,30,150,0.3,300\n")
    tr = read_trace(f)
    assert tr.names == ("p_s", "x", "y", "p_c")
    np.testing.assert_allclose(tr.t, [0, 1e-3, 2e-3, 3e-3], rtol=1e-15)
    np.testing.assert_allclose(tr.flow, [0, 1.5e-3, 1.5e-3, 1.5e-3], rtol=1e-12)
    np.testing.assert_allclose(tr["p_s"], [0, 1e6, 2e6, 3e6], rtol=1e-12)
    np.testing.assert_allclose(tr["x"], [0, 5e-5, 1e-4, 1.5e-4], rtol=1e-12)
    np.testing.assert_allclose(tr["p_c"][1], 689475.7293168, rtol=1e-9)
    assert tr.units["p_s"] == "bar" and tr.units["Q"] == "L/min"


def test_to_csv_round_trip(tmp_path):
    t = np.linspace(0, 0.01, 11)
    tr = Trace(t=t, channels={"p_s": 2e7 * t, "x": 1e-4 * t}, flow=np.full(11, 1.5e-3), source="synthetic")
    f = tmp_path / "rt.csv"
    text = tr.to_csv(f)
    assert text.splitlines()[0] == "t [s],Q [m^3/s],p_s [Pa],x [m]"
    back = read_trace(f)
    np.testing.assert_array_equal(back.t, t)
    np.testing.assert_array_equal(back["p_s"], tr["p_s"])
    np.testing.assert_array_equal(back.flow, tr.flow)


def test_flow_profile_from_samples_follows_a_step_and_a_ramp():
    """A step sampled at 10 kHz needs 4 knots; a ramp 2 more; every sample within rtol of the profile."""
    t = np.linspace(0.0, 0.15, 1501)
    q = np.where(t < 0.05, 0.0, 1.5e-3)
    prof = flow_profile_from_samples(t, q)
    assert len(prof.times) == 4
    np.testing.assert_allclose(prof(t), q, atol=1e-15)
    ramp = np.clip((t - 0.02) / 0.1, 0, 1) * 1.5e-3 + 1e-6 * np.random.default_rng(0).standard_normal(t.size)
    prof = flow_profile_from_samples(t, ramp, rtol=1e-2)
    assert len(prof.times) < 12
    assert np.max(np.abs(prof(t) - np.clip(ramp, 0, None))) <= 1e-2 * 1.5e-3 * (1 + 1e-9)
    assert min(prof.flows) >= 0.0                       # negative noise clipped


def test_flow_profile_needs_a_flow_column():
    tr = Trace(t=np.arange(5) * 1e-3, channels={"p_s": np.ones(5)})
    with pytest.raises(TraceError, match="has no flow column"):
        tr.flow_profile()


def test_trace_plot_draws_each_channel():
    tr = Trace(t=np.linspace(0, 0.01, 11), channels={"p_s": np.linspace(0, 2e7, 11), "x": np.linspace(0, 1e-4, 11)})
    lines = tr.plot()
    assert set(lines) == {"p_s", "x"}
    np.testing.assert_allclose(lines["p_s"].get_ydata(), np.linspace(0, 20, 11))   # MPa
    np.testing.assert_allclose(lines["x"].get_xdata(), np.linspace(0, 10, 11))     # ms
    assert lines["x"].axes.get_ylabel().endswith("[mm]")
