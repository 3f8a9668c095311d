"""Grid sweeps: ``python -m jcps.sweep EXPERIMENT.toml [options]``.

For each method and each ``update_every`` (what changes shapes: one compilation
each) the sweep runs one jitted, vmapped ``run`` over every (grid point, seed)
pair at once. Seeds are ``split(key(seed), n_runs)`` at every grid point: common
random numbers, so configurations are compared on the same randomness. The batch
of runs is sharded over all local devices (``jax.sharding``). Results go to one
folder (see ``jcps.results``), written atomically; ``--resume`` skips finished
configurations.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from importlib import metadata
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jcps import config, results


def _git(*args: str) -> str:
    out = subprocess.run(
        ["git", *args], capture_output=True, text=True, check=True, cwd=Path(__file__).parent
    )
    return out.stdout


def git_provenance() -> dict:
    """The code a sweep runs: commit, whether files outside ``results/`` differ from it
    (changed tracked files and untracked, not ignored ones), and the SHA-256 of that
    diff (results folders change while sweeps write into them: they do not count).

    Returns ``{"commit": ..., "dirty": bool, "diff_sha256": str | None, "dirty_files":
    [...]}``; ``commit`` is "unknown" outside a git checkout.
    """
    try:
        top = _git("rev-parse", "--show-toplevel").strip()
        commit = _git("-C", top, "rev-parse", "HEAD").strip()
        outside = ("--", ".", ":(exclude)results")
        files = _git("-C", top, "diff", "HEAD", "--name-only", "-z", *outside).split("\0")
        untracked = _git("-C", top, "ls-files", "-z", "--others", "--exclude-standard", *outside)
        files, untracked = [f for f in files if f], [f for f in untracked.split("\0") if f]
        diff = _git("-C", top, "diff", "HEAD", *outside) if files else ""
        for name in untracked:  # new files count too: their names and contents
            path = Path(top) / name  # a link (to a folder, say) by its target
            if path.is_symlink():
                data = os.fsencode(os.readlink(path))
            elif path.is_dir():  # a nested repository ("sub/"): its name only
                data = b""
            else:
                data = path.read_bytes()
            diff += f"\n{name}\n" + hashlib.sha256(data).hexdigest()
        files += untracked
    except (OSError, subprocess.CalledProcessError):
        return {"commit": "unknown", "dirty": None, "diff_sha256": None, "dirty_files": []}
    return {
        "commit": commit,
        "dirty": bool(files),
        "diff_sha256": hashlib.sha256(diff.encode()).hexdigest() if files else None,
        "dirty_files": files[:50],
    }


def _git_commit(git: dict) -> str:
    """The manifest's one-line form: the commit, "-dirty" where code differed from it."""
    return git["commit"] + ("-dirty" if git["dirty"] else "")


def package_versions() -> dict[str, str]:
    """Python's and the numerical packages' versions (those installed)."""
    out = {"python": platform.python_version()}
    for pkg in ("jax", "jaxlib", "numpy", "scipy", "mujoco", "mujoco-mjx"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def host_cpu() -> str:
    """The host's processor: model, family and model numbers, widest vector
    instructions and cache size, e.g. "AMD EPYC (family 26, model 2), avx512f, 1024 KB".

    Runs are bit-identical only on the same kind of processor (docs/sweeps.md,
    "What the same means"): XLA's CPU code and its kernels' blocking depend on it."""
    info: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if not key and info:  # the first processor's block is enough
                    break
                info.setdefault(key, value.strip())
    except OSError:
        pass
    model = info.get("model name") or platform.processor() or platform.machine()
    if "cpu family" in info:
        model += f" (family {info['cpu family']}, model {info.get('model', '?')})"
    elif "CPU part" in info:  # Arm: no model name; the implementer and part identify it
        model += f" (implementer {info.get('CPU implementer', '?')}, part {info['CPU part']})"
    flags = set((info.get("flags") or info.get("Features") or "").split())
    widest = ("avx512f", "avx2", "avx", "sse4_2", "sve2", "sve", "asimd")
    isa = next((x for x in widest if x in flags), None)
    parts = [model, isa, info.get("cache size")]
    return ", ".join(p for p in parts if p)


def compile_workers(n_configs: int) -> int:
    """Threads that compile configurations ahead: half the cores, at most one each."""
    return max(1, min(n_configs, (os.cpu_count() or 2) // 2))


def switches(exp: config.Experiment, backend: str, method: str | None = None) -> dict:
    """The numerical switches that ``exp`` leaves to the backend, resolved: PUBSVE's
    implementation (the Pallas kernel on GPUs, the XLA loop elsewhere, unless
    [algorithm] pubsve_impl or ``--pubsve-impl`` names one; for ``method``, only where
    its configuration fits PUBSVE) and the environment's own (the arm's simulator).
    Recorded in the manifest and part of the configuration hash."""
    from jcps import envs, pubsve

    out = {}
    if method is None or exp.static(method, exp.update_every[0]).needs_upper:
        out["pubsve_impl"] = exp.algorithm.get("pubsve_impl", pubsve.default_impl(backend))
    return out | envs.switches(exp.env, backend, **exp.env_kwargs)


def _config_hash(
    exp: config.Experiment,
    method: str,
    update_every: int,
    n_devices: int = 1,
    sw: dict | None = None,
) -> str:
    """What determines one configuration's arrays (not the profile's name): the
    resolved config (dtype included), the solvers' versions, the numerical switches
    ``sw`` (``switches``) and, where it is not 1, the device count (float32 runs
    vectorised for other shard shapes differ by rounding, which chaotic learning runs
    amplify; single-device hashes predate this key).

    ``sw=None`` gives the hash from before the switches were recorded (hash scheme
    1), which ``hash_status`` still accepts where they resolve as they did then."""
    from jcps import runner

    payload = exp.resolved() | {"method": method, "update_every": update_every}
    # An explicit [algorithm] pubsve_impl is hashed as a switch (the same arrays as the
    # default that resolves to it), not as a setting.
    payload["algorithm"] = {k: v for k, v in exp.algorithm.items() if k != "pubsve_impl"}
    payload["numerics"] = runner.numerics(exp.static(method, update_every))
    if n_devices != 1:
        payload["n_devices"] = n_devices
    if sw is not None:
        payload["switches"] = sw
    payload.pop("profile")
    payload.pop("paper_scale")
    payload.pop("chosen_at")
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def config_hash(exp: config.Experiment, method: str, ue: int, n_dev: int, backend: str) -> str:
    """The hash of a configuration computed on ``backend`` with its default switches."""
    return _config_hash(exp, method, ue, n_dev, switches(exp, backend, method))


def _platform(device_kind: str) -> str:
    """A manifest's device kind ("cpu", "NVIDIA H100 80GB HBM3") -> its backend."""
    return "cpu" if device_kind.lower() == "cpu" else "gpu"


def hash_status(
    exp: config.Experiment, method: str, ue: int, stored: str, n_dev: int, sw: dict, entry: dict
) -> tuple[str | None, dict | None]:
    """Whether a stored configuration file holds what this code computes with the
    switches ``sw``: ("current", sw) where its hash is today's; ("scheme 1",
    switches then) for a hash from before the switches were hashed, where they
    resolved as ``sw`` on the same kind of backend (``entry``'s device); else
    (None, None).

    A scheme-1 file used the backend's defaults: the arm's simulator by platform,
    PUBSVE's XLA loop on a CPU, and on a GPU the Pallas kernel unless the device
    script's probe had switched to the loop (unrecorded then: it is recorded so).
    """
    if stored == _config_hash(exp, method, ue, n_dev, sw):
        return "current", sw
    if stored != _config_hash(exp, method, ue, n_dev, None):
        return None, None
    if "pubsve_impl" in sw and "pubsve_impl" in exp.algorithm:  # chosen: not a default
        return None, None
    from jcps import envs

    written_on = _platform(entry.get("device", "cpu"))
    then = dict(sw) | envs.switches(exp.env, written_on, **exp.env_kwargs)
    if "pubsve_impl" in sw:
        then["pubsve_impl"] = "xla" if written_on == "cpu" else "unrecorded (GPU, hash scheme 1)"
    same = {k: v for k, v in then.items() if k != "pubsve_impl"} == {
        k: v for k, v in sw.items() if k != "pubsve_impl"
    }
    now_default = switches(exp, written_on, method).get("pubsve_impl")
    if same and sw.get("pubsve_impl") == now_default:
        return "scheme 1", then
    return None, None


def check_writable(out: Path) -> None:
    """Create ``out`` and write a probe file there, or raise ValueError naming it (before
    anything is compiled: a sweep must not find this out after its first result)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        results.atomic_write_bytes(out / ".write-probe", b"")
        (out / ".write-probe").unlink()
    except OSError as err:
        raise ValueError(f"results folder {out} is not writable: {err}") from None


def resolve_commit(git: dict) -> str | None:
    """The commit whose code a "dirty" sweep ran, where one is known here.

    The device machines copy the working tree with a ``.git`` from the session's
    start, so a sweep there records that older commit as dirty, with the SHA-256 of
    ``git diff`` against it. A descendant X of the recorded commit whose ``git diff
    C X`` (outside ``results/``) has that same hash is the code that ran, exactly
    (and no untracked file was counted). Returns X, or None.
    """
    commit, sha = git.get("commit"), git.get("diff_sha256")
    files = git.get("dirty_files") or []
    if not (git.get("dirty") and commit and sha):
        return None
    try:
        top = _git("rev-parse", "--show-toplevel").strip()
        tracked = set(_git("-C", top, "diff", "--name-only", "-z", commit, "HEAD").split("\0"))
        if not set(files) <= tracked:  # an untracked file or a change never committed
            return None
        candidates = _git("-C", top, "rev-list", "--ancestry-path", f"{commit}..HEAD").split()
        for x in candidates:
            diff = _git("-C", top, "diff", commit, x, "--", ".", ":(exclude)results")
            if hashlib.sha256(diff.encode()).hexdigest() == sha:
                return x
    except (OSError, subprocess.CalledProcessError):
        return None
    return None


def resolved_git(git: dict) -> dict:
    """``git`` (a manifest's record), or, where ``resolve_commit`` finds the commit
    that ran, the record of that clean commit, with what the sweep saw kept under
    ``recorded``."""
    resolved = resolve_commit(git)
    if not resolved:
        return git
    return {
        "commit": resolved,
        "dirty": False,
        "diff_sha256": None,
        "dirty_files": [],
        "recorded": git,
        "resolved_how": f"the recorded diff_sha256 is sha256(git diff {git['commit'][:10]} "
        f"{resolved[:10]} -- . ':(exclude)results')",
    }


def verify_numerics(exp: config.Experiment, out: str | Path) -> dict[str, bool]:
    """Check every configuration file of ``out`` against the current solvers: its stored
    config_hash is what the current code computes for it (``hash_status``, on the
    backend that wrote it) or it is not. The manifest's entries get ``numerics``
    (verified) or ``stale: true``, so that the report can say which results predate a
    solver change; a device sweep's git record is resolved to the commit that ran
    (``resolved_git``).

    Returns:
        {file name: whether it matches the current solvers}.
    """
    from jcps import runner

    out = Path(out)
    manifest = results.load_json(out / "manifest.json")
    found = {}
    for method, ue in ((m, ue) for m in exp.methods for ue in exp.update_every):
        name = results.config_file(method, ue)
        if not (out / name).exists():
            continue
        stored = str(results.load_npz(out / name).get("config_hash"))
        entry = manifest.setdefault("configurations", {}).setdefault(name, {})
        n_dev = entry.get("device_count", manifest.get("device", {}).get("count", 1))
        entry.setdefault("device", manifest.get("device", {}).get("kind", "cpu"))
        written_on = _platform(entry["device"])
        # A scheme-2 file's own switches (e.g. --pubsve-impl xla), else the defaults.
        sw = entry.get("switches") if entry.get("hash_scheme") == 2 else None
        sw = sw or switches(exp, written_on, method)
        status, sw_then = hash_status(exp, method, ue, stored, n_dev, sw, entry)
        entry["stale"] = status is None
        if status:
            entry["numerics"] = runner.numerics(exp.static(method, ue))
            entry["numerics_verified"] = "config_hash recomputed with the current solvers"
            entry["hash_scheme"] = 2 if status == "current" else 1
            entry["switches"] = sw_then
        found[name] = status is not None
    manifest["git"] = resolved_git(manifest.get("git", {}))
    if "commit" in manifest["git"]:
        manifest["git_commit"] = _git_commit(manifest["git"])
    results.save_json(out / "manifest.json", manifest)
    return found


def run_experiment(
    exp: config.Experiment,
    out: str | Path,
    resume: bool = False,
    progress: bool = True,
) -> Path:
    """Run every configuration of ``exp`` and write the results folder ``out``.

    Returns:
        The results folder.
    """
    return start_experiment(exp, out, resume)(progress)


class _Layout(NamedTuple):
    """How a sweep's runs are cut into device calls: run i is grid point i // R
    with seed i % R; chunks of equal shape (one compilation) bound the memory; the
    padding repeats the last run."""

    G: int  # grid points
    R: int  # seeds
    chunk: int  # runs per device call
    n_chunks: int
    point_of: np.ndarray  # [padded] grid point of each run
    seed_of: np.ndarray  # [padded] seed index of each run

    @property
    def batch(self) -> int:
        return self.G * self.R


def _layout(exp: config.Experiment, n_dev: int) -> _Layout:
    G, R = len(exp.grid_points), exp.n_runs
    batch = G * R
    chunk = min(batch, exp.max_batch) if exp.max_batch > 0 else batch
    chunk = -(-chunk // n_dev) * n_dev
    n_chunks = -(-batch // chunk)
    run_index = np.minimum(np.arange(n_chunks * chunk), batch - 1)
    return _Layout(G, R, chunk, n_chunks, run_index // R, run_index % R)


def _inputs(exp: config.Experiment, lay: _Layout, sharding) -> list:
    """The (hyper, key data) of every chunk, as arrays sharded over the devices."""
    import jax

    from jcps import schema

    dtype = np.dtype(exp.dtype)
    points = exp.grid_points
    flat = {
        name: np.asarray([p.get(name, exp.hyper.get(name, default)) for p in points], dtype)[
            lay.point_of
        ]
        for name, default in schema.flat_hyper(schema.Hyper()).items()
    }
    hyper = schema.make_hyper(**flat)
    # Common random numbers: the same R seed keys at every grid point. Keys travel as
    # raw data so that every process can hand over its own shard (multi-process runs).
    key_data = jax.random.key_data(jax.random.split(jax.random.key(exp.seed), lay.R))
    keys = np.asarray(key_data)[lay.seed_of]

    def global_array(x):  # each process supplies the shards of its own devices
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    c = lay.chunk
    return [
        (
            jax.tree.map(lambda x, i=i: global_array(x[i * c : (i + 1) * c]), hyper),
            global_array(keys[i * c : (i + 1) * c]),
        )
        for i in range(lay.n_chunks)
    ]


def _new_manifest(exp, env, devices, sw: dict) -> dict:
    import jax

    from jcps import sor_native

    git = git_provenance()
    return {
        "config": exp.resolved(),
        "git_commit": _git_commit(git),
        "git": git,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        # PUBSVE's "xla" loop as jcps.sor_native's kernel (provenance: the same arrays)
        "pubsve_native": sor_native.enabled(),
        "versions": package_versions(),
        "device": {
            "platform": devices[0].platform,
            "kind": devices[0].device_kind,
            "count": len(devices),
            "processes": jax.process_count(),
            "host": platform.node(),
            "cpu": host_cpu(),
        },
        "switches": sw,  # the numerical switches this sweep resolved (sweep.switches)
        # Scalar choices the benchmark resolved itself (the arm's simulator="auto").
        "env_params": {
            k: v
            for k, v in (env.params if isinstance(env.params, dict) else {}).items()
            if isinstance(v, str | int | float | bool)
        },
        "configurations": {},
    }


def _earlier(manifest: dict, path: Path, resume: bool) -> dict:
    """Carry an earlier manifest's configuration entries into ``manifest``."""
    earlier = {}
    if resume and path.exists():
        try:
            earlier = results.load_json(path)
        except (OSError, ValueError) as err:  # cut short or corrupted: rebuild it
            warnings.warn(
                f"{path} is unreadable ({err}); rebuilding it from the configuration files",
                stacklevel=3,
            )
    if earlier:
        manifest["configurations"] = earlier.get("configurations", {})
        if "last_sweep" in earlier:  # kept until a sweep here runs something
            manifest["last_sweep"] = earlier["last_sweep"]
        for entry in manifest["configurations"].values():  # written before it was recorded
            entry.setdefault("device", earlier.get("device", {}).get("kind", "unknown"))
    return earlier


def _todo(exp, out: Path, manifest: dict, earlier: dict, resume: bool, n_dev: int, backend: str):
    """The configurations still to run, as (method, ue, file name, hash, path)."""
    todo = []
    for method, ue in ((m, ue) for m in exp.methods for ue in exp.update_every):
        name = results.config_file(method, ue)
        sw = switches(exp, backend, method)
        digest = _config_hash(exp, method, ue, n_dev, sw)
        path = out / name
        if resume and path.exists():
            try:
                stored = results.load_npz(path)
            except Exception as err:  # a truncated or corrupted file: compute it again
                warnings.warn(f"{path} is unreadable ({err}); recomputing it", stacklevel=3)
                stored = {}
            entry = manifest["configurations"].get(name, {})
            if "manifest_entry" in stored and (
                entry.get("config_hash") != str(stored.get("config_hash")) or entry.get("stale")
            ):
                # killed between the file and the manifest (or the entry is an older
                # file's): the file carries its own entry
                entry = json.loads(str(stored["manifest_entry"]))
            stored_hash = str(stored.get("config_hash"))
            status, sw_then = hash_status(exp, method, ue, stored_hash, n_dev, sw, entry)
            if status:
                manifest["configurations"][name] = entry | {
                    "switches": sw_then,
                    "hash_scheme": 2 if status == "current" else 1,
                }
                continue
            stored_devices = entry.get("device_count", earlier.get("device", {}).get("count", 1))
            if (
                n_dev > 1
                and stored_devices == 1
                and hash_status(exp, method, ue, stored_hash, 1, sw, entry)[0]
            ):
                raise ValueError(
                    f"{path} was computed on 1 device and this sweep runs on {n_dev}: "
                    "float32 runs differ between shard shapes, so resuming would mix "
                    "them; use another --out, or delete the file to recompute it"
                )
        todo.append((method, ue, name, digest, path))
    return todo


def _compiler(exp, env, sw: dict, first_chunk, mesh, n_dev: int) -> Callable:
    """``compile_config(method, ue) -> (static, compiled, seconds)`` (thread-safe)."""
    import jax
    from jax.sharding import PartitionSpec

    from jcps import runner

    def compile_config(method, ue):
        static = exp.static(method, ue, sw)
        run_one = runner.make_run(static, env)

        def run_kept(hyper, key_data):  # only what is saved leaves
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
        t = time.perf_counter()
        # x64 is thread-local: a float64 experiment compiles in float64 without turning
        # the other experiments of the process (``jcps.reproduce``) into float64.
        with jax.enable_x64(exp.dtype == "float64"):
            compiled = jax.jit(batched).lower(*first_chunk).compile()
        return static, compiled, time.perf_counter() - t

    return compile_config


def start_experiment(
    exp: config.Experiment,
    out: str | Path,
    resume: bool = False,
    pool: ThreadPoolExecutor | None = None,
) -> Callable[..., Path]:
    """Set up ``exp`` and submit its compilations to ``pool``; run nothing yet.

    Returns ``finish(progress=True)``, which runs the configurations as their
    compilations complete, writes the results folder and returns it. Starting
    several experiments before finishing the first overlaps the later ones'
    compilation with the earlier ones' runs (``jcps.reproduce`` does); results do
    not depend on it. Without a pool the experiment gets its own.
    """
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from jcps import envs

    out = Path(out)
    if jax.process_index() == 0:  # one process writes (several may share the folder)
        check_writable(out)
        for stale in out.glob(".*.tmp"):  # a write cut short by a kill: never a result
            stale.unlink(missing_ok=True)
    else:
        out.mkdir(parents=True, exist_ok=True)
    backend = jax.default_backend()
    sw = switches(exp, backend)
    env_switches = {k: v for k, v in sw.items() if k != "pubsve_impl"}
    env = envs.make(exp.env, **(exp.env_kwargs | env_switches))
    devices = jax.devices()
    n_dev = len(devices)
    n_local = len(jax.local_devices())  # one CPU device per process (distributed) is fine
    if devices[0].platform == "cpu" and n_local > 1:
        import jaxlib

        warnings.warn(
            f"{n_local} CPU devices in this process (--xla_force_host_platform_device_count?): "
            "with jaxlib 0.10.2 the runs' bench-sized programs were seen to hang when they "
            "ran on two CPU devices at once (docs/decisions.md, 'Speed'; other versions "
            f"untried, this is {jaxlib.__version__}); one CPU device is the safe setting",
            stacklevel=2,
        )
    lay = _layout(exp, n_dev)
    mesh = Mesh(np.array(devices), ("runs",))
    with jax.enable_x64(exp.dtype == "float64"):
        chunks = _inputs(exp, lay, NamedSharding(mesh, PartitionSpec("runs")))
    manifest = _new_manifest(exp, env, devices, sw)
    earlier = _earlier(manifest, out / "manifest.json", resume)
    todo = _todo(exp, out, manifest, earlier, resume, n_dev, backend)
    n_skipped = len(exp.methods) * len(exp.update_every) - len(todo)

    # XLA compiles outside the GIL: every configuration is compiled ahead, in
    # parallel, while the earlier ones run; results do not depend on it.
    own_pool = pool is None
    if own_pool:
        pool = ThreadPoolExecutor(max_workers=compile_workers(len(todo)))
    compile_config = _compiler(exp, env, sw, chunks[0], mesh, n_dev)
    futures = [pool.submit(compile_config, m, ue) for m, ue, *_ in todo]
    sweep = _Sweep(exp, env, out, manifest, todo, futures, chunks, lay, devices, n_skipped)

    def finish(progress: bool = True) -> Path:
        try:
            return sweep.finish(progress)
        finally:
            if own_pool:
                pool.shutdown(wait=False, cancel_futures=True)

    return finish


def _fetch(tree):
    import jax

    if jax.process_count() == 1:
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


class _Sweep(NamedTuple):
    """A started experiment: what ``finish`` runs and writes."""

    exp: config.Experiment
    env: Any
    out: Path
    manifest: dict
    todo: list
    futures: list
    chunks: list
    lay: _Layout
    devices: list
    n_skipped: int

    @property
    def writer(self) -> bool:
        import jax

        return jax.process_index() == 0  # one process writes; all compute

    def finish(self, progress: bool) -> Path:
        """Run every compiled configuration as it comes, write it, then the folder."""
        from tqdm.auto import tqdm

        t_sweep = time.perf_counter()
        show = progress and self.writer
        bar = tqdm(
            total=len(self.todo) + self.n_skipped,
            initial=self.n_skipped,
            desc=self.exp.name,
            unit="config",
            disable=not show,
            file=sys.stderr,
        )
        for item, future in zip(self.todo, self.futures, strict=True):
            bar.set_postfix_str(f"{item[2]}: compiling")
            t0 = time.perf_counter()
            try:
                static, compiled, t_compile = future.result()
            except BaseException:  # a failed compile or a Ctrl-C: drop the queued ones
                for f in self.futures:
                    f.cancel()
                raise
            eps = self.run_config(
                item, static, compiled, (t0, time.perf_counter(), t_compile), show, bar
            )
            bar.set_postfix_str(f"{item[2]}: {eps:,.0f} episodes/s")
            bar.update()
        bar.close()
        if self.todo:
            self.manifest["last_sweep"] = {  # this invocation's wall time, compilation included
                "configurations": [name for _, _, name, _, _ in self.todo],
                "wall_time_s": time.perf_counter() - t_sweep,
            }
        if self.writer:
            t_folder = time.perf_counter()
            self.write_folder(progress)
            if self.todo:  # the folder's figure data and summary, after the runs
                self.manifest["last_sweep"]["write_folder_s"] = time.perf_counter() - t_folder
                results.save_json(self.out / "manifest.json", self.manifest)
        return self.out

    def run_config(self, item, static, compiled, times, show: bool, bar) -> float:
        """Run one configuration's chunks, write its file and manifest entry."""
        import jax
        from tqdm.auto import tqdm

        from jcps import runner

        method, ue, name, digest, path = item
        t0, t1, t_compile = times
        lay = self.lay
        bar.set_postfix_str(f"{name}: {lay.batch} runs x {static.n_episodes} episodes")
        # The configuration's own bar: one step per chunk of runs, with its ETA.
        inner = tqdm(
            self.chunks,
            desc=f"  {name}",
            unit="chunk",
            leave=False,
            disable=not show or lay.n_chunks == 1,
            file=sys.stderr,
        )
        outs = [_fetch(compiled(h, k)) for h, k in inner]
        final_policy, metrics = jax_concat(outs)
        t2 = time.perf_counter()

        def grid_shape(x):
            x = np.asarray(x)[: lay.batch]
            return x.reshape((lay.G, lay.R, *x.shape[1:]))

        arrays = {k: grid_shape(v) for k, v in runner.flat_metrics(metrics).items()}
        arrays |= {
            "W": grid_shape(final_policy.W),
            "Sigma": grid_shape(final_policy.Sigma),
            "episodes": runner.episodes_at(static),
            "config_hash": np.array(digest),
        }
        points = self.exp.grid_points
        arrays |= {k: np.asarray([p[k] for p in points], dtype=float) for k in self.exp.grid}
        n_eps = lay.batch * static.n_episodes
        entry = {
            "method": method,
            "update_every": ue,
            "device": self.devices[0].device_kind,
            "device_count": len(self.devices),
            # where this file was computed (a resumed folder mixes sweeps and hosts)
            "git_commit": self.manifest["git_commit"],
            "host": self.manifest["device"]["host"],
            "cpu": self.manifest["device"]["cpu"],
            "compile_time_s": t_compile,  # its own compilation (in parallel with others)
            "compile_wait_s": t1 - t0,  # what the sweep waited for it
            "run_time_s": t2 - t1,
            "episodes_per_s": n_eps / (t2 - t1),
            "n_runs_total": lay.batch,
            **_memory(compiled, jax.local_devices()[0]),
            "numerics": runner.numerics(static),  # solver versions (methods.*.numerics)
            "switches": switches(self.exp, self.devices[0].platform, method),
            "hash_scheme": 2,
            "config_hash": digest,
        }
        # After the run: the arrays and XLA's memory analysis; with write_time_s (the
        # .npz) most of what the sweep spends between runs (the manifest's write is not
        # timed).
        entry["prepare_time_s"] = time.perf_counter() - t2
        # The file carries its own manifest entry: a kill between the two writes
        # loses nothing but write_time_s (resume takes the entry back from the file).
        arrays["manifest_entry"] = np.array(json.dumps(entry))
        t3 = time.perf_counter()
        if self.writer:
            results.save_npz(path, **arrays)
        # Known only after the file is written: in manifest.json, not in the file's copy.
        entry = entry | {"write_time_s": time.perf_counter() - t3}
        self.manifest["configurations"][name] = entry
        if self.writer:
            results.save_json(self.out / "manifest.json", self.manifest)
        return n_eps / (t2 - t1)

    def write_folder(self, progress: bool) -> None:
        """The test grid, the benchmark's figure data, the manifest and the summary."""
        out, env = self.out, self.env
        results.save_npz(out / "test_contexts.npz", s=env.test_contexts, V=env.test_optimum)
        if env.figure_data is not None:
            for stem, arrays in env.figure_data().items():
                results.save_npz(out / f"{stem}.npz", **arrays)
        results.save_json(out / "manifest.json", self.manifest)
        manifest, runs = results.load_runs(out)
        rows = results.summarise(manifest, runs)
        results.save_csv(out / "summary.csv", rows)
        if progress:
            print_summary(manifest, rows)


def _memory(compiled, device) -> dict:
    """What XLA planned for one chunk (its buffers: arguments, outputs, temporaries),
    and the device's peak bytes in use so far in this process (GPUs only; compiled
    configurations that ran before count too)."""
    out = {}
    try:
        m = compiled.memory_analysis()
        out["memory_planned_bytes"] = int(
            m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
        )
    except Exception:  # not every backend reports it
        pass
    peak = peak_bytes_in_use(device)
    if peak is not None:
        out["peak_bytes_in_use"] = peak
    return out


def peak_bytes_in_use(device) -> int | None:
    """The device's peak bytes in use so far in this process; None where it does not
    report (CPUs; another process's device in multi-process sweeps)."""
    try:
        stats = device.memory_stats() or {}
    except Exception:
        return None
    peak = stats.get("peak_bytes_in_use")
    return None if peak is None else int(peak)


def jax_concat(outs: list):
    """The chunks' (policy, metrics) trees joined along the run axis."""
    import jax

    return jax.tree.map(lambda *x: np.concatenate(x), *outs)


def print_summary(manifest: dict, rows: list[dict]) -> None:
    """The best configuration per method, with quartiles and throughput."""
    traced = [k for k in manifest["config"]["grid"] if k != "update_every"]
    print(
        f"\n{manifest['config']['name']}: best configuration per method (chosen at "
        f"episode {manifest['config']['chosen_at']})"
    )
    head = f"{'method':8} {'update_every':>12} " + " ".join(f"{k:>8}" for k in traced)
    print(head + f" {'median@chosen':>14} {'final q25/median/q75':>26} {'episodes/s':>12}")
    for method in manifest["config"]["methods"]:
        best = [r for r in rows if r["method"] == method and r["best"]]
        if not best:
            continue
        r = best[0]
        conf = manifest["configurations"].get(results.config_file(method, r["update_every"]), {})
        quart = f"{r['final_q25']:.3g}/{r['final_median']:.3g}/{r['final_q75']:.3g}"
        print(
            f"{method:8} {r['update_every']:>12} "
            + " ".join(f"{r[k]:>8.3g}" for k in traced)
            + f" {r['chosen_median']:>14.4g} {quart:>26} {conf.get('episodes_per_s', 0):>12,.0f}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m jcps.sweep",
        description="Run the grid search of an experiment file (vmapped over seeds and "
        "traced hyperparameters, one compilation per shape) and write a results folder.",
    )
    parser.add_argument("experiment", help="the experiment's TOML file")
    parser.add_argument("--profile", help="a [profile.X] table of the file (quick, paper, ...)")
    parser.add_argument("--runs", type=int, help="override [experiment] n_runs")
    parser.add_argument("--episodes", type=int, help="override [experiment] n_episodes")
    parser.add_argument("--chosen-at", type=int, help="override [experiment] chosen_at")
    parser.add_argument("--out", help="results folder (default results/<name>)")
    parser.add_argument("--resume", action="store_true", help="skip finished configurations")
    parser.add_argument(
        "--verify",
        action="store_true",
        help="run nothing: mark each configuration of --out as matching the current "
        "solvers (its config_hash) or stale, in its manifest",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    parser.add_argument(
        "--pubsve-impl",
        choices=("xla", "pallas"),
        help="PUBSVE's SOR implementation (default: the Pallas kernel on GPUs, the XLA "
        "loop elsewhere); recorded in the manifest and the configuration hash",
    )
    parser.add_argument(
        "--distributed",
        action="store_true",
        help="initialise jax.distributed: shard the runs over the devices of several "
        "processes/hosts (under Slurm or Open MPI the arguments below are detected)",
    )
    parser.add_argument("--coordinator", help="host:port of process 0 (with --distributed)")
    parser.add_argument("--num-processes", type=int, help="processes in all (with --distributed)")
    parser.add_argument("--process-id", type=int, help="this process's index (with --distributed)")
    args = parser.parse_args(argv)
    try:
        exp = config.load(
            args.experiment,
            profile=args.profile,
            n_runs=args.runs,
            n_episodes=args.episodes,
            chosen_at=args.chosen_at,
        )
    except config.ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.pubsve_impl:
        exp = exp.with_algorithm(pubsve_impl=args.pubsve_impl)
    out = Path(args.out) if args.out else Path("results") / exp.name
    if args.distributed:
        import jax

        # CPU processes need a collectives backend; GPUs use NCCL regardless.
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(
            coordinator_address=args.coordinator,
            num_processes=args.num_processes,
            process_id=args.process_id,
        )
    if args.verify:
        for name, ok in verify_numerics(exp, out).items():
            print(f"{name}: {'current solvers' if ok else 'STALE (older solvers or settings)'}")
        git = results.load_json(Path(out) / "manifest.json").get("git", {})
        if "recorded" in git:
            print(f"code: clean commit {git['commit'][:10]} ({git['resolved_how']})")
        return 0
    message = f"\ninterrupted: finished configurations are in {out} (--resume)"
    restore = _exit_on_ctrl_c(message)
    try:
        run_experiment(exp, out, resume=args.resume, progress=not args.quiet)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        _interrupted(message)
    finally:
        restore()
    return 0


_INTERRUPTED = threading.Lock()


def _interrupted(message: str):
    # Compilations still running in the pool's threads would keep the process
    # alive until they finish; every finished configuration is already on disk.
    # Once: the watcher and KeyboardInterrupt can both get here.
    with _INTERRUPTED:
        print(message, file=sys.stderr)
        sys.stderr.flush()
        os._exit(130)


def _exit_on_ctrl_c(message: str) -> Callable[[], None]:
    """Ctrl-C ends the sweep at once, also while the main thread waits inside XLA (a
    run's chunk, a compilation), where Python's KeyboardInterrupt waits until the call
    returns: the C-level signal handler writes to a wake-up pipe, and a thread that
    reads it exits the process (130). Returns what undoes it (the earlier wake-up fd
    back, the pipe closed, the thread ended). Main thread only; elsewhere, or where
    the platform has no such pipe, a no-op."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        old = signal.set_wakeup_fd(w)
    except ValueError:  # e.g. Windows, which wants a socket
        os.close(r)
        os.close(w)
        return lambda: None

    def watch():
        while data := os.read(r, 64):  # empty: the pipe was closed, stop watching
            if signal.SIGINT in data:
                _interrupted(message)
        os.close(r)

    threading.Thread(target=watch, name="ctrl-c", daemon=True).start()

    def restore():
        signal.set_wakeup_fd(old)
        os.close(w)

    return restore


if __name__ == "__main__":
    sys.exit(main())
