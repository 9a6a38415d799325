"""The package's import graph has no cycle (issue 19 item 4; DESIGN §1: data moves one way), and
the layers that compute never import the report layer (issue 20).

Structural test, no numbers: every module of ``pipeline/`` is parsed with :mod:`ast` (nothing is
imported), each ``import`` and ``from ... import`` statement anywhere in the file, inside
functions included, becomes an edge to the ``pipeline`` module it names, and the graph is searched
for strongly connected components (Tarjan, 1972).  A package's ``__init__`` is its own node, so a
module importing its package's ``__init__`` and the ``__init__`` re-exporting it is a cycle too.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "pipeline"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The ``pipeline`` modules one file imports (``from pkg import name`` counts as importing
    ``pkg.name`` when that is a module, else ``pkg``)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            for alias in node.names:
                child = f"{base}.{alias.name}"
                found.add(child if child in modules else base)
    return {m for m in found if m in modules and m != name}


def import_graph() -> dict[str, set[str]]:
    files = sorted(PACKAGE.rglob("*.py"))
    modules = {_module_name(f) for f in files}
    return {_module_name(f): _imports(f, modules) for f in files}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one member (or a self-loop)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in sorted(graph[node]):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_cycle_finder_finds_a_known_cycle():
    """Analytic case: the finder itself reports a three-module cycle and ignores a chain."""
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert strongly_connected(graph) == [["a", "b", "c"]]


def test_pipeline_has_no_import_cycle():
    """Structural: no strongly connected component in pipeline/'s import graph."""
    cycles = strongly_connected(import_graph())
    assert cycles == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


#: The layers that compute (DESIGN §1: the report formats results and computes nothing new), none
#: of which may import the report layer: data moves from them to it, never back.
COMPUTING_LAYERS = ("pipeline.io", "pipeline.model", "pipeline.stages")


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_layering_finder_finds_a_known_breach():
    """Analytic case: a stage importing a report module is found; the report importing a stage
    and a module whose name only begins like a layer's (``pipeline.models``) are not breaches."""
    graph = {
        "pipeline.stages.a": {"pipeline.report.b"},
        "pipeline.report.b": {"pipeline.stages.a"},
        "pipeline.models.c": {"pipeline.report.b"},
    }
    assert report_imports(graph) == ["pipeline.stages.a -> pipeline.report.b"]


def report_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every edge from a module of :data:`COMPUTING_LAYERS` to ``pipeline.report``."""
    return [
        f"{module} -> {dep}"
        for module, deps in sorted(graph.items())
        if any(_in(module, layer) for layer in COMPUTING_LAYERS)
        for dep in sorted(deps)
        if _in(dep, "pipeline.report")
    ]


def test_stages_never_import_the_report():
    """Structural: pipeline.stages, pipeline.model and pipeline.io never import pipeline.report."""
    breaches = report_imports(import_graph())
    assert breaches == [], "the report layer imported by: " + "; ".join(breaches)
