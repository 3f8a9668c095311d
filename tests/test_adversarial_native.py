"""PUBSVE's native kernel against a cache it cannot trust, and compilers that fail
(issue 38, class 1): a cached library is loaded only where its SHA-256 digest is one
that a passed check recorded; anything else is one warning, a rebuild under a fresh
name, and the kernel's results; a ``$CXX`` that cannot be parsed, found or run is one
warning and the XLA loop, never an exception.

The kernel is built once a session (``built``) and copied into each test's cache. The
tests in this process see a process that has loaded no library (``cache``): what it
would load is recorded instead (XLA already holds the session's handlers, and a
corrupted library loaded here would crash the test run), and a rebuild returns the
session's bytes without the compiler's seconds. Two fresh processes (a real rebuild,
and one of the session's bytes) show that a corrupted cache crashes no process and
that the kernel then gives the XLA loop's λ."""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from jcps.core import pubsve
from jcps.core.pubsve import sor_native
from jcps.core.pubsve.__main__ import main

needs_compiler = pytest.mark.skipif(sor_native._compiler() is None, reason="no C++ compiler")
ROOT = Path(__file__).resolve().parent.parent
LIBRARY = sor_native.LIBRARY


def _fresh(monkeypatch, cache: Path) -> None:
    """A cache folder of the test's, and ``_load``'s and the warnings' caches emptied."""
    monkeypatch.setenv("JCPS_CACHE_DIR", str(cache))
    monkeypatch.delenv("JCPS_NATIVE", raising=False)
    for name in ("_load", "_warn_once", "_warn_rebuilt"):
        fresh = functools.cache(getattr(sor_native, name).__wrapped__)
        monkeypatch.setattr(sor_native, name, fresh)


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _record(folder: Path) -> str:
    (path,) = folder.glob(f"{sor_native.STEM}.checked-*")
    return path.read_text()


@pytest.fixture(scope="session")
def built(tmp_path_factory) -> Path:
    """The folder of one build, checked and recorded, in a cache of its own."""
    cache = tmp_path_factory.mktemp("jcps-native-cache")
    with pytest.MonkeyPatch.context() as mp:
        _fresh(mp, cache)
        assert sor_native._load() is None
    (folder,) = cache.iterdir()
    lib = (folder / LIBRARY).read_bytes()
    assert _record(folder) == f"sha256 {_digest(lib)}\n"
    return folder


@pytest.fixture
def cache(monkeypatch, tmp_path, built):
    """A copy of the session's build in a fresh cache; what ``_load`` compiles, loads and
    checks is counted (``loaded``: where the bytes came from, and their digest)."""
    folder = tmp_path / built.name
    shutil.copytree(built, folder)
    _fresh(monkeypatch, tmp_path)
    good = (built / LIBRARY).read_bytes()
    out = SimpleNamespace(folder=folder, good=good, fresh=None, compiled=0, loaded=[], checked=0)
    out.why = None  # what the check says (None: passed)

    def compile_(cxx, where):
        assert where == folder
        out.compiled += 1
        out.fresh = bytes(good)  # a new object: ``loaded`` tells it from the cache's
        return out.fresh

    def register(data, digest, where):
        assert _digest(data) == digest
        out.loaded.append(("built" if data is out.fresh else "cache", digest))
        sor_native._REGISTERED.append((None, digest))

    def check():
        out.checked += 1
        return out.why

    monkeypatch.setattr(sor_native, "_REGISTERED", [])
    monkeypatch.setattr(sor_native, "_compile", compile_)
    monkeypatch.setattr(sor_native, "_register", register)
    monkeypatch.setattr(sor_native, "_check_outside_traces", check)
    return out


@needs_compiler
def test_a_checked_cached_library_is_loaded_without_a_build_or_a_check(cache):
    assert sor_native._load() is None
    assert (cache.compiled, cache.checked) == (0, 0)
    assert cache.loaded == [("cache", _digest(cache.good))]


def _truncate(lib: Path) -> None:
    lib.write_bytes(lib.read_bytes()[: lib.stat().st_size // 2])


def _flip(lib: Path) -> None:
    data = bytearray(lib.read_bytes())
    at = len(data) // 3
    data[at : at + 64] = bytes(b ^ 0xFF for b in data[at : at + 64])
    lib.write_bytes(bytes(data))


def _folder(lib: Path) -> None:
    lib.unlink()
    lib.mkdir()


def _endless(lib: Path) -> None:
    lib.unlink()
    lib.symlink_to("/dev/zero")


def _fifo(lib: Path) -> None:
    lib.unlink()
    os.mkfifo(lib)


DIGEST = "is not one that a passed check recorded: the file is truncated, corrupted or replaced"
CORRUPTIONS = [
    (_truncate, DIGEST),
    (_flip, DIGEST),
    (lambda lib: lib.write_bytes(b""), DIGEST),
    (_folder, "cannot be read: it is not a regular file"),
    (_endless, "cannot be read: it is not a regular file"),
    (_fifo, "cannot be read: it is not a regular file"),
]


@needs_compiler
@pytest.mark.parametrize(("corrupt", "why"), CORRUPTIONS)
def test_a_corrupted_library_is_never_loaded_but_built_again(cache, corrupt, why):
    """One warning that names the file and says why; the bytes loaded are the
    rebuild's, and they and their digest are what the cache then holds."""
    lib = cache.folder / LIBRARY
    corrupt(lib)
    with pytest.warns(RuntimeWarning, match="not loaded from the cache") as seen:
        assert sor_native._load() is None
    (warning,) = seen
    assert str(lib) in str(warning.message) and why in str(warning.message)
    assert "built again from source, checked, and cached" in str(warning.message)
    assert (cache.compiled, cache.checked) == (1, 1)
    assert cache.loaded == [("built", _digest(cache.good))]
    if lib.is_file():  # a folder in its place cannot be replaced: refused again next time
        assert lib.read_bytes() == cache.good
    assert _record(cache.folder) == f"sha256 {_digest(cache.good)}\n"
    assert not list(cache.folder.glob(".*"))  # no private copies or partial files left


RECORDS = [
    ("sha256 " + "0" * 64 + "\n", DIGEST),  # another library's digest
    ("sha256 " + "0" * 63 + "\n", "hold no SHA-256 digest"),
    ("", "hold no SHA-256 digest"),  # an empty record: what layout 1 wrote
    (b"\xff\xfe", "hold no SHA-256 digest"),
    (None, "there is no record of a passed check"),
]


@needs_compiler
@pytest.mark.parametrize(("record", "why"), RECORDS)
def test_a_wrong_garbled_or_missing_record_means_a_rebuild_and_its_check(cache, record, why):
    """The library itself is the session's (good) one, but nothing vouches for it: it
    is not loaded; the rebuild is, once checked, and is recorded with its digest."""
    (path,) = cache.folder.glob(f"{sor_native.STEM}.checked-*")
    if record is None:
        path.unlink()
    else:
        path.write_bytes(record if isinstance(record, bytes) else record.encode())
    with pytest.warns(RuntimeWarning, match=why):
        assert sor_native._load() is None
    assert (cache.compiled, cache.checked) == (1, 1)
    assert cache.loaded == [("built", _digest(cache.good))]
    assert _record(cache.folder) == f"sha256 {_digest(cache.good)}\n"


@needs_compiler
def test_a_record_under_other_xla_flags_vouches_for_the_library_but_a_check_is_due(
    cache, monkeypatch
):
    """The cached library is loaded quietly, checked under these flags, and that
    recorded too (other flags need no rebuild, nor a warning)."""
    (theirs,) = cache.folder.glob(f"{sor_native.STEM}.checked-*")
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_thunk_runtime=true")
    ours = sor_native._record_path(cache.folder)
    assert ours != theirs
    assert sor_native._load() is None
    assert (cache.compiled, cache.checked) == (0, 1)
    assert cache.loaded == [("cache", _digest(cache.good))]
    assert ours.read_text() == theirs.read_text() == f"sha256 {_digest(cache.good)}\n"


@needs_compiler
def test_a_library_that_fails_its_check_is_neither_recorded_nor_cached(cache):
    lib = cache.folder / LIBRARY
    _truncate(lib)
    cache.why = "its λ differ from the XLA loop's (float32)"
    with pytest.warns(RuntimeWarning) as seen:
        assert not sor_native.enabled()
    messages = [str(w.message) for w in seen]
    assert len(messages) == 2 and "not loaded from the cache" in messages[0]
    assert "kernel is off (its λ differ from the XLA loop's (float32))" in messages[1]
    assert len(lib.read_bytes()) == len(cache.good) // 2  # the cache as it was
    assert _record(cache.folder) == f"sha256 {_digest(cache.good)}\n"
    assert not list(cache.folder.glob(".*"))


@needs_compiler
def test_a_first_build_is_quiet_and_caches_the_library_after_its_record(cache):
    shutil.rmtree(cache.folder)
    assert sor_native._load() is None  # warnings are errors here
    assert (cache.compiled, cache.checked) == (1, 1)
    names = sorted(p.name for p in cache.folder.iterdir())
    assert len(names) == 2 and names[1] == LIBRARY
    assert _record(cache.folder) == f"sha256 {_digest(cache.good)}\n"


def _not_a_program(tmp_path: Path) -> str:
    path = tmp_path / "cc"
    path.write_text("neither a script nor a binary\n")
    path.chmod(0o755)
    return str(path)


COMPILERS = [
    (lambda tmp: 'g++ "', r"\$CXX='g\+\+ \"' is not a command line \(No closing quotation\)"),
    (lambda tmp: "/nonexistent/cc", r"no C\+\+ compiler: '/nonexistent/cc' is not an executable"),
    (lambda tmp: "", r"no C\+\+ compiler: '' is not an executable"),
    (lambda tmp: "false", "false -O3 .* failed"),
    (_not_a_program, "cc --version could not be run .*Exec format error"),
]


@pytest.mark.parametrize(("cxx", "why"), COMPILERS)
def test_a_compiler_that_cannot_be_parsed_found_or_run_keeps_the_xla_loop(
    monkeypatch, tmp_path, capsys, cxx, why
):
    """One warning that says why, the XLA loop, no exception; ``python -m
    jcps.core.pubsve`` says so (exit status 1) and conftest's ``_compiler`` is None
    where there is none."""
    cache = tmp_path / "cache"
    _fresh(monkeypatch, cache)
    command = cxx(tmp_path)
    monkeypatch.setenv("CXX", command)
    with pytest.warns(RuntimeWarning, match=f"(?s)kernel is off .*{why}.*XLA loop runs instead"):
        assert pubsve._resolve("xla") == "xla"
    assert main() == 1
    assert capsys.readouterr().out.startswith("native SOR kernel: off (it could not be built")
    if command in ('g++ "', "/nonexistent/cc", ""):
        assert sor_native._compiler() is None and not cache.exists()
    assert not list(cache.rglob(".*"))  # no private folders left


PROCESS = """
import sys, warnings
from pathlib import Path
import jax, jax.numpy as jnp, numpy as np
from jcps.core import pubsve
from jcps.core.pubsve import sor_native
if sys.argv[1]:  # the rebuild's bytes: the session's build (the compiler's seconds saved)
    sor_native._compile = lambda cxx, folder: Path(sys.argv[1]).read_bytes()
with warnings.catch_warnings(record=True) as seen:
    warnings.simplefilter("always")
    on = sor_native.enabled()
for w in seen:
    print("warning:", w.message)
n = 64
s = jnp.linspace(0.0, 1.0, n, dtype=jnp.float32)[:, None]
args = (jnp.sin(5 * s[:, 0]), jnp.ones(n, bool), 100.0, 4.0, 1.3, 1e-6, 5)
a, b = (pubsve._fit(s, *args, impl=impl)[0].lam for impl in ("xla", "native"))
text = jax.jit(lambda s: pubsve._fit(s, *args, impl="native")[0].lam).lower(s).as_text()
maps = Path("/proc/self/maps")
cached = str(sor_native.cache_dir())
mapped = maps.exists() and any(
    line.endswith(sor_native.LIBRARY) and cached in line and "/.jcps-" not in line
    for line in maps.read_text().splitlines()
)
print("on:", on, "ffi:", "jcps_sor_full_sweep" in text, "same:", bool(np.array_equal(a, b)),
      "mapped:", mapped)
"""


@pytest.mark.slow  # a fresh Python and JAX process each, and a C++ build for the truncation
@needs_compiler
@pytest.mark.parametrize(("corrupt", "rebuild"), [(_truncate, "compiled"), (_flip, "copied")])
def test_a_corrupted_cache_crashes_no_process_and_the_rebuild_gives_the_xla_loops_lambda(
    tmp_path, built, corrupt, rebuild
):
    """A fresh process (where a SIGBUS or SIGSEGV would show as its exit status): one
    warning, the kernel on and running, its λ the XLA loop's bit for bit; what it
    loaded is a private copy (the cache's file is not mapped); the cache is repaired."""
    cache = tmp_path / "cache"
    shutil.copytree(built, cache / built.name)
    lib = cache / built.name / LIBRARY
    corrupt(lib)
    env = {**os.environ, "JCPS_CACHE_DIR": str(cache), "JAX_PLATFORMS": "cpu"}
    env.pop("JCPS_NATIVE", None)
    source = str(built / LIBRARY) if rebuild == "copied" else ""
    done = subprocess.run(
        [sys.executable, "-c", PROCESS, source],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.splitlines()
    assert lines[-1] == "on: True ffi: True same: True mapped: False", done.stdout
    (warning,) = [ln for ln in lines if ln.startswith("warning:")]
    assert f"{lib}: its SHA-256 digest" in warning and DIGEST in warning
    data = lib.read_bytes()
    assert _record(lib.parent) == f"sha256 {_digest(data)}\n"
    assert rebuild == "compiled" or data == (built / LIBRARY).read_bytes()
