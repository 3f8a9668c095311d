"""A sweep's programs, compiled in this process's threads or in worker processes.

Tracing and lowering a configuration's program is Python work that holds the GIL.
Alone in its process on one H200 host, the arm's first configuration traced for
8-11 s, lowered for 1 s and compiled for 12-14 s; in threads beside the Rastrigin's
and the catapult's (one H100 host), all of them tracing in turn, each of its six took
63-68 s (docs/performance.md). On accelerators, each configuration is therefore traced,
lowered and compiled in a worker process (``python -m jcps.experiment.compiling``: a
fresh interpreter, one per configuration, as many at once as free cores), which sends
back the serialized executable (``jax.experimental.serialize_executable``); loading it
here took 1.3 s and gave the same arrays as the executable compiled here. CPUs keep
the threads (the runs share the cores with the compilations there; a CPU executable
loads only once LAPACK's targets are registered, ``_register_cpu_targets``, and a CPU
worker compiles without the persistent cache, ``_worker``).

``JCPS_COMPILE_PROCESSES``: ``auto`` (the default: worker processes on accelerators),
``1`` (always; sweeps with the live view or over several devices keep threads),
``0`` (never).
"""

from __future__ import annotations

import functools
import os
import pickle
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from jcps.core.files import atomic_write_bytes

SETTING = "JCPS_COMPILE_PROCESSES"


def make_env(exp, sw: dict):
    """The experiment's environment, with the numerical switches resolved for this
    backend (``sw``; PUBSVE's implementation is the runner's, not the environment's)."""
    from jcps import envs

    env_switches = {k: v for k, v in sw.items() if k != "pubsve_impl"}
    return envs.make(exp.env, **(exp.env_kwargs | env_switches))


def program(exp, env, static, tap, mesh, n_dev: int):
    """The configuration's batched program (not jitted): every run of a chunk at
    once, sharded over the devices where there are several; only what the results
    files keep leaves the device."""
    import jax
    from jax.sharding import PartitionSpec

    from jcps.engine import runner

    run_one = runner.make_run(static, env, tap=tap)

    def run_kept(hyper, key_data):
        state, metrics = run_one(hyper, jax.random.wrap_key_data(key_data))
        return state.method.policy, metrics

    batched = jax.vmap(run_kept)
    if n_dev > 1:  # each device runs its own runs: nothing for the partitioner to guess
        # (a Pallas kernel, such as PUBSVE's SOR on GPUs, has no partitioning rule)
        batched = jax.shard_map(
            batched,
            mesh=mesh,
            in_specs=PartitionSpec("runs"),
            out_specs=PartitionSpec("runs"),
            check_vma=False,
        )
    return batched


def compile_here(exp, env, static, tap, first_chunk, mesh, n_dev: int):
    """(compiled, seconds): lowered and compiled in this process."""
    import jax

    t = time.perf_counter()
    # x64 is thread-local: a float64 experiment compiles in float64 without turning
    # the other experiments of the process (``jcps.paper.reproduce``) into float64.
    with jax.enable_x64(exp.dtype == "float64"):
        compiled = jax.jit(program(exp, env, static, tap, mesh, n_dev)).lower(*first_chunk)
        compiled = compiled.compile()
    return compiled, time.perf_counter() - t


def use_processes(backend: str, n_dev: int, live: bool) -> bool:
    """Whether this sweep compiles in worker processes (module text)."""
    value = os.environ.get(SETTING, "auto").strip().lower()
    if value not in ("auto", "0", "1"):
        raise ValueError(f"{SETTING} must be auto, 0 or 1, got {value!r}")
    if value == "0" or n_dev > 1 or live:  # a host callback or a mesh stays in this process
        return False
    return value == "1" or backend != "cpu"


WORKER_BYTES = 3 << 30  # host memory a worker may take: the arm's peaked near 2 GiB
_SLOTS: threading.BoundedSemaphore | None = None
_SLOTS_LOCK = threading.Lock()
_FELL_BACK: list[str] = []  # why a worker failed (warned once a process)


def n_workers() -> int:
    """Worker processes at a time: one per core but one (the sweep's), no more than
    the host's available memory holds at ``WORKER_BYTES`` each."""
    cores = os.cpu_count() or 2
    try:
        free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # not every platform says
        free = cores * WORKER_BYTES
    return int(max(1, min(cores - 1, free // WORKER_BYTES)))


def _slots() -> threading.BoundedSemaphore:
    global _SLOTS
    with _SLOTS_LOCK:
        if _SLOTS is None:
            _SLOTS = threading.BoundedSemaphore(n_workers())
        return _SLOTS


def compile_in_worker(exp, method: str, ue: int, sw: dict, first_chunk):
    """(compiled, seconds): compiled in a worker process, loaded here; None where the
    worker failed (one warning a process says why: the caller compiles here). The
    seconds are the worker's build, trace, lowering and compilation plus the load
    here, not the worker's start or its wait for a free slot."""
    from jcps import methods, selection

    job = dict(
        exp=exp,
        method=method,
        ue=ue,
        sw=sw,
        first_chunk=jax_to_numpy(first_chunk),
        # what this process registered at run time (jcps.methods.register, ...)
        methods=dict(methods.REGISTRY),
        selections=dict(selection.REGISTRY),
    )
    with _slots(), tempfile.TemporaryDirectory(prefix="jcps-compile-") as tmp:
        job_path, out_path = Path(tmp) / "job.pkl", Path(tmp) / "executable.pkl"
        job_path.write_bytes(pickle.dumps(job))
        env = os.environ | {
            # the worker's own GPU context only: the sweep's process holds the memory
            "XLA_PYTHON_CLIENT_PREALLOCATE": "false",
            "PYTHONPATH": os.pathsep.join(p for p in sys.path if p),  # a user's modules
        }
        cmd = [sys.executable, "-m", "jcps.experiment.compiling", str(job_path), str(out_path)]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode or not out_path.exists():
            _fall_back(f"{method}, update_every={ue}: {proc.stderr.strip()[-800:]}")
            return None
        blob, worker_s = pickle.loads(out_path.read_bytes())
    t = time.perf_counter()
    compiled = load(blob)
    return compiled, worker_s + time.perf_counter() - t


def _fall_back(why: str) -> None:
    if not _FELL_BACK:
        warnings.warn(
            f"a compile worker process failed, so this configuration compiles in the "
            f"sweep's process (slower; {SETTING}=0 skips the workers): {why}",
            stacklevel=3,
        )
    _FELL_BACK.append(why)


def jax_to_numpy(tree):
    """The chunk's arrays as NumPy (sent to the worker, which places them itself)."""
    import jax

    return jax.tree.map(np.asarray, tree)


def load(blob: bytes):
    """A serialized executable (``_worker``'s), loaded on this process's devices."""
    import jax
    from jax.experimental import serialize_executable

    if jax.default_backend() == "cpu":
        _register_cpu_targets()
    return serialize_executable.deserialize_and_load(*pickle.loads(blob))


@functools.cache
def _register_cpu_targets() -> None:
    """LAPACK's custom-call targets, which jaxlib registers when a program that uses
    them is first lowered: loading a CPU executable that calls one before that
    crashes the process (jaxlib 0.10.2). Lowering one small program that calls each
    registers them all; PUBSVE's native kernel registers its own when it loads."""
    import jax
    import jax.numpy as jnp

    def uses_lapack(a):
        spd = a @ a.T + 4 * jnp.eye(a.shape[0], dtype=a.dtype)
        c = jnp.linalg.cholesky(spd)
        t = jax.scipy.linalg.solve_triangular(c, a, lower=True)
        w, v = jnp.linalg.eigh(spd)
        q, r = jnp.linalg.qr(a)
        u, s, vt = jnp.linalg.svd(a, full_matrices=False)
        lu = jax.scipy.linalg.lu_factor(spd)[0]
        return t, w, v, q, r, u, s, vt, lu

    for dtype in ("float32", "float64"):
        with jax.enable_x64(dtype == "float64"):
            jax.jit(uses_lapack).lower(jnp.ones((3, 3), dtype))
    from jcps.core.pubsve import sor_native

    sor_native.enabled()  # PUBSVE's native kernel, registered where it is on


def _worker(job: dict) -> tuple[bytes, float]:
    """In the worker: build, trace, lower and compile the configuration's program;
    the serialized executable and the seconds it took."""
    import jax
    from jax.experimental import serialize_executable
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from jcps import methods, selection

    if jax.default_backend() == "cpu":
        # A CPU executable that the persistent cache gave back serializes without some
        # of its functions (jaxlib 0.10.2: "Function ... not found" when the sweep runs
        # it), so a CPU worker compiles afresh.
        jax.config.update("jax_enable_compilation_cache", False)
    t = time.perf_counter()
    methods.REGISTRY.update(job["methods"])
    selection.REGISTRY.update(job["selections"])
    exp, sw = job["exp"], job["sw"]
    env = make_env(exp, sw)
    static = exp.static(job["method"], job["ue"], sw)
    mesh = Mesh(np.array(jax.devices()[:1]), ("runs",))
    sharding = NamedSharding(mesh, PartitionSpec("runs"))
    with jax.enable_x64(exp.dtype == "float64"):
        chunk = jax.tree.map(lambda x: jax.device_put(x, sharding), job["first_chunk"])
    compiled, _ = compile_here(exp, env, static, None, chunk, mesh, 1)
    blob = pickle.dumps(serialize_executable.serialize(compiled))
    return blob, time.perf_counter() - t


def main(argv: list[str]) -> int:
    """``python -m jcps.experiment.compiling JOB OUT``: the worker's side."""
    job_path, out_path = (Path(a) for a in argv)
    result = _worker(pickle.loads(job_path.read_bytes()))
    atomic_write_bytes(out_path, pickle.dumps(result))  # whole or absent
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
