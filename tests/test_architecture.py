"""The package's architecture as a tested contract.

* the import-linter contracts in ``pyproject.toml`` hold (``lint-imports``), and a deliberate
  upward import in a copy of the package breaks them (so the contracts can fail);
* no module imports another module's private (``_name``) definitions;
* no import cycle among the package's modules (the package's own ``__init__``, which only hands
  names on, aside).
"""
import ast
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib

import grimp
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "reliefvalve_lti")
LINT_IMPORTS = shutil.which("lint-imports") or os.path.join(sysconfig.get_path("scripts"), "lint-imports")


def _modules():
    """(dotted name, path, is_package) of every module of the package."""
    for folder, dirs, files in os.walk(PACKAGE):
        dirs[:] = [d for d in dirs if not d.startswith("__")]
        for f in sorted(files):
            if f.endswith(".py"):
                path = os.path.join(folder, f)
                rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                is_pkg = f == "__init__.py"
                yield (rel[: -len(".__init__")] if is_pkg else rel), path, is_pkg


def _resolve(module, is_pkg, node):
    """The absolute module an ``ImportFrom`` node imports from."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    base = base if is_pkg else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _private_imports():
    found = []
    for module, path, is_pkg in _modules():
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), path)
        for node in ast.walk(tree):
            if not isinstance(node, ast.ImportFrom):
                continue
            source = _resolve(module, is_pkg, node)
            if not source.startswith("reliefvalve_lti"):
                continue
            own_package = module if is_pkg else module.rpartition(".")[0]
            private = [i for i, part in enumerate(source.split(".")) if part.startswith("_")]
            if private and ".".join(source.split(".")[:private[0]]) != own_package:
                found.append(f"{module} imports from the private module {source}")
                continue
            for alias in node.names:
                name = alias.name
                if not name.startswith("_") or name.startswith("__"):
                    continue
                target = f"{source}.{name}"
                # a private *module* may be imported by the modules of its own package
                if os.path.exists(os.path.join(ROOT, *target.split(".")) + ".py") and \
                        target.rpartition(".")[0] == own_package:
                    continue
                found.append(f"{module} imports {name} from {source}")
    return found


def test_no_module_imports_another_modules_private_names():
    """``from .x import _y`` across modules is a defect: the name is x's own business."""
    assert _private_imports() == []


def test_no_import_cycles():
    """Tarjan's strongly connected components of the module graph: every one a single module."""
    graph = grimp.build_graph("reliefvalve_lti")
    mods = sorted(m for m in graph.modules if m != "reliefvalve_lti")
    edges = {m: sorted(t for t in graph.find_modules_directly_imported_by(m) if t != "reliefvalve_lti")
             for m in mods}
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for m in mods:
        if m not in index:
            visit(m)
    assert cycles == []


def test_import_contracts_hold():
    """``lint-imports`` with the contracts of pyproject.toml passes on the package as it is."""
    proc = subprocess.run([LINT_IMPORTS, "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        contracts = tomllib.load(fh)["tool"]["importlinter"]["contracts"]
    kept = proc.stdout.count(" KEPT")
    assert kept == len(contracts) >= 3


@pytest.mark.parametrize("low, high", [("reliefvalve_lti.steady_state", "reliefvalve_lti.margins"),
                                       ("reliefvalve_lti.plotting.frequency", "reliefvalve_lti.loops")])
def test_an_upward_import_breaks_the_contracts(tmp_path, low, high):
    """A copy of the package with one deliberate upward import fails ``lint-imports``."""
    shutil.copytree(PACKAGE, tmp_path / "reliefvalve_lti", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(os.path.join(ROOT, "pyproject.toml"), tmp_path / "pyproject.toml")
    path = tmp_path.joinpath(*low.split(".")).with_suffix(".py")
    path.write_text(path.read_text(encoding="utf-8") + f"\nimport {high}  # deliberate upward import\n",
                    encoding="utf-8")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    proc = subprocess.run([LINT_IMPORTS, "--no-cache"], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert proc.returncode == 1
    assert "BROKEN" in proc.stdout and low in proc.stdout and high in proc.stdout
