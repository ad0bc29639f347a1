"""The type stubs `_core.pyi` name exactly what the native module exposes."""

import ast
from pathlib import Path

import pytest

import dualarm._core as core

pytestmark = pytest.mark.unit

STUB = Path(core.__file__).with_name("_core.pyi")


def _stub_api():
    tree = ast.parse(STUB.read_text())
    classes, functions = {}, set()
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            classes[node.name] = {n.name for n in node.body if isinstance(n, ast.FunctionDef)}
        elif isinstance(node, ast.FunctionDef):
            functions.add(node.name)
    return classes, functions


def test_stub_matches_runtime():
    classes, functions = _stub_api()
    runtime_classes = {n for n in dir(core) if isinstance(getattr(core, n), type)}
    runtime_funcs = {
        n
        for n in dir(core)
        if callable(getattr(core, n)) and n not in runtime_classes and not n.startswith("_")
    }
    assert set(classes) == runtime_classes
    assert functions == runtime_funcs
    for name, members in classes.items():
        cls = getattr(core, name)
        public = {m for m in dir(cls) if not m.startswith("_")}
        missing = {m for m in members if m != "__init__"} - public
        assert not missing, f"{name}: stub names {missing} the class does not have"
        undocumented = public - members
        assert not undocumented, f"{name}: runtime members {undocumented} missing in the stub"
