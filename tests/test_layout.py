"""The package's layout: no import cycle among its modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from .conftest import ROOT

pytestmark = pytest.mark.unit

PACKAGE = ROOT / "validate"


def _modules() -> dict[str, Path | None]:
    mods: dict[str, Path | None] = {}
    for f in PACKAGE.rglob("*.py"):
        parts = f.relative_to(PACKAGE).with_suffix("").parts
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    mods["dualarm._core"] = None  # the native module: imports nothing of the package
    return mods


def _imports(tree: ast.AST):
    """Every import statement, at any depth (functions too), but those under ``if
    TYPE_CHECKING:`` (annotations only: never run)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            for other in node.orelse:  # an ``else:`` branch does run
                yield from _imports(ast.Module(body=[other], type_ignores=[]))
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        yield from _imports(node)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (``from P import X``: ``P.X`` where ``X`` is a
    module, else ``P``)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        if f is None:
            continue
        pkg = m if f.name == "__init__.py" else m.rpartition(".")[0]
        for node in _imports(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in mods]
                targets = subs if len(subs) == len(node.names) else [base, *subs]
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t != m:
                    graph[m].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_package_has_no_import_cycle():
    found = cycles(import_graph())
    detail = [{m: sorted(import_graph()[m] & set(c)) for m in c} for c in found]
    assert found == [], detail


def test_the_cycle_finder_finds_a_planted_cycle():
    graph = import_graph()
    graph["dualarm.errors"].add("dualarm.gate.checks")  # checks imports errors: a cycle
    assert any({"dualarm.errors", "dualarm.gate.checks"} <= set(c) for c in cycles(graph))


def rust_graph(src: Path) -> dict[str, set[str]]:
    """Module -> the modules of its own crate it names (``crate::a::b``), for the crate whose
    sources are under ``src`` (comments left out). A brace import ``crate::{...}`` is refused:
    this reader would miss it."""
    import re

    mods: dict[str, Path] = {}
    for f in src.rglob("*.rs"):
        parts = list(f.relative_to(src).with_suffix("").parts)
        if parts[-1] in ("mod", "lib"):
            parts = parts[:-1]
        mods["::".join(parts) or "lib"] = f
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        text = re.sub(r"//[^\n]*", "", f.read_text())
        assert "crate::{" not in text, f"{f}: a brace import of crate::{{...}}: name each path"
        for hit in re.findall(r"crate::([a-z_][a-z0-9_]*(?:::[a-z_][a-z0-9_]*)*)", text):
            parts = hit.split("::")
            while parts and "::".join(parts) not in mods:
                parts.pop()
            t = "::".join(parts)
            if t and t != m and not m.startswith(f"{t}::"):
                graph[m].add(t)
    return graph


@pytest.mark.parametrize("crate", ["bindings/src", "rust_core/src"])
def test_the_rust_crates_have_no_module_cycle(crate):
    """bindings/src/native.rs and spatial_control.rs named each other; the MuJoCo side is now
    split by job (mujoco_abi, mujoco_planar, mujoco_spatial, mujoco_bench, stops)."""
    graph = rust_graph(ROOT / crate)
    assert len(graph) > 5
    assert cycles(graph) == [], {m: sorted(graph[m]) for c in cycles(graph) for m in c}
