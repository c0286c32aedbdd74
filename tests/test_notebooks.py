"""The notebooks execute top to bottom (nbclient) and only import the library."""
import glob
import os

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOTEBOOKS = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))
REQUIRED = ["01_reproduce_paper.ipynb", "02_orifice_design.ipynb", "03_symbolic_derivation.ipynb"]


def test_required_notebooks_exist():
    names = [os.path.basename(n) for n in NOTEBOOKS]
    assert [r for r in REQUIRED if r not in names] == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_is_paired_with_its_text_source(path):
    """Each notebook is generated from notebooks/src/<name>.py (jupytext percent format)."""
    import jupytext
    src = os.path.join(ROOT, "notebooks", "src", os.path.basename(path)[:-6] + ".py")
    text_nb = jupytext.read(src)
    nb = nbformat.read(path, as_version=4)
    assert [(c.cell_type, c.source) for c in nb.cells] == [(c.cell_type, c.source) for c in text_nb.cells]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_runs(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.get("outputs"), "notebooks are committed without outputs"
            assert "def " not in cell.source, "no logic lives only in a notebook"
    os.environ.setdefault("MPLBACKEND", "Agg")
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
