"""Every ``--png`` option takes the same files: a .png name, in a folder that exists or can be made,
checked before the command computes anything (one line on stderr, exit 2, nothing written)."""
import os

import pytest

from reliefvalve_lti.cli import main

COMMANDS = {
    "map": ["map", "--x", "d_r2=0.5mm:1mm:2", "--y", "flow=30:90L/min:2", "--executor", "serial", "--quiet"],
    "hysteresis": ["hysteresis", "--param", "d_r2=0.26mm:0.22mm:2", "--dwell", "0.1 s", "--executor", "serial"],
    "simulate step": ["simulate", "step", "--t-end", "0.06"],
    "fit": ["fit", "no-such-trace.csv", "--out", "fitted.toml"],
}


def _bad_paths(tmp_path):
    (tmp_path / "file").write_text("")
    (tmp_path / "folder.png").mkdir()
    return {"other format": str(tmp_path / "map.jpg"), "no extension": str(tmp_path / "map"),
            "under a file": str(tmp_path / "file" / "map.png"), "a folder": str(tmp_path / "folder.png"),
            "empty": ""}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_png_refused_before_anything_runs(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for why, path in _bad_paths(tmp_path).items():
        assert main(COMMANDS[command] + ["--png", path]) == 2, (command, why)
        out, err = capsys.readouterr()
        assert out == "" and err.count("\n") == 1 and err.startswith("reliefvalve: error: --png:"), (command, why, err)
        assert repr(path) in err
    left = sorted(os.listdir(tmp_path))
    assert left == ["file", "folder.png"], left          # no fitted.toml, no image, no temporary


def test_png_in_a_new_folder_is_written(tmp_path, capsys):
    """A folder that does not exist yet is made, by every command alike (here ``map``)."""
    target = tmp_path / "new" / "deeper" / "MAP.PNG"
    assert main(COMMANDS["map"] + ["--png", str(target)]) == 0
    assert target.read_bytes()[:4] == b"\x89PNG"
    assert sorted(os.listdir(target.parent)) == ["MAP.PNG"]
