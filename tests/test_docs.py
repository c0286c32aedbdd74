"""The documentation covers every public name: an entry in the API reference (docs/api.rst), a
docstring, and units in brackets on the parameter lines of numeric parameters.

The build itself (``python -m sphinx -W -n -b html docs docs/_build/html``) fails on a broken
cross-reference or a warning; these tests keep the coverage from slipping without a build."""
import ast
import importlib
import inspect
import os
import re

import pytest

import reliefvalve_lti

DOCS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs")

# Gaps in the docstrings of the modules of other parts, to be closed there: the tests fail when
# a new gap appears, and when a gap listed here is closed (then remove it from the list).
KNOWN_NUMERIC_PARAMETERS_WITHOUT_UNITS = set()
KNOWN_CONSTANTS_WITHOUT_DOCSTRING = set()

_NUMERIC = re.compile(r"\b(float|array_like|array-like|ndarray|complex)\b")
_UNIT = re.compile(r"\[[^\]]+\]")


def _api_entries():
    """Names listed in the autosummary tables of the public names in docs/api.rst."""
    with open(os.path.join(DOCS, "api.rst"), encoding="utf-8") as fh:
        text = fh.read()
    public = text.split("Supporting names")[0]
    entries = re.findall(r"^   ([A-Za-z_][A-Za-z0-9_]*)\s*$", public, flags=re.M)
    return entries


def _parameters(doc):
    """``[(name, type, description)]`` of a numpydoc Parameters section."""
    lines = inspect.cleandoc(doc).splitlines()
    out = []
    for i, line in enumerate(lines):
        if line.strip() == "Parameters" and i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:
            j = i + 2
            while j < len(lines):
                head = lines[j]
                if head.strip() and not head.startswith(" "):
                    if j + 1 < len(lines) and lines[j + 1].strip() and set(lines[j + 1].strip()) == {"-"}:
                        break  # next section
                    name, _, typ = head.partition(" : ")
                    desc = []
                    j += 1
                    while j < len(lines) and (lines[j].startswith(" ") or not lines[j].strip()):
                        desc.append(lines[j].strip())
                        j += 1
                    out.append((name.strip(), typ.strip(), " ".join(desc)))
                    continue
                j += 1
            break
    return out


def _attribute_docstrings(module):
    tree = ast.parse(inspect.getsource(importlib.import_module(module)))
    found = {}
    for a, b in zip(tree.body, tree.body[1:]):
        if isinstance(a, (ast.Assign, ast.AnnAssign)) and isinstance(b, ast.Expr) \
                and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str):
            for t in (a.targets if isinstance(a, ast.Assign) else [a.target]):
                if isinstance(t, ast.Name):
                    found[t.id] = b.value.value
    return found


def test_every_public_name_has_one_api_entry():
    entries = _api_entries()
    assert sorted(entries) == sorted(set(entries)), "a name is listed twice in docs/api.rst"
    assert set(entries) == set(reliefvalve_lti.__all__), (
        f"missing from docs/api.rst: {sorted(set(reliefvalve_lti.__all__) - set(entries))}; "
        f"not public: {sorted(set(entries) - set(reliefvalve_lti.__all__))}")


@pytest.mark.parametrize("name", reliefvalve_lti.__all__)
def test_public_name_has_a_docstring(name):
    obj = getattr(reliefvalve_lti, name)
    if inspect.isfunction(obj) or inspect.isclass(obj):
        assert inspect.getdoc(obj), f"{name} has no docstring"
    elif name not in KNOWN_CONSTANTS_WITHOUT_DOCSTRING:
        module = f"reliefvalve_lti.{reliefvalve_lti._WHERE[name]}"
        assert _attribute_docstrings(module).get(name), f"{name} has no docstring after its assignment in {module}"


def test_numeric_parameters_carry_units_in_brackets():
    """Every parameter of a public function or class whose type is numeric (float, array_like,
    ndarray) gives its unit in brackets, ``[m^3/s]`` or ``[-]`` (objects such as
    ValveParameters, choices and flags carry their units in their own documentation)."""
    missing = set()
    for name in reliefvalve_lti.__all__:
        obj = getattr(reliefvalve_lti, name)
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        for param, typ, desc in _parameters(inspect.getdoc(obj) or ""):
            if _NUMERIC.search(typ) and not _UNIT.search(desc):
                missing.add((name, param))
    assert missing - KNOWN_NUMERIC_PARAMETERS_WITHOUT_UNITS == set(), "numeric parameters without a unit"
    assert KNOWN_NUMERIC_PARAMETERS_WITHOUT_UNITS - missing == set(), "fixed: remove from the known list"


def test_parameter_parser_reads_numpydoc():
    """The small Parameters parser used above, on a docstring of known content."""
    doc = reliefvalve_lti.coefficients.__doc__
    params = _parameters(doc)
    assert [p[0] for p in params] == ["params", "flow", "op"]
    assert params[1][1] == "float or array_like, optional" and "[m^3/s]" in params[1][2]


def test_cli_reference_is_generated_from_the_parser():
    with open(os.path.join(DOCS, "cli.md"), encoding="utf-8") as fh:
        text = fh.read()
    assert ":module: reliefvalve_lti.cli" in text and ":func: build_parser" in text
    assert "operating-point" not in text  # no copied subcommand list


def test_command_tour_lists_every_subcommand():
    """docs/commands.md (the tour, written by hand) has one row per subcommand of the parser, in
    any order, and no row for a subcommand that does not exist."""
    import argparse
    from reliefvalve_lti.cli import build_parser
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    with open(os.path.join(DOCS, "commands.md"), encoding="utf-8") as fh:
        text = fh.read()
    rows = re.findall(r"^\| `([a-z-]+)[ `]", text, flags=re.M)
    assert sorted(rows) == sorted(sub.choices), (sorted(set(sub.choices) - set(rows)), sorted(set(rows) - set(sub.choices)))
