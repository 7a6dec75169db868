"""The import graph of stplan, sumo_bridge and analysis has no cycle and points one way.

The graph is read from the source with ``ast``, not from a running interpreter, so it holds
every import a module can make: the ones at module level, the ones inside functions (lazy
imports, made on first use) and the ones under ``if TYPE_CHECKING:``. Lazy imports are fine
(they keep the CLI start-up fast and torch or SUMO unloaded until needed), but a cycle among
them is one all the same: which module finishes loading first depends on who is imported
first, and a moved import turns it into an ImportError.

Edges:

* ``import a.b.c`` -> ``a.b.c`` (the nearest module of ours that exists);
* ``from a.b import name`` -> ``a.b.name`` when that is a module, else ``a.b`` (its
  ``__init__``); relative imports resolved against the importing module's package.

A package's ``__init__`` that re-exports its submodules has an edge to each of them, so a
submodule that imports ``from pkg import name`` (a name, not a submodule) closes a cycle
through ``pkg/__init__.py``: inside a package, import from the defining submodule.

Layering (issue 20): ``analysis -> sumo_bridge -> stplan``. ``stplan`` never imports
``sumo_bridge`` or ``analysis``, except the command-line front-end ``stplan.cli``, whose
command table imports the commands of the layers above inside its loaders (the one console
script dispatches to every layer); ``sumo_bridge`` never imports ``analysis``.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("stplan", "sumo_bridge", "analysis")
# module -> the packages above its layer that it may import (the CLI front-end only)
UPWARD_ALLOWED = {"stplan.cli": {"sumo_bridge", "analysis"}}
ABOVE = {"stplan": {"sumo_bridge", "analysis"}, "sumo_bridge": {"analysis"}, "analysis": set()}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _targets(module: str, path: Path, modules: dict[str, Path]) -> dict[str, int]:
    """The modules of ours that ``module`` imports -> the line of the first such import."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    names: list[tuple[str, int]] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            names += [(f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base, node.lineno) for a in node.names]
    out: dict[str, int] = {}
    for name, line in names:
        while name and name not in modules:  # ``import stplan.vehicle.params`` -> that module; third-party -> ""
            name = name.rpartition(".")[0]
        if name and name != module:
            out.setdefault(name, line)
    return out


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported module of ours -> line}, for every module of the three packages."""
    modules = _modules()
    return {m: _targets(m, p, modules) for m, p in modules.items()}


def _strong_components(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(graph[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(graph[w])))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def _cycle_in(graph: dict[str, dict[str, int]], comp: list[str]) -> str:
    """One cycle through the first module of a component, as ``a (line) -> b (line) -> a``."""
    members, start = set(comp), comp[0]
    paths = {start: [start]}
    queue = [start]
    while queue:  # breadth first: the shortest way back to start
        v = queue.pop(0)
        for w in graph[v]:
            if w == start:
                chain = paths[v] + [start]
                return " -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(chain, chain[1:])) + f" -> {start}"
            if w in members and w not in paths:
                paths[w] = paths[v] + [w]
                queue.append(w)
    return " <-> ".join(comp)


def find_cycles(graph: dict[str, dict[str, int]]) -> list[str]:
    """Every import cycle, one module chain per strongly connected component."""
    return [_cycle_in(graph, comp) for comp in _strong_components(graph)]


def test_the_graph_sees_module_level_lazy_and_relative_imports():
    graph = import_graph()
    assert "stplan.boundaries" in graph["stplan.planner"]  # module level
    assert "stplan.vehicle.boundary" in graph["stplan.boundaries"]  # inside a function
    assert "sumo_bridge.scenario_tables" in graph["sumo_bridge.scenario"]  # relative
    assert "analysis.tasks" in graph["analysis.batch"]  # ``from analysis import tasks``: the submodule
    assert "sumo_bridge" in graph["analysis.tasks"]  # ``import sumo_bridge``: its __init__


def test_the_cycle_finder_reports_a_cycle_as_a_chain():
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}}
    assert find_cycles(graph) == ["a (line 1) -> b (line 2) -> c (line 3) -> a"]
    assert find_cycles({"a": {"b": 1}, "b": {}}) == []


def test_no_import_cycle():
    cycles = find_cycles(import_graph())
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_point_down_the_layers(package):
    bad = []
    for module, targets in import_graph().items():
        if module.split(".")[0] != package:
            continue
        allowed = UPWARD_ALLOWED.get(module, set())
        bad += [f"{module} -> {t} (line {line})" for t, line in targets.items()
                if t.split(".")[0] in ABOVE[package] - allowed]
    assert not bad, f"{package} imports a layer above it: {bad}"
