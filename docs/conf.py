"""Sphinx configuration of the reliefvalve_lti documentation.

Build (warnings are errors, nitpicky):  python -m sphinx -W -n -b html docs docs/_build/html
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(HERE, "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")

import reliefvalve_lti  # noqa: E402

project = "reliefvalve_lti"
author = "reliefvalve_lti developers"
copyright = "reliefvalve_lti developers, BSD-3-Clause"
release = version = reliefvalve_lti.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_nb",
    "sphinxarg.ext",
    "reliefvalve_docs",
]

exclude_patterns = ["_build", "**/.ipynb_checkpoints", "notebooks/src"]
templates_path = ["_templates"]

# -- API reference: autosummary pages of the public names, numpydoc docstrings ----------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_typehints = "none"            # types are in the numpydoc Parameters sections
numpydoc_show_class_members = False   # each class page lists its members through autosummary
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# -- cross-references: nitpicky for the package's own names; others are not linked ------------
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(numpy|np|scipy|control|matplotlib|dask|distributed|pint|sympy|sp|numba|concurrent)(\..*)?"),
    (r"py:.*", r"(optional|array_like|array-like|callable|dict|list|tuple|float|int|str|bool|None|ndarray)"),
]

# -- notebooks and markdown -------------------------------------------------------------------
nb_execution_mode = "off"             # rendered as stored; the test suite executes them
nb_custom_formats = {".ipynb": "reliefvalve_docs.read_notebook"}
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]   # the included REPORT.md starts its sections at level 2

# -- HTML -------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"reliefvalve_lti {release}"
html_theme_options = {"navigation_depth": 2, "show_toc_level": 2}
html_static_path = []
