"""Atomic writes of reliefvalve_lti.export: content, no temporaries left, permissions from the umask."""
import os
import stat

import pytest

from reliefvalve_lti.errors import OutputError
from reliefvalve_lti.export import atomic_write_text, atomic_write_bytes, atomic_path, write_csv, csv_text


@pytest.fixture
def umask():
    """Set the process umask for one test and restore it afterwards."""
    old = os.umask(0o022)
    os.umask(old)

    def set_(mask):
        os.umask(mask)
    yield set_
    os.umask(old)


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o027, 0o640), (0o077, 0o600)])
def test_new_files_follow_the_umask(tmp_path, umask, mask, expected):
    """A new file gets 0666 & ~umask, as open(path, 'w') would give (0644 under 022, 0640 under 027)."""
    umask(mask)
    t, b, c = tmp_path / "a.txt", tmp_path / "a.png", tmp_path / "a.csv"
    atomic_write_text(t, "text")
    atomic_write_bytes(b, b"\x89PNG")
    write_csv(c, {"x": [1.0, 2.0]})
    with atomic_path(tmp_path / "b.png") as tmp:
        with open(tmp, "wb") as fh:
            fh.write(b"png")
    for f in (t, b, c, tmp_path / "b.png"):
        assert _mode(f) == expected, (f, oct(_mode(f)))
    assert t.read_text() == "text" and b.read_bytes() == b"\x89PNG" and c.read_text() == "x\n1.0\n2.0\n"
    assert sorted(os.listdir(tmp_path)) == ["a.csv", "a.png", "a.txt", "b.png"]


def test_existing_file_keeps_its_mode(tmp_path, umask):
    umask(0o022)
    f = tmp_path / "r.md"
    f.write_text("old")
    os.chmod(f, 0o664)
    atomic_write_text(f, "new")
    assert f.read_text() == "new" and _mode(f) == 0o664


def test_failed_write_leaves_nothing(tmp_path):
    f = tmp_path / "x.png"
    with pytest.raises(RuntimeError):
        with atomic_path(f) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(b"half")
            raise RuntimeError("interrupted")
    assert os.listdir(tmp_path) == []


def test_unwritable_folder_raises_output_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutputError, match="cannot be written"):
        atomic_write_text(blocker / "sub" / "a.txt", "x")


def test_csv_text_full_precision_and_booleans():
    assert csv_text({"a": [0.1 + 0.2], "ok": [True]}) == "a,ok\n0.30000000000000004,1\n"


def test_every_result_dict_is_strict_json():
    """to_dict() of the results that hold undefined numbers (NaN, inf) is strict JSON: null there.
    A chattering step has no settling time, a stable circuit an infinite gain margin, the small
    valve no upper d_r2 of Condition II."""
    import json
    import math
    import numpy as np
    from reliefvalve_lti import ValveParameters, simulate_step
    from reliefvalve_lti.circuit import Circuit
    from reliefvalve_lti.circuit_stability import circuit_stability
    from reliefvalve_lti.normalisation import dr2_ranges, normalisation_curves
    from reliefvalve_lti.units import from_lpm
    small = ValveParameters.from_toml(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                                   "examples", "small_valve.toml"))
    chatter = simulate_step(ValveParameters(V_A=15e-6), t_end=0.1, dt_out=1e-4)
    assert math.isnan(chatter.metrics["settling_time"])
    results = {"step": chatter, "circuit": circuit_stability(circuit=Circuit(line_length=1.0)),
               "ranges": dr2_ranges(small), "curves": normalisation_curves(n=50)}
    for name, r in results.items():
        d = r.to_dict()
        text = json.dumps(d, allow_nan=False)          # raises on NaN or inf
        assert "NaN" not in text and "Infinity" not in text, name
    assert results["step"].to_dict()["metrics"]["settling_time"] is None
    assert np.isnan(results["ranges"].condition_II_max) == (results["ranges"].to_dict()["condition_II_max"] is None)
    assert from_lpm(40.0) == pytest.approx(small.rated_flow)
