"""PUBSVE's SOR coordinate loops as a native CPU kernel, for the same λ faster.

On the CPU, PUBSVE's XLA loop (``jcps.core.pubsve.sor_xla``) spends a few XLA
operations on every coordinate step (thousands a fit, each a few microseconds of
dispatch), and each full
sweep streams the whole batch's Q through memory once per step's row. ``sor.cc``
runs the same loops in C++ as two XLA FFI handlers, the problems of a batch shared
out over XLA's intra-op threads, in the same float operations: a full sweep, and the
active-set sweeps with their gather and scatter. Everything else (Q, Qλ = Q @ λ, the
rounds' stopping rule) stays in XLA. So for batched problems (each with its own Q, as
the runner fits them) λ, the sweep counts and every array that depends on them are
bit for bit those of the XLA loop (``tests/test_pubsve.py``), and configuration hashes
and stored results do not change. (The XLA loop is not the same bit for bit across
vmap layouts itself: with one Q shared by a batch of rewards it differs from the same
Q broadcast, by rounding; the kernel matches the broadcast case.) Dtypes other than
float32 and float64 keep the XLA loop.

The kernel is compiled on first use with the system's C++ compiler (``$CXX``, else
``c++``, split as a shell would: "ccache g++"; C++17) into ``$JCPS_CACHE_DIR`` (else
``$XDG_CACHE_HOME/jcps``, else ``~/.cache/jcps``), under a key of its source, the
flags, jaxlib's version and the processor, and is then checked once against the XLA
loop (``sor_xla.sor``, which takes this kernel's sweeps as ``SWEEPS`` and imports
nothing of it) on a small batch of problems for identical results, in float32 and
float64 (once per jax version and ``XLA_FLAGS``). A passed check is recorded next to
the library with the library's SHA-256 digest, and a cached library is loaded only
where its digest is one so recorded: a truncated, corrupted or replaced library (or
an unreadable one, or one without a record) is never loaded; one warning says why, and
the kernel is built again from source, checked, and cached. What is loaded is always a
private copy of the bytes whose digest was compared (a fresh file name, in a folder
only this user can write to, removed once loaded), so that no later change to the
cache reaches a running process. ``JCPS_NATIVE=0`` turns the kernel off. Where it
cannot be built (no compiler, a ``$CXX`` that is not a command line, a failed
compilation) or the check fails, one warning says why and PUBSVE keeps the XLA loop:
the same results, slower. ``python -m jcps.core.pubsve`` builds and checks it, and
says whether it is on.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import platform
import re
import shlex
import shutil
import stat
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jcps.core.files import atomic_write_bytes
from jcps.core.kernels import full_precision, rbf
from jcps.core.pubsve.sor_xla import Sweeps
from jcps.core.pubsve.sor_xla import sor as xla_sor

SOURCE = Path(__file__).with_name("sor.cc")
# -ffp-contract=off: the source's own fused multiply-adds, and no others (see sor.cc).
FLAGS = ("-O3", "-std=c++17", "-fPIC", "-shared", "-march=native", "-ffp-contract=off", "-w")
TARGETS = ("jcps_sor_full_sweep", "jcps_sor_active_sweeps")
SUFFIX = {np.dtype(np.float32): "f32", np.dtype(np.float64): "f64"}
STEM = "libjcps_sor"
LIBRARY = f"{STEM}.so"
# In the key: layout 2 records the library's digest with each passed check (the empty
# records of layout 1 vouch for nothing, so its folders are left alone).
LAYOUT = "2"
RECORD = re.compile(r"sha256 ([0-9a-f]{64})\n")
MAX_BYTES = 64 << 20  # far above any build (about 200 kB): a larger file is not read whole


def cache_dir() -> Path:
    if os.environ.get("JCPS_CACHE_DIR"):
        return Path(os.environ["JCPS_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "jcps"


def _processor() -> str:
    """The processor's model and instruction-set flags (``-march=native`` depends on them)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    keep = [ln for ln in lines if ln.split(":")[0].strip() in ("model name", "flags", "Features")]
    return "\n".join(sorted(set(keep)))


def _compiler() -> list[str] | None:
    """``$CXX`` (which may carry arguments, e.g. "ccache g++"), else ``c++``; None where
    it is not a command line or not found."""
    try:
        return _find_compiler()
    except RuntimeError:
        return None


def _find_compiler() -> list[str]:
    """``_compiler``'s command, or a RuntimeError that says why there is none."""
    raw = os.environ.get("CXX", "c++")
    try:
        cmd = shlex.split(raw)
    except ValueError as err:  # unbalanced quotes: "No closing quotation"
        raise RuntimeError(f"$CXX={raw!r} is not a command line ({err})") from None
    found = shutil.which(cmd[0]) if cmd else None
    if found is None:
        raise RuntimeError(f"no C++ compiler: {raw!r} is not an executable file or on PATH")
    return [found, *cmd[1:]]


def _run(cmd: list[str], timeout: float) -> subprocess.CompletedProcess:
    """``cmd``'s run (output as text, undecodable bytes replaced); a RuntimeError where
    it cannot be started or takes more than ``timeout`` seconds."""
    try:
        return subprocess.run(
            cmd,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            errors="replace",
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"{shlex.join(cmd)} took more than {timeout} s") from None
    except OSError as err:  # e.g. not an executable format
        raise RuntimeError(f"{shlex.join(cmd)} could not be run ({err})") from None


def _key(cxx: list[str]) -> str:
    import jaxlib

    version = _run([*cxx, "--version"], 60).stdout
    parts = (SOURCE.read_bytes().decode(), " ".join(FLAGS), jaxlib.__version__, version)
    parts += (platform.machine(), _processor(), LAYOUT)
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def _read_regular(path: Path, limit: int) -> bytes:
    """A regular file's bytes; an OSError where it cannot be read, is something else (a
    folder, a FIFO or a device: never waited on, nor read without end) or is longer than
    ``limit`` bytes."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError("it is not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    finally:
        os.close(fd)
    if len(data) > limit:
        raise OSError(f"it is longer than {limit} bytes")
    return data


def _record_path(folder: Path) -> Path:
    """Where a passed check with this jax version and these ``XLA_FLAGS`` is recorded
    (they can change what XLA's loop does: whether it fuses the multiply-add)."""
    flags = hashlib.sha256(os.environ.get("XLA_FLAGS", "").encode()).hexdigest()[:8]
    return folder / f"{STEM}.checked-{jax.__version__}-{flags}"


def _recorded(path: Path) -> str | None:
    """The library digest that the record ``path`` holds; None where it holds none (it
    is missing, unreadable or garbled)."""
    try:
        match = RECORD.fullmatch(_read_regular(path, 4096).decode("ascii"))
    except (OSError, UnicodeDecodeError):
        return None
    return match[1] if match else None


def _cached(folder: Path) -> tuple[bytes | None, str | None]:
    """The cached library's bytes where their SHA-256 digest is one that a passed check
    recorded (under any flags: a check under these is then still due); else None and
    why it is not loaded (no reason where there is no library: a first build)."""
    try:
        data = _read_regular(folder / LIBRARY, MAX_BYTES)
    except FileNotFoundError:
        return None, None
    except OSError as err:
        return None, f"it cannot be read: {err}"
    records = {p.name: _recorded(p) for p in sorted(folder.glob(f"{STEM}.checked-*"))}
    digest = hashlib.sha256(data).hexdigest()
    if digest in records.values():
        return data, None
    if not records:
        return None, "there is no record of a passed check of it"
    if not any(records.values()):
        return None, f"its records of a passed check hold no SHA-256 digest ({', '.join(records)})"
    return None, (
        f"its SHA-256 digest ({digest[:16]}..., {len(data)} bytes) is not one that a passed "
        "check recorded: the file is truncated, corrupted or replaced"
    )


@contextlib.contextmanager
def _private_dir(folder: Path):
    """A fresh folder that only this user can write to (mkdtemp's 0700), removed after:
    in the cache's ``folder`` (which can hold code that runs; the system's temporary
    folder may be mounted noexec), else, where that cannot be written, in the system's
    temporary folder."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        where = tempfile.mkdtemp(prefix=".jcps-", dir=folder)
    except OSError:  # a read-only cache
        where = tempfile.mkdtemp(prefix="jcps-sor-")
    try:
        yield Path(where)
    finally:
        shutil.rmtree(where, ignore_errors=True)


def _compile(cxx: list[str], folder: Path) -> bytes:
    """The library compiled from ``sor.cc`` into a private folder of its own: its bytes
    (what is then loaded, checked, and cached)."""
    with _private_dir(folder) as where:
        out = where / LIBRARY
        cmd = [*cxx, *FLAGS, "-I", jax.ffi.include_dir(), str(SOURCE), "-o", str(out)]
        done = _run(cmd, 300)
        if done.returncode != 0:
            raise RuntimeError(f"{shlex.join(cmd)} failed:\n{done.stderr[-2000:]}")
        try:
            return _read_regular(out, MAX_BYTES)
        except OSError as err:
            raise RuntimeError(f"{shlex.join(cmd)} wrote no library ({err})") from None


def _open(data: bytes, folder: Path) -> ctypes.CDLL:
    """``data`` loaded as a shared library, from a file of its own (a fresh name in a
    private folder, removed once loaded): the bytes loaded are the bytes whose digest
    was compared or that were just compiled, and no later change to the cache (say a
    truncation, which would be a SIGBUS in a mapped file) reaches this process."""
    with _private_dir(folder) as where:
        path = where / LIBRARY
        path.write_bytes(data)
        return ctypes.CDLL(str(path))


def _register(data: bytes, digest: str, folder: Path) -> None:
    """Load ``data`` (see ``_open``) and register its handlers with XLA."""
    lib = _open(data, folder)
    for target in TARGETS:
        for suffix in SUFFIX.values():
            name = f"{target}_{suffix}"
            jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(getattr(lib, name)), "cpu")
    _REGISTERED.append((lib, digest))


def _store(folder: Path, data: bytes | None, digest: str) -> None:
    """Record a passed check of the library with SHA-256 ``digest``, and cache the
    library (``data``, where it was built here), each file written whole (atomically).
    The record first: a process that reads between the two then finds no library (and
    builds one, quietly) rather than a library without a record (a warning)."""
    try:
        atomic_write_bytes(_record_path(folder), f"sha256 {digest}\n".encode())
        if data is not None:
            atomic_write_bytes(folder / LIBRARY, data)
    except OSError:  # a read-only cache: built and checked again by the next process
        pass


def _check() -> str | None:
    """Why the kernel's λ differ from the XLA loop's on a small batch, or None."""
    ks = jax.random.split(jax.random.key(7), 3)
    n, batch = 40, 6
    for dtype in (jnp.float32, jnp.float64):
        out = {}
        with jax.enable_x64(dtype == jnp.float64):
            s = jax.random.uniform(ks[0], (batch, n, 1), dtype)
            r = -jnp.sin(7 * s[..., 0]) + 0.1 * jax.random.normal(ks[1], (batch, n), dtype)
            mask = jax.random.uniform(ks[2], (batch, n)) < 0.9
            # H, γ, ω, tol (relative), as traced scalars: as PUBSVE's fit passes them
            scalars = [jnp.asarray(x, dtype) for x in (100.0, 10.0, 1.0, 1e-6)]
            for impl, native in (("xla", None), ("native", SWEEPS)):
                solve = functools.partial(_check_solve, native=native)
                solve = jax.jit(jax.vmap(solve, (0, 0, 0, *[None] * 4)))
                lam, count = solve(s, r, mask, *scalars)
                out[impl] = (np.asarray(lam), np.asarray(count))
        for a, b, what in zip(out["xla"], out["native"], ("λ", "sweep counts"), strict=True):
            if not np.array_equal(a, b):
                return f"its {what} differ from the XLA loop's ({np.dtype(dtype).name})"
    return None


@full_precision
def _check_solve(s, r, mask, H, gamma, omega, tol, native):
    """One of ``_check``'s PUBSVE problems (set up as ``jcps.core.pubsve`` sets up its
    own), solved by the XLA loop, or with ``native``'s sweeps: (λ, full sweeps)."""
    shift = jnp.min(jnp.where(mask, r, jnp.inf))
    rs = jnp.where(mask, r - shift, 0.0)
    scale = jnp.maximum(jnp.max(rs), 1e-30)
    Q = jnp.where(mask[:, None] & mask[None, :], rbf(gamma, s, s) + 1.0 / H, 0.0)
    diag = jnp.where(mask, jnp.diagonal(Q), 1.0)
    lam = jnp.zeros_like(rs)
    lam, k, _ = xla_sor(Q, rs, diag, mask, lam, omega, tol * scale, 5, 20, 8, native=native)
    return lam, k


# The library whose handlers XLA holds, with its SHA-256 digest (loaded once a process:
# XLA keeps one handler per name).
_REGISTERED: list[tuple[ctypes.CDLL, str]] = []


@functools.cache
def _load() -> str | None:
    """Load the cached kernel where a passed check recorded its digest, else build it
    (a warning says why where a cached one is refused); register it, check it unless a
    check with these flags is recorded for it, and record that; None, or why not."""
    if os.environ.get("JCPS_NATIVE", "1") == "0":
        return "JCPS_NATIVE=0"
    try:
        cxx = _find_compiler()
        folder = cache_dir() / f"sor-{_key(cxx)}"
        data, refused = _cached(folder)
        if refused is not None:
            _warn_rebuilt(f"{folder / LIBRARY}: {refused}")
        built = data is None
        if built:
            data = _compile(cxx, folder)
        digest = hashlib.sha256(data).hexdigest()
        if not _REGISTERED:
            _register(data, digest, folder)
    except (OSError, RuntimeError, AttributeError) as err:
        return f"it could not be built or loaded: {err}"
    if built or _recorded(_record_path(folder)) != digest:
        why = _check_outside_traces()
        if why:
            return why
        # recorded only where the check ran these very bytes (a second load in one
        # process, as tests make, runs the handlers registered by the first)
        if _REGISTERED[0][1] == digest:
            _store(folder, data if built else None, digest)
    return None


def _check_outside_traces() -> str | None:
    """``_check`` on a thread of its own: the first use is often inside a jit trace,
    whose (thread-local) tracing would stage the check's computations instead of
    running them."""
    result: list[str | None] = []

    def target():
        try:
            result.append(_check())
        except Exception as err:  # a failing check turns the kernel off, never a run
            result.append(f"its check failed: {type(err).__name__}: {err}")

    thread = threading.Thread(target=target, name="jcps-sor-native-check")
    thread.start()
    thread.join()
    return result[0] if result else "its check did not finish"


def enabled() -> bool:
    """Whether PUBSVE's XLA loop runs as this kernel here: on the CPU backend, once it
    is built, loaded and checked (a warning says why not, once)."""
    if jax.default_backend() != "cpu":
        return False
    why = _load()
    if why is not None and why != "JCPS_NATIVE=0":
        _warn_once(why)
    return why is None


@functools.cache
def _warn_once(why: str) -> None:
    warnings.warn(
        f"jcps: PUBSVE's native CPU kernel is off ({why}); the XLA loop runs instead, with "
        "the same results, slower. Set JCPS_NATIVE=0 to choose that without this warning.",
        RuntimeWarning,
        stacklevel=3,
    )


@functools.cache
def _warn_rebuilt(why: str) -> None:
    warnings.warn(
        f"jcps: PUBSVE's native CPU kernel is not loaded from the cache ({why}); it is "
        "built again from source, checked, and cached.",
        RuntimeWarning,
        stacklevel=4,
    )


def _name(target: str, dtype) -> str:
    try:
        return f"{target}_{SUFFIX[np.dtype(dtype)]}"
    except KeyError:
        raise TypeError(f"sor_native: float32 or float64 only, got {np.dtype(dtype)}") from None


def full_sweep(Q, rs, diag, mask, lam, Qlam, omega):
    """One sweep over all coordinates: (λ, Qλ, the largest |Δλ_i|)."""
    dt = lam.dtype
    out = (
        jax.ShapeDtypeStruct(lam.shape, dt),
        jax.ShapeDtypeStruct(Qlam.shape, dt),
        jax.ShapeDtypeStruct(lam.shape[:-1], dt),
    )
    call = jax.ffi.ffi_call(_name(TARGETS[0], dt), out, vmap_method="broadcast_all")
    return call(Q, rs, diag, mask, lam, Qlam, jnp.asarray(omega, dt))


def active_sweeps(Q, rs, diag, lam, Qlam, omega, tol_abs, max_sweeps: int, active_size: int):
    """The active-set sweeps over the first ``active_size`` support vectors: λ."""
    dt = lam.dtype
    call = jax.ffi.ffi_call(
        _name(TARGETS[1], dt), jax.ShapeDtypeStruct(lam.shape, dt), vmap_method="broadcast_all"
    )
    return call(
        Q,
        rs,
        diag,
        lam,
        Qlam,
        jnp.asarray(omega, dt),
        jnp.asarray(tol_abs, dt),
        max_sweeps=np.int64(max_sweeps),
        active_size=np.int64(active_size),
    )


SWEEPS = Sweeps(full_sweep, active_sweeps)  # what ``jcps.core.pubsve.sor_xla.sor`` takes


def sweeps(dtype) -> Sweeps | None:
    """The kernel's two sweeps for λ of ``dtype``; None for the dtypes it lacks (those
    keep the XLA loop)."""
    return SWEEPS if np.dtype(dtype) in SUFFIX else None
