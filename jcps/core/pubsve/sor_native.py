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
``c++``; C++17) into ``$JCPS_CACHE_DIR`` (else ``$XDG_CACHE_HOME/jcps``, else
``~/.cache/jcps``), under a key of its source, the flags, jaxlib's version and the
processor, and is then checked once against the XLA loop (``sor_xla.sor``, which
takes this kernel's sweeps as ``SWEEPS`` and imports nothing of it) on a small batch
of problems for identical results, in float32 and float64 (once per jax version and
``XLA_FLAGS``). ``JCPS_NATIVE=0`` turns it off. Where it cannot be
built or the check fails, one warning says why and PUBSVE keeps the XLA loop: the
same results, slower. ``python -m jcps.core.pubsve`` builds and checks it, and says
whether it is on.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jcps.core.kernels import full_precision, rbf
from jcps.core.pubsve.sor_xla import Sweeps
from jcps.core.pubsve.sor_xla import sor as xla_sor

SOURCE = Path(__file__).with_name("sor.cc")
# -ffp-contract=off: the source's own fused multiply-adds, and no others (see sor.cc).
FLAGS = ("-O3", "-std=c++17", "-fPIC", "-shared", "-march=native", "-ffp-contract=off", "-w")
TARGETS = ("jcps_sor_full_sweep", "jcps_sor_active_sweeps")
SUFFIX = {np.dtype(np.float32): "f32", np.dtype(np.float64): "f64"}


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
    it is not on PATH."""
    cmd = shlex.split(os.environ.get("CXX", "c++"))
    found = shutil.which(cmd[0]) if cmd else None
    return [found, *cmd[1:]] if found else None


def _key(cxx: list[str]) -> str:
    import jaxlib

    version = subprocess.run([*cxx, "--version"], capture_output=True, text=True).stdout
    parts = (SOURCE.read_bytes().decode(), " ".join(FLAGS), jaxlib.__version__, version)
    parts += (platform.machine(), _processor())
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def _build() -> Path:
    """The shared library, compiled here unless a build with the same key exists."""
    cxx = _compiler()
    if cxx is None:
        raise RuntimeError(f"no C++ compiler: {os.environ.get('CXX', 'c++')!r} is not on PATH")
    lib = cache_dir() / f"sor-{_key(cxx)}" / "libjcps_sor.so"
    if lib.exists():
        return lib
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=lib.parent, suffix=".so", delete=False) as tmp:
        part = Path(tmp.name)
    cmd = [*cxx, *FLAGS, "-I", jax.ffi.include_dir(), str(SOURCE), "-o", str(part)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
        os.replace(part, lib)  # atomic: a concurrent build of the same key writes the same file
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"{' '.join(cmd)} took more than 300 s") from None
    finally:
        part.unlink(missing_ok=True)
    return lib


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


_REGISTERED: list = []  # the library whose handlers XLA holds (loaded once a process)


@functools.cache
def _load() -> str | None:
    """Build, load and register the kernel and check it once; None, or why not."""
    if os.environ.get("JCPS_NATIVE", "1") == "0":
        return "JCPS_NATIVE=0"
    try:
        lib_path = _build()
        if not _REGISTERED:  # XLA keeps one handler per name for the process
            lib = ctypes.cdll.LoadLibrary(str(lib_path))
            for target in TARGETS:
                for suffix in SUFFIX.values():
                    name = f"{target}_{suffix}"
                    capsule = jax.ffi.pycapsule(getattr(lib, name))
                    jax.ffi.register_ffi_target(name, capsule, "cpu")
            _REGISTERED.append(lib)
    except (OSError, RuntimeError, AttributeError) as err:
        return f"it could not be built or loaded: {err}"
    # XLA_FLAGS can change what XLA's loop does (whether it fuses the multiply-add)
    flags = hashlib.sha256(os.environ.get("XLA_FLAGS", "").encode()).hexdigest()[:8]
    checked = lib_path.with_suffix(f".checked-{jax.__version__}-{flags}")
    if not checked.exists():
        why = _check_outside_traces()
        if why:
            return why
        try:
            checked.touch()
        except OSError:  # a read-only cache: checked again by the next process
            pass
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
