"""Which solver code a result ran with: a digest of each component's source that
ignores comments, docstrings and formatting, recorded per configuration in a sweep's
manifest (``configuration_code``) and compared with the code here by the report
(``changes``), so that a solver changed without a version bump is named.

A component is a module under ``jcps/core``, ``jcps/methods`` or ``jcps/selection``
(a package such as ``jcps.core.pubsve`` is one component: its Python modules and its
C++ kernel), or one of the engine's two loops (``jcps.engine.runner``, ``upper``).
A configuration's components are its method's and its selection's modules, the
solver modules of the parameter groups its run uses, and everything those import
from the three numerical folders (not ``core.params``, ``core.files``,
``core.machine``: declarations and plumbing, no arithmetic).

The digest: SHA-256 of ``ast.unparse`` of the module's syntax tree with every
docstring removed (C++: comments removed, whitespace collapsed), the first 16 hex
digits. ``ast.unparse`` is stable for one Python grammar; a digest recorded under
another Python minor version is compared but said so.

Plain Python: importing this module does not import JAX (the report reads it).
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import platform
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent  # jcps/
NUMERICAL = ("jcps.core.", "jcps.methods.", "jcps.selection.")  # followed through imports
NOT_NUMERICAL = frozenset({"jcps.core.params", "jcps.core.files", "jcps.core.machine"})
SCHEME = "sha256(ast.unparse without docstrings)[:16]"

_CACHE: dict[tuple, tuple[str, int | None, frozenset[str]]] = {}


def scheme() -> dict:
    """How the digests were made: the method and the Python grammar that parsed."""
    return {"digest": SCHEME, "python": ".".join(platform.python_version_tuple()[:2])}


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        kinds = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)
        if isinstance(node, kinds) and node.body:
            first = node.body[0]
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                node.body = node.body[1:] or [ast.Pass()]
    return tree


def python_text(source: str, name: str = "<source>") -> str:
    """The code of a Python source without comments, docstrings or formatting."""
    return ast.unparse(_strip_docstrings(ast.parse(source, name)))


def cpp_text(source: str) -> str:
    """A C/C++ source without comments, its whitespace collapsed (string literals with
    comment markers are not expected in jcps's kernels)."""
    source = re.sub(r"/\*.*?\*/", " ", source, flags=re.S)
    source = re.sub(r"//[^\n]*", " ", source)
    return " ".join(source.split())


def _files(path: Path) -> list[Path]:
    """A module's file, or a package's Python and C/C++ files (sorted)."""
    if path.is_dir():
        return sorted(p for p in path.rglob("*") if p.suffix in (".py", ".cc", ".c", ".h"))
    return [path]


def _facts(path: Path) -> tuple[str, int | None, frozenset[str]]:
    """(digest, its VERSION constant or None, the jcps modules it imports) of a module
    file or package folder, cached by the files' sizes and modification times."""
    files = _files(path)
    key = tuple((str(f), f.stat().st_mtime_ns, f.stat().st_size) for f in files)
    if key in _CACHE:
        return _CACHE[key]
    h, version, imports = hashlib.sha256(), None, set()
    for f in files:
        text = f.read_text()
        if f.suffix == ".py":
            tree = ast.parse(text, str(f))
            imports |= _imports(tree)
            if f.name == "__init__.py" or not path.is_dir():
                version = _version(tree) if version is None else version
            code = python_text(text, str(f))
        else:
            code = cpp_text(text)
        name = str(f.relative_to(path)) if path.is_dir() else ""  # a package's files by name
        h.update(f"{name}\0{code}\0".encode())
    _CACHE[key] = (h.hexdigest()[:16], version, frozenset(imports))
    return _CACHE[key]


def _version(tree: ast.Module) -> int | None:
    """The module-level ``VERSION = <int>`` (a solver's version label), or None."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "VERSION" for t in node.targets
        ):
            if isinstance(node.value, ast.Constant) and isinstance(node.value.value, int):
                return node.value.value
    return None


def _imports(tree: ast.AST) -> set[str]:
    """Every absolute ``jcps`` name that ``tree`` imports (module or name in one)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return {n for n in out if n.startswith("jcps.")}


def source_path(module: str) -> Path | None:
    """The file (or package folder) of a component, without importing it; None where it
    is not found here."""
    if module.startswith("jcps."):
        base = PACKAGE.joinpath(*module.split(".")[1:])
        for path in (base.with_suffix(".py"), base):
            if path.is_file() or (path / "__init__.py").is_file():
                return path
        return None
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or spec.origin is None:
        return None
    origin = Path(spec.origin)
    return origin.parent if origin.name == "__init__.py" else origin


def component(name: str) -> str | None:
    """The component a jcps name belongs to: ``jcps.core.pubsve.sor_xla`` ->
    ``jcps.core.pubsve``, ``jcps.core.kernels.rbf`` -> ``jcps.core.kernels``; None
    outside the numerical folders."""
    if not name.startswith(NUMERICAL):
        return None
    parts = name.split(".")
    module = ".".join(parts[:3])
    if module in NOT_NUMERICAL or source_path(module) is None:
        return None
    return module


def closure(roots: list[str]) -> list[str]:
    """``roots`` and every numerical component they import, transitively (an engine
    module's own imports are not followed: the roots name what a run uses)."""
    seen, todo = set(), list(roots)
    while todo:
        name = todo.pop()
        if name in seen or source_path(name) is None:
            continue
        seen.add(name)
        if name.startswith("jcps.engine."):
            continue
        todo += [c for n in _facts(source_path(name))[2] if (c := component(n))]
    return sorted(seen)


def digests(modules: list[str]) -> dict[str, dict]:
    """{component: {"sha256": digest, "version": VERSION or None}}."""
    out = {}
    for name in modules:
        path = source_path(name)
        if path is not None:
            digest, version, _ = _facts(path)
            out[name] = {"sha256": digest, "version": version}
    return out


def configuration_code(static) -> dict:
    """The solver code of one configuration (``static``: a ``jcps.core.params.Static``),
    as its manifest entry records it: ``{"scheme": ..., "digests": {...}}``."""
    from jcps import methods, selection
    from jcps.engine import schema

    try:  # a record, never a reason for a finished sweep to fail
        declared = schema._declared()
        roots = [methods.REGISTRY[static.method][0]]
        roots += [selection.REGISTRY[static.context_selection][0]]
        roots += [declared[g][1].__name__ for g in sorted(static.uses) if g in declared]
        roots += ["jcps.engine.runner"] + ["jcps.engine.upper"] * static.needs_upper
        return {"scheme": scheme(), "digests": digests(closure(roots))}
    except (OSError, SyntaxError, KeyError, ValueError, ImportError) as err:
        return {"scheme": scheme(), "error": f"{type(err).__name__}: {err}"}


def current(name: str) -> dict | None:
    """A recorded component's digest and version from the code here (None: not found)."""
    return digests([name]).get(name)


def changes(record: dict | None) -> list[str] | None:
    """What differs between a recorded ``configuration_code`` and the code here, in
    words ("core.pubsve (same version label 2)", "core.svr (version 1, now 2)",
    "core.bandit (unversioned)"); [] where nothing does; None where nothing was
    recorded."""
    if not record or "digests" not in record:
        return None
    out = []
    for module, then in sorted(record["digests"].items()):
        now, name = current(module), module.removeprefix("jcps.")
        if now is None:
            out.append(f"{name} (not found here)")
        elif now["sha256"] != then["sha256"]:
            if then.get("version") is None and now["version"] is None:
                out.append(f"{name} (unversioned)")
            elif then.get("version") == now["version"]:
                out.append(f"{name} (same version label {now['version']})")
            else:
                out.append(f"{name} (version {then.get('version')}, now {now['version']})")
    py = record.get("scheme", {}).get("python")
    if out and py and py != scheme()["python"]:
        out.append(f"digests recorded under Python {py}, compared under {scheme()['python']}")
    return out
