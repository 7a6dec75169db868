"""Code-style limits of the project, checked on every `make test`.

`make lint` runs ruff with a complexity limit (McCabe 12, pyproject.toml). This test adds
the length limit ruff does not have: no function body longer than 80 lines (docstring
excluded), and no module of ``sumo_bridge`` longer than 600 lines (issue 20). Each limit
names a short list of older code that still exceeds it; the lists must only shrink, so an
entry that no longer needs its exemption fails too.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("stplan", "sumo_bridge", "analysis", "benchmarks")
MAX_LINES = 80
MAX_MODULE_LINES = {"sumo_bridge": 600}

# file::function -> why it is still exempt (from length, from complexity, or both)
LEGACY = {
    "stplan/decision.py::evaluate_scalar": "scalar Mamdani engine unrolled for the 20 Hz loop (bench_decision.py)",
    "stplan/pso.py::pso_minimize": "vectorised PSO with its bookkeeping in one loop",
    "analysis/batch.py::_run_local": "supervised process pool",
    "analysis/sweep.py::sweep_from_dict": "sweep file validation",
    "analysis/figures.py::density_figure": "figure layout",
    "sumo_bridge/scenario.py::_check_value": "one branch per value type",
    "sumo_bridge/scenario.py::_check_consistency": "cross-field checks",
}


def _functions():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            src = path.read_text()
            lines = src.splitlines()
            for node in ast.walk(ast.parse(src)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    body = node.body
                    doc = (body[0].end_lineno - body[0].lineno + 1
                           if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant)
                           and isinstance(body[0].value.value, str) else 0)
                    n_lines = node.end_lineno - node.lineno + 1 - doc
                    head = " ".join(lines[node.lineno - 1:body[0].lineno - 1]) if body else lines[node.lineno - 1]
                    yield f"{rel}::{node.name}", n_lines, bool(re.search(r"noqa: *C901", head))


def test_functions_are_short_and_exemptions_are_listed():
    too_long, unlisted_noqa, needed = [], [], set()
    for key, n_lines, noqa in _functions():
        if n_lines > MAX_LINES:
            needed.add(key)
            if key not in LEGACY:
                too_long.append(f"{key} ({n_lines} lines)")
        if noqa:
            needed.add(key)
            if key not in LEGACY:
                unlisted_noqa.append(key)
    assert not too_long, f"functions over {MAX_LINES} lines: {too_long}"
    assert not unlisted_noqa, f"'noqa: C901' on functions not in LEGACY: {unlisted_noqa}"
    stale = sorted(set(LEGACY) - needed)
    assert not stale, f"LEGACY entries that no longer need an exemption (remove them): {stale}"


# module -> why it is still longer than its package's MAX_MODULE_LINES
LEGACY_MODULES: dict[str, str] = {}
RUNNER = "sumo_bridge/loop.py"  # the runner stays thin: it connects typed parts
RUNNER_MAX_LINES = 400
MAX_ATTRIBUTES = 20  # attributes of one stateful class (assigned to self, or declared in a dataclass body)
# class -> why it may keep more (frozen dataclasses are value records and are not counted)
LEGACY_CLASSES = {"stplan/decision.py::_Layer": "the Mamdani engine's precomputed tables, read-only after construction"}


def test_modules_are_short_and_exemptions_are_listed():
    too_long, needed = [], set()
    for pkg, limit in MAX_MODULE_LINES.items():
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            n_lines = len(path.read_text().splitlines())
            if n_lines > limit:
                needed.add(rel)
                if rel not in LEGACY_MODULES:
                    too_long.append(f"{rel} ({n_lines} lines, at most {limit})")
    assert not too_long, f"modules over their package's limit: {too_long}"
    stale = sorted(set(LEGACY_MODULES) - needed)
    assert not stale, f"LEGACY_MODULES entries that no longer need an exemption (remove them): {stale}"


def test_the_runner_is_thin():
    n_lines = len((ROOT / RUNNER).read_text().splitlines())
    assert n_lines <= RUNNER_MAX_LINES, f"{RUNNER}: {n_lines} lines, at most {RUNNER_MAX_LINES}"


def _attributes(cls: ast.ClassDef) -> set[str]:
    """Names a class keeps on its instances: ``self.x = ...`` anywhere in its methods, and
    annotated names of its body (dataclass fields)."""
    names = {n.target.id for n in cls.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    return names | _assigned(cls)


def _frozen(cls: ast.ClassDef) -> bool:
    return any(isinstance(d, ast.Call) and any(k.arg == "frozen" and getattr(k.value, "value", False) for k in d.keywords)
               for d in cls.decorator_list)


def test_stateful_classes_keep_few_attributes():
    big, needed = [], set()
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ClassDef) and not _frozen(node) and len(_attributes(node)) > MAX_ATTRIBUTES:
                    key = f"{path.relative_to(ROOT).as_posix()}::{node.name}"
                    needed.add(key)
                    if key not in LEGACY_CLASSES:
                        big.append(f"{key} ({len(_attributes(node))})")
    assert not big, f"classes with more than {MAX_ATTRIBUTES} attributes: {big}"
    assert not sorted(set(LEGACY_CLASSES) - needed), "LEGACY_CLASSES entries that no longer need an exemption"


def _assigned(func: ast.AST) -> set[str]:
    out = set()
    for node in ast.walk(func):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(
            node, (ast.AnnAssign, ast.AugAssign)) else []
        for t in targets:
            for el in (t.elts if isinstance(t, ast.Tuple) else [t]):
                if isinstance(el, ast.Attribute) and isinstance(el.value, ast.Name) and el.value.id == "self":
                    out.add(el.attr)
    return out


def test_bridge_objects_get_every_attribute_at_construction():
    """In the bridge no attribute appears after construction: a reader never probes for one that may not exist yet."""
    late = []
    for path in sorted((ROOT / "sumo_bridge").rglob("*.py")):
        for cls in (n for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.ClassDef)):
            methods = [n for n in cls.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
            made = {n.target.id for n in cls.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
            for m in methods:
                if m.name in ("__init__", "__post_init__"):
                    made |= _assigned(m)
            for m in methods:
                if m.name not in ("__init__", "__post_init__"):
                    late += [f"{path.relative_to(ROOT).as_posix()}::{cls.name}.{a} (in {m.name})"
                             for a in sorted(_assigned(m) - made)]
    assert not late, f"attributes first assigned outside construction: {late}"
