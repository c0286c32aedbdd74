"""Sphinx directives that generate documentation tables from the code (never copied by hand).

``.. rv-parameters::``
    The plausible range of every field of :class:`reliefvalve_lti.ValveParameters`, from its
    metadata (symbol, SI unit, range; the range check of a value uses the same metadata).
``.. rv-table2::``
    The reconstructed Table 2 from :func:`reliefvalve_lti.symbolic.table2_entries`, with its
    value at Table 3 and 90 L/min from :func:`reliefvalve_lti.coefficients`.
``.. rv-table1::``
    Table 1 as derived by differentiation (:func:`reliefvalve_lti.symbolic.table1`) and the
    coefficients' SI units and values.

Cross-references: a docstring's unqualified reference (``:data:`METRIC_NAMES```) names an
object of the docstring's own class or module, and ``reliefvalve_lti.<module>.<name>`` of a
public name is the same object as ``reliefvalve_lti.<name>``; :func:`resolve_package_reference`
resolves both (and, in an autosummary table, where the docstring's module is not known, the
one documented object of that name).  A reference that still finds no documented target stays
a (nitpicky) warning, so a broken reference fails the build.

Notebooks are read with their language set to Python (the repository stores them without
kernel metadata), so that their code is highlighted.
"""
from __future__ import annotations

from docutils import nodes
from sphinx.util.docutils import SphinxDirective


def _cell(content):
    entry = nodes.entry()
    if isinstance(content, nodes.Node):
        entry += nodes.paragraph("", "", content)
    else:
        entry += nodes.paragraph(text=str(content))
    return entry


def _table(headers, rows, widths=None):
    table = nodes.table()
    group = nodes.tgroup(cols=len(headers))
    table += group
    for w in widths or [1] * len(headers):
        group += nodes.colspec(colwidth=w)
    head = nodes.thead()
    group += head
    row = nodes.row()
    for h in headers:
        row += _cell(h)
    head += row
    body = nodes.tbody()
    group += body
    for r in rows:
        row = nodes.row()
        for c in r:
            row += _cell(c)
        body += row
    return table


def _literal(text):
    return nodes.literal(text=text)


def _math(latex):
    return nodes.math(latex, latex)


def _unit(text):
    return text.replace("**", "^")


class ParametersDirective(SphinxDirective):
    """The plausible range of every parameter, from the metadata of ValveParameters (the page
    shows the full parameter table from the same metadata, parameter_table_markdown())."""

    def run(self):
        import dataclasses
        from reliefvalve_lti import ValveParameters
        rows = []
        for f in dataclasses.fields(ValveParameters):
            m = f.metadata
            lo, hi = m["plausible"]
            rows.append([_literal(f.name), _unit(m["unit"]),
                         {"positive": f"{lo:g} to {hi:g}", "stroke": f"{lo:g} to {hi:g}, or none",
                          "restitution": "0 to 1 (1 excluded)"}.get(m["kind"], m["kind"])])
        return [_table(["symbol", "SI unit", "plausible range (SI)"], rows, [10, 10, 20])]


class Table2Directive(SphinxDirective):
    """The reconstructed Table 2 with expressions, units, meaning, evidence and values."""

    def run(self):
        import sympy as sp
        from reliefvalve_lti import coefficients, symbolic
        c = coefficients()
        rows = []
        for name, e in symbolic.table2_entries().items():
            rows.append([_math(sp.latex(sp.Symbol(name))), _math(sp.latex(e.display)), e.unit, e.meaning,
                         e.evidence, f"{float(c[name]):.5g}"])
        return [_table(["symbol", "expression", "unit", "meaning", "evidence", "value (Table 3, 90 L/min)"],
                       rows, [8, 22, 8, 24, 28, 10])]


class Table1Directive(SphinxDirective):
    """Table 1 derived by differentiation, with units and values."""

    def run(self):
        import sympy as sp
        from reliefvalve_lti import coefficients, symbolic
        from reliefvalve_lti.coefficients import COEFFICIENT_UNITS
        c = coefficients()
        rows = []
        t1 = symbolic.table1()
        d = symbolic.damping()
        exprs = dict(t1, f_1=d["f_1"], f_2=d["f_2"])
        for name, expr in exprs.items():
            rows.append([_math(sp.latex(sp.Symbol(name))), _math(sp.latex(expr)), COEFFICIENT_UNITS[name],
                         f"{float(c[name]):.5g}"])
        return [_table(["symbol", "derived expression", "SI unit", "value (Table 3, 90 L/min)"], rows,
                       [10, 50, 15, 15])]


def read_notebook(text):
    """Read a stored notebook, marking its language as Python (myst-nb custom reader)."""
    import nbformat
    nb = nbformat.reads(text, as_version=4)
    nb.metadata.setdefault("language_info", {"name": "python", "pygments_lexer": "ipython3"})
    return nb


def _docstring_object(node):
    """The dotted path of the object whose docstring holds ``node`` (from its source), or None."""
    source = node.source or ""
    if "docstring of reliefvalve_lti." not in source:
        return None
    return source.rsplit("docstring of ", 1)[1].strip()


def _public_alias(path):
    """``reliefvalve_lti.<module>.<Name>[.rest]`` -> ``reliefvalve_lti.<Name>[.rest]`` for a public name."""
    import reliefvalve_lti
    parts = path.split(".")
    if len(parts) >= 3 and parts[0] == "reliefvalve_lti" and parts[2] in reliefvalve_lti.__all__ \
            and reliefvalve_lti._WHERE[parts[2]] == parts[1]:
        return ".".join(["reliefvalve_lti"] + parts[2:])
    return None


def resolve_package_reference(app, env, node, contnode):
    """``missing-reference`` handler for the package's own Python references (see the module docstring)."""
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip("~.")
    candidates = [target] if target.startswith("reliefvalve_lti.") else []
    if not candidates:
        scope = _docstring_object(node)
        while scope and scope.count("."):
            candidates.append(f"{scope}.{target}")
            scope = scope.rsplit(".", 1)[0]
        candidates.append(f"reliefvalve_lti.{target}")
    candidates += [a for a in map(_public_alias, list(candidates)) if a]
    domain = env.get_domain("py")
    if _docstring_object(node) is None and not target.startswith("reliefvalve_lti."):
        # a docstring's summary line in an autosummary table: its module is unknown here, so
        # take the one documented object of the package with that name, if there is exactly one
        unique = [n for n in domain.objects if n.startswith("reliefvalve_lti.") and n.endswith("." + target)]
        candidates += unique if len(unique) == 1 else []
    for candidate in candidates:
        new = node.deepcopy()
        new["reftarget"] = candidate
        new["refspecific"] = False
        found = domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], candidate, new, contnode)
        if found is not None:
            return found
    return None


class ModulesDirective(SphinxDirective):
    """A ``py:module`` target and the docstring's first line for every module of the package."""

    def run(self):
        import importlib
        import pkgutil
        import reliefvalve_lti
        from docutils.statemachine import StringList
        found = pkgutil.walk_packages(reliefvalve_lti.__path__, "reliefvalve_lti.")
        names = ["reliefvalve_lti"] + sorted(m.name for m in found if not m.name.endswith("__main__"))
        lines = []
        for name in names:
            if name.rpartition(".")[2] in reliefvalve_lti.__all__:
                continue  # coefficients, block_diagram: the package attribute is the function
            doc = (importlib.import_module(name).__doc__ or "").strip().splitlines()
            first = doc[0].strip() if doc else ""
            lines += [f".. py:module:: {name}", "", f"``{name}``", f"   {_plain(first)}", ""]
        container = nodes.definition_list()
        self.state.nested_parse(StringList(lines, source="rv-modules"), self.content_offset, container)
        return container.children


def _plain(text):
    """A docstring line without inline markup that would need resolving."""
    import re
    return re.sub(r":\w+:`~?([^`]+)`", r"``\1``", text).replace("*", "\\*")


def setup(app):
    app.connect("missing-reference", resolve_package_reference)
    app.add_directive("rv-parameters", ParametersDirective)
    app.add_directive("rv-modules", ModulesDirective)
    app.add_directive("rv-table2", Table2Directive)
    app.add_directive("rv-table1", Table1Directive)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
