"""The package's layers, checked from the code: every import of ``jcps/`` (those inside
functions and under ``if`` included) goes to the same folder or to a lower layer, and
the import graph has no circle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "jcps"
# Folder -> rank. A module may import its own folder and folders of a lower rank;
# folders of one rank (methods and selection) do not import each other.
LAYERS = {
    "core": 0,
    "envs": 1,
    "methods": 2,
    "selection": 2,
    "engine": 3,
    "experiment": 4,
    "views": 5,  # any results folder's plot and summary; the paper may draw on them
    "paper": 6,
    "": 7,  # the top: jcps/__init__.py, the jcps command and the ``python -m`` entry points
}
MAX_FUNCTION_LINES = 80


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: dict) -> str | None:
    """The jcps module ``name`` refers to (a module, or the package holding the name)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph() -> dict[str, set[str]]:
    """{module: the jcps modules it imports}, from every import statement of its code."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets |= {alias.name for alias in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                targets |= {f"{base}.{alias.name}" for alias in node.names} | {base}
        resolved = {_resolve(t, modules) for t in targets if t.split(".")[0] == "jcps"}
        graph[name] = {t for t in resolved if t and t != name and t != "jcps"}
    return graph


def layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in LAYERS) else ""


def test_every_folder_has_a_layer():
    for module in _modules():
        assert layer(module) in LAYERS, f"{module}: its folder has no layer in LAYERS"


def test_imports_only_go_down():
    bad = []
    for module, targets in import_graph().items():
        for target in targets:
            mine, theirs = layer(module), layer(target)
            if mine == theirs:
                continue
            if LAYERS[theirs] >= LAYERS[mine]:
                bad.append(f"{module} -> {target}")
    assert not bad, "imports that do not go down a layer:\n" + "\n".join(sorted(bad))


def test_no_import_circle():
    graph = import_graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node):
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycle = [*path[path.index(nxt) :], nxt]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        path.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_no_function_is_longer_than_80_lines():
    long = []
    for module, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{module}.{node.name}: {n} lines")
    assert not long, "functions over 80 lines:\n" + "\n".join(long)


def test_the_checks_see_a_planted_violation(tmp_path, monkeypatch):
    """The graph is built from the code: a circle and an upward import planted in a
    copy of two modules are found (the checks above can fail)."""
    modules = _modules()
    fake = dict(modules)
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("def f():\n    from jcps.engine import runner\n")  # core -> engine: up
    b.write_text("from jcps.core import a_test_module\n")
    fake["jcps.core.a_test_module"], fake["jcps.engine.runner"] = a, b
    monkeypatch.setattr(__import__(__name__), "_modules", lambda: fake)
    graph = import_graph()
    assert "jcps.engine.runner" in graph["jcps.core.a_test_module"]
    assert "jcps.core.a_test_module" in graph["jcps.engine.runner"]
    with pytest.raises(AssertionError, match=r"a_test_module -> jcps\.engine\.runner"):
        test_imports_only_go_down()
    with pytest.raises(pytest.fail.Exception, match="import circle"):
        test_no_import_circle()
