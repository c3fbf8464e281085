"""Every import of the shipped packages and the tests resolves to a declared dependency.

An AST scan of the source against ``pyproject.toml``: a module imported at module level by a
shipped package must come from the standard library, the project itself, or a distribution in
``[project] dependencies``; one imported inside a function (an optional feature, e.g. Ray) may come
from an extra instead; the tests may use the ``test`` extra as well. A package that is installed on
this machine but not declared fails here, not on a user's machine.
"""
from __future__ import annotations

import ast
import importlib.metadata
import importlib.util
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SHIPPED = ("hound_deploy", "hw", "sim2sim", "trainer", "dashboards")
LOCAL = set(SHIPPED) | {"tests", "benchmarks"} | {p.stem for p in (ROOT / "benchmarks").glob("*.py")}
"""The project's own modules (a benchmark script imports its siblings, e.g. ``host``, by name)."""


def _dist(requirement: str) -> str:
    """PEP 503 normalised distribution name of a PEP 508 requirement string."""
    name = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", requirement.strip()).group(0)
    return re.sub(r"[-_.]+", "-", name).lower()


CORE = {_dist(r) for r in PYPROJECT["project"]["dependencies"]}
EXTRAS = {k: {_dist(r) for r in v} for k, v in PYPROJECT["project"]["optional-dependencies"].items()}
PROVIDERS = {m: {_dist(d) for d in ds} for m, ds in importlib.metadata.packages_distributions().items()}


def _providers(module: str) -> set[str]:
    """Distributions that install ``module``: from their top-level names, or, for a package laid
    out under a prefix of its own (cmeel's ``pin`` puts ``pinocchio`` in ``cmeel.prefix/``), the
    distribution whose files hold the module's import location."""
    if module in PROVIDERS:
        return PROVIDERS[module]
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin:
        return set()
    origin = Path(spec.origin).resolve()
    return {_dist(d.metadata["Name"]) for d in importlib.metadata.distributions()
            if any(Path(d.locate_file(f)).resolve() == origin for f in d.files or ()
                   if f.name == origin.name)}


def _imports(path: Path) -> list[tuple[str, bool, int]]:
    """(top-level module, imported at module level, line) for each absolute import in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    nested = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
              for n in ast.walk(f)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        out.extend((n.split(".")[0], id(node) not in nested, node.lineno) for n in names)
    return out


def _undeclared(folders: tuple[str, ...], allowed_top: set[str], allowed_nested: set[str]) -> list[str]:
    bad = []
    for folder in folders:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for module, top, line in _imports(path):
                if module in sys.stdlib_module_names or module in LOCAL or module == "__future__":
                    continue
                allowed = allowed_top if top else allowed_nested
                providers = _providers(module)
                where = f"{path.relative_to(ROOT)}:{line}"
                if not providers:
                    bad.append(f"{where}: {module!r} is provided by no installed distribution")
                elif not providers & allowed:
                    bad.append(f"{where}: {module!r} comes from {sorted(providers)}, not declared")
    return bad


def test_shipped_packages_import_only_declared_dependencies():
    everything = CORE.union(*EXTRAS.values())
    assert _undeclared(SHIPPED, CORE, everything) == []


def test_tests_import_only_declared_dependencies():
    allowed = CORE | EXTRAS["test"]
    assert _undeclared(("tests", "benchmarks"), allowed, allowed) == []


def test_the_scan_catches_an_undeclared_import(tmp_path, monkeypatch):
    """The scan itself can fail: a module that no declared distribution provides is reported."""
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text("import numpy\nimport pytest\n\ndef f():\n    import json\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    bad = _undeclared(("pkg",), {"numpy"}, {"numpy"})
    assert len(bad) == 1 and "'pytest'" in bad[0] and "m.py:2" in bad[0]
