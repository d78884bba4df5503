"""The package's import graph has no cycles, between modules or between subpackages.

A cycle means no layer can be loaded, tested or reasoned about without the one above it. Every
module under ``usn_drake/`` is parsed with ``ast`` (nothing is imported) and every ``import`` /
``from ... import`` naming a ``usn_drake`` module counts, wherever it stands: at the top, in a
function (it runs when the function does), in a ``try``. Imports under ``if TYPE_CHECKING:`` do not
count: they never execute, so they cannot make a cycle at run time. Relative imports are resolved.
Importing ``a.b.c`` also runs the packages ``a.b`` above it, so those count too (except the
importer's own packages, already running). Imports by name in strings (``importlib``) are not seen.

Two graphs: modules, and subpackages (``usn_drake.station``, ``usn_drake.systems``, ...; a module
directly in ``usn_drake/`` is its own node). ``usn_drake/lcmtypes`` (lcm-gen's code) is left out.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "usn_drake"
EXCLUDED = ("usn_drake.lcmtypes",)


@dataclass(frozen=True)
class Import:
    source: str       # importing module
    target: str       # imported module
    runs: tuple       # the modules the statement runs: the target and the packages above it
    where: str        # file:line of the statement


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _excluded(name: str) -> bool:
    return any(name == e or name.startswith(e + ".") for e in EXCLUDED)


def package_modules() -> dict[str, Path]:
    """Every module of the package, by dotted name (a package by its ``__init__.py``)."""
    modules = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py")) if "__pycache__" not in p.parts}
    return {name: path for name, path in modules.items() if not _excluded(name)}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
           (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _statements(node: ast.AST):
    """Every import statement that runs at some time: all but those under ``if TYPE_CHECKING:``."""
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        yield node
        return
    skip_body = isinstance(node, ast.If) and _is_type_checking(node.test)
    for child in node.orelse if skip_body else ast.iter_child_nodes(node):
        yield from _statements(child)


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _named(node: ast.Import | ast.ImportFrom, importer: str, is_package: bool, modules) -> list[str]:
    """The modules one statement names: ``from a import b`` names ``a.b`` if that is a module."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        package = importer if is_package else importer.rpartition(".")[0]
        anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
        base = ".".join(anchor + ([node.module] if node.module else []))
    return [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]


def package_imports() -> list[Import]:
    modules = package_modules()
    found = []
    for importer, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        own = set(_ancestors(importer)) | {importer}
        for node in _statements(tree):
            for name in _named(node, importer, path.name == "__init__.py", modules):
                if name.split(".")[0] != "usn_drake" or _excluded(name):
                    continue
                while name not in modules:      # no such module (a stale import): its nearest package
                    name = name.rpartition(".")[0]
                runs = tuple(m for m in [*_ancestors(name), name] if m in modules and m not in own)
                if runs:
                    found.append(Import(importer, name, runs, f"{path.relative_to(PACKAGE.parent)}:{node.lineno}"))
    return found


def subpackage(module: str) -> str:
    """``usn_drake.station.builder`` -> ``usn_drake.station``; ``usn_drake.cli`` stays itself."""
    return ".".join(module.split(".")[:2])


def graph(imports: list[Import], node=lambda name: name) -> nx.DiGraph:
    g = nx.DiGraph()
    for i in imports:
        for b in {node(m) for m in i.runs} - {node(i.source)}:
            a = node(i.source)
            g.add_edge(a, b)
            g.edges[a, b].setdefault("why", set()).add(f"{i.where}: {i.source} imports {i.target}")
    return g


def cycles_report(g: nx.DiGraph) -> str:
    """Each strongly connected group with one cycle through it spelled out, and every import
    inside the group (each is a place the group could be cut)."""
    lines = []
    for group in sorted((sorted(c) for c in nx.strongly_connected_components(g) if len(c) > 1)):
        sub = g.subgraph(group)
        cycle = [a for a, _ in nx.find_cycle(sub, source=group[0])]
        lines.append("cycle: " + " -> ".join([*cycle, cycle[0]]))
        for a, b in sorted(sub.edges):
            lines.append(f"  {a} -> {b}")
            lines.extend(f"      {why}" for why in sorted(sub.edges[a, b]["why"]))
    return "\n".join(lines)


def test_the_walk_sees_the_package():
    imports = package_imports()
    edges = {(i.source, m) for i in imports for m in i.runs}
    assert len(package_modules()) > 50
    assert ("usn_drake.app.trial", "usn_drake.station.builder") in edges          # a function-level import
    assert not any(i.source.startswith("usn_drake.lcmtypes") or i.target.startswith("usn_drake.lcmtypes")
                   for i in imports)


def test_function_imports_count_and_type_checking_ones_do_not():
    source = """
from typing import TYPE_CHECKING
from . import ports
if TYPE_CHECKING:
    from usn_drake.station.builder import Station
else:
    import usn_drake.errors
def f():
    from ..systems.drivers import GravityCompensation
"""
    modules = package_modules()
    named = [name for node in _statements(ast.parse(source))
             for name in _named(node, "usn_drake.station.scenario", False, modules)]
    assert named == ["typing", "usn_drake.station.ports", "usn_drake.errors", "usn_drake.systems.drivers"]


def test_no_module_imports_itself_through_others():
    report = cycles_report(graph(package_imports()))
    if report:
        pytest.fail("import cycles between modules:\n" + report, pytrace=False)


def test_no_subpackage_imports_itself_through_others():
    report = cycles_report(graph(package_imports(), subpackage))
    if report:
        pytest.fail("import cycles between subpackages:\n" + report, pytrace=False)
