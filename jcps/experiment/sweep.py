"""Grid sweeps: ``python -m jcps.sweep EXPERIMENT.toml [options]``.

For each method and each ``update_every`` (what changes shapes: one compilation
each) the sweep runs one jitted, vmapped ``run`` over every (grid point, seed)
pair at once. Seeds are ``split(key(seed), n_runs)`` at every grid point: common
random numbers, so configurations are compared on the same randomness. The batch
of runs is sharded over all local devices (``jax.sharding``). Results go to one
folder (see ``jcps.experiment.results``), written atomically; ``--resume`` skips finished
configurations: those whose stored configuration hash is current
(``jcps.experiment.hashing``). The manifest records the code, packages and host
(``jcps.experiment.provenance``).

Nothing is allocated or compiled before the experiment is checked: its keys and sizes
(``jcps.experiment.config``, the planned memory against the host's and, once JAX has
started, against a GPU's own), the results folder (writable; no folder where a results
file goes; an earlier manifest that is a results manifest). The command line prints
each refusal as one ``error:`` line and exits 2; ``--set section.key=value`` and
``--seed`` override the file (``--help``).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jcps.experiment import compiling, config, results, sweep_cli
from jcps.experiment import live as live_stream

# What a sweep records and resumes by (the code, the machine, the configuration hash)
# lived here: still importable from here, for the scripts and tests that use them.
from jcps.experiment.hashing import (  # noqa: F401  (re-exported)
    _config_hash,
    config_hash,
    hash_status,
    switches,
    verify_numerics,
)
from jcps.experiment.provenance import (  # noqa: F401  (re-exported)
    configuration_code,
    device_record,
    git_commit,
    git_provenance,
    host_cpu,
    package_versions,
    resolve_commit,
    resolved_git,
)


def compile_workers(n_configs: int) -> int:
    """Threads that compile configurations ahead, at most one per configuration: all
    cores but one where the runs compute on an accelerator (the CPU has nothing else
    to do; on one H100 host, 8 threads left the arm's six MJX compilations queued
    behind the Rastrigin's and the catapult's), half the cores where they compute on
    the CPU (which compiles and runs at once)."""
    import jax

    cores = os.cpu_count() or 2
    free = cores - 1 if jax.default_backend() != "cpu" else cores // 2
    return max(1, min(n_configs, free))


def check_writable(out: Path) -> None:
    """Create ``out`` and write a probe file there, or raise ValueError naming it (before
    anything is compiled: a sweep must not find this out after its first result)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        results.atomic_write_bytes(out / ".write-probe", b"")
        (out / ".write-probe").unlink()
    except OSError as err:
        raise ValueError(f"results folder {out} is not writable: {err}") from None


def check_outputs(exp: config.Experiment, out: Path) -> None:
    """Raise ValueError naming the first file the sweep will write into ``out`` (a
    configuration's ``.npz``, the manifest, the test grid, the summary) that exists
    as something other than a file (a folder): before anything is compiled, not when
    its results are written."""
    written = [results.config_file(m, ue) for m in exp.methods for ue in exp.update_every]
    for name in [*written, "manifest.json", "test_contexts.npz", "summary.csv"]:
        path = out / name
        if path.exists() and not path.is_file():
            kind = "a directory" if path.is_dir() else "not a regular file"
            raise ValueError(
                f"{path} is {kind}, where the sweep writes a results file: move it away, "
                "or choose another --out"
            )


def device_memory_limit(device) -> int | None:
    """The bytes a device gives this process (a GPU's ``bytes_limit``); None where it
    does not say (CPUs: their runs use the host's memory)."""
    try:
        stats = device.memory_stats() or {}
    except Exception:  # not every backend reports
        return None
    limit = stats.get("bytes_limit")
    return None if limit is None else int(limit)


def run_experiment(
    exp: config.Experiment,
    out: str | Path,
    resume: bool = False,
    progress: bool = True,
    live: bool = False,
) -> Path:
    """Run every configuration of ``exp`` and write the results folder ``out``
    (``live``: also the per-update stream ``out/live.jsonl``, ``jcps.experiment.live``).

    Returns:
        The results folder.
    """
    return start_experiment(exp, out, resume, live=live)(progress)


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

    from jcps.engine import schema

    dtype = np.dtype(exp.dtype)
    points = exp.grid_points
    flat = {
        name: np.asarray([p.get(name, exp.hyper.get(name, default)) for p in points], dtype)[
            lay.point_of
        ]
        for name, default in schema.flat_hyper(schema.make_hyper()).items()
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

    from jcps.core.pubsve import sor_native

    git = git_provenance()
    return {
        "config": exp.resolved(),
        "git_commit": git_commit(git),
        "git": git,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        # PUBSVE's "xla" loop as jcps.core.pubsve.sor_native's kernel (provenance: the same arrays)
        "pubsve_native": sor_native.enabled(),
        "versions": package_versions(),
        "device": device_record(devices, processes=jax.process_count()),
        "switches": sw,  # the numerical switches this sweep resolved (hashing.switches)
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
    _check_manifest(earlier, path)
    if earlier:
        manifest["configurations"] = earlier.get("configurations", {})
        if "last_sweep" in earlier:  # kept until a sweep here runs something
            manifest["last_sweep"] = earlier["last_sweep"]
        for entry in manifest["configurations"].values():  # written before it was recorded
            entry.setdefault("device", earlier.get("device", {}).get("kind", "unknown"))
    return earlier


def _check_manifest(earlier, path: Path) -> None:
    """An earlier manifest is a JSON object whose ``configurations`` map file names to
    objects; anything else (valid JSON of another shape) raises ValueError naming it:
    a file that is no manifest of this sweep is not overwritten."""
    entries = earlier.get("configurations", {}) if isinstance(earlier, dict) else None
    what = None
    if not isinstance(earlier, dict):
        what = f"a JSON {type(earlier).__name__}, not an object"
    elif not isinstance(entries, dict):
        what = f"its 'configurations' is a {type(entries).__name__}, not an object"
    elif not all(isinstance(e, dict) for e in entries.values()):
        what = "an entry of its 'configurations' is not an object"
    elif not isinstance(earlier.get("device", {}), dict):
        what = "its 'device' is not an object"
    if what:
        raise ValueError(
            f"{path} is no results manifest ({what}): move it away, or choose another --out"
        )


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


def _compiler(exp, env, sw: dict, first_chunk, mesh, n_dev: int, stream) -> Callable:
    """``compile_config(method, ue, name) -> (static, compiled, seconds)`` (thread-safe);
    with a ``live.Stream``, the runs hand every step's statistics to it. On
    accelerators each configuration compiles in a worker process
    (``jcps.experiment.compiling``), else in the calling thread."""
    import jax

    in_workers = compiling.use_processes(jax.default_backend(), n_dev, stream is not None)

    def compile_config(method, ue, name):
        static = exp.static(method, ue, sw)
        done = compiling.compile_in_worker(exp, method, ue, sw, first_chunk) if in_workers else None
        if done is not None:
            compiled, seconds = done
        else:
            tap = stream.tap_for(name) if stream is not None else None
            compiled, seconds = compiling.compile_here(
                exp, env, static, tap, first_chunk, mesh, n_dev
            )
        return static, compiled, seconds

    return compile_config


def _warn_cpu_devices(platform: str, n_local: int) -> None:
    if platform == "cpu" and n_local > 1:
        import jaxlib

        warnings.warn(
            f"{n_local} CPU devices in this process (--xla_force_host_platform_device_count?): "
            "with jaxlib 0.10.2 the runs' bench-sized programs were seen to hang when they "
            "ran on two CPU devices at once, and so does a tiny sweep over 4 with the "
            "default value_features (batched LAPACK calls wait for one shared thread pool; "
            "docs/decisions.md, 'Speed'; other versions untried, this is "
            f"{jaxlib.__version__}); one CPU device is the safe setting",
            stacklevel=3,
        )


def start_experiment(
    exp: config.Experiment,
    out: str | Path,
    resume: bool = False,
    pool: ThreadPoolExecutor | None = None,
    live: bool = False,
) -> Callable[..., Path]:
    """Set up ``exp`` and submit its compilations to ``pool``; run nothing yet.

    Returns ``finish(progress=True)``, which runs the configurations as their
    compilations complete, writes the results folder and returns it. Starting
    several experiments before finishing the first overlaps the later ones'
    compilation with the earlier ones' runs (``jcps.paper.reproduce`` does); results do
    not depend on it. Without a pool the experiment gets its own.
    """
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    out = Path(out)
    if jax.process_index() == 0:  # one process writes (several may share the folder)
        check_writable(out)
        check_outputs(exp, out)
        for stale in out.glob(".*.tmp"):  # a write cut short by a kill: never a result
            stale.unlink(missing_ok=True)
    else:
        out.mkdir(parents=True, exist_ok=True)
    backend = jax.default_backend()
    sw = switches(exp, backend)
    env = compiling.make_env(exp, sw)
    devices = jax.devices()
    n_dev = len(devices)
    n_local = len(jax.local_devices())  # one CPU device per process (distributed) is fine
    _warn_cpu_devices(devices[0].platform, n_local)
    # The planned memory against the device's own (a GPU's; a CPU's runs share the
    # host's memory: all of a call's runs count there), before anything is allocated.
    limit = device_memory_limit(devices[0])
    config.check_memory(exp, n_devices=n_dev if limit else 1, device_limit=limit)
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
    stream = None
    if live and live_stream.warn_multidevice(n_dev) and jax.process_index() == 0:
        stream = live_stream.Stream(out, exp.grid_points, lay.R, fresh=not resume)
    # The figure data (small jitted programs) first: behind the compilations, in the
    # main thread, they waited for the compile threads (30 s of a GPU reproduction).
    figure_data = pool.submit(env.figure_data) if env.figure_data is not None else None
    compile_config = _compiler(exp, env, sw, chunks[0], mesh, n_dev, stream)
    futures = [pool.submit(compile_config, m, ue, name) for m, ue, name, *_ in todo]
    parts = (manifest, todo, futures, chunks, lay, devices, n_skipped, stream, figure_data)
    sweep = _Sweep(exp, env, out, *parts)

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
    stream: Any  # live.Stream or None
    figure_data: Any  # a Future of env.figure_data() or None

    @property
    def writer(self) -> bool:
        import jax

        return jax.process_index() == 0  # one process writes; all compute

    def finish(self, progress: bool) -> Path:
        """Run every compiled configuration as it comes, write it, then the folder."""
        from tqdm.auto import tqdm

        t_sweep = time.perf_counter()
        show = progress and self.writer
        if show and not self.todo:
            # Nothing left to run (a finished sweep resumed): one line. A bar would print
            # its full state twice, when it opens and when it closes.
            print(
                f"{self.exp.name}: {self.n_skipped}/{self.n_skipped} configurations "
                f"already in {self.out} (resumed)",
                file=sys.stderr,
            )
        bar = tqdm(
            total=len(self.todo) + self.n_skipped,
            initial=self.n_skipped,
            desc=self.exp.name,
            unit="config",
            disable=not show or not self.todo,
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

        from jcps.engine import runner

        method, ue, name, digest, path = item
        t0, t1, t_compile = times
        lay = self.lay
        bar.set_postfix_str(f"{name}: {lay.batch} runs x {static.n_episodes} episodes")
        # The configuration's own bar: one step per chunk of runs, with its ETA.
        outs = self._run_chunks(name, method, ue, static, compiled, show)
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
            "solver_code": configuration_code(static),  # digests of its solvers' code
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

    def _run_chunks(self, name, method, ue, static, compiled, show: bool) -> list:
        """The configuration's device calls, one per chunk of runs, with a bar per
        chunk, or per update where the live stream reports the steps."""
        from tqdm.auto import tqdm

        lay, stream = self.lay, self.stream
        steps = static.n_updates + 1
        bar = tqdm(
            total=lay.n_chunks * (steps if stream else 1),
            desc=f"  {name}",
            unit="update" if stream else "chunk",
            leave=False,
            disable=not show or (lay.n_chunks == 1 and stream is None),
            file=sys.stderr,
        )
        outs = []
        for i, (h, k) in enumerate(self.chunks):
            if stream is not None:
                stream.begin(
                    name,
                    method,
                    ue,
                    static.n_updates,
                    i * lay.chunk,
                    lay.batch,
                    bar if show else None,
                )
            outs.append(_fetch(compiled(h, k)))
            if stream is None:
                bar.update()
        bar.close()
        return outs

    def write_folder(self, progress: bool) -> None:
        """The test grid, the benchmark's figure data, the manifest and the summary."""
        out, env = self.out, self.env
        results.save_npz(out / "test_contexts.npz", s=env.test_contexts, V=env.test_optimum)
        if self.figure_data is not None:
            for stem, arrays in self.figure_data.result().items():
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


def _load(args) -> config.Experiment:
    """The experiment of the command line: the file, its profile, --set and the flags."""
    sets = dict(config.parse_assignment(text) for text in args.sets)
    exp = config.load(
        args.experiment,
        profile=args.profile,
        sets=sets,
        n_runs=args.runs,
        n_episodes=args.episodes,
        chosen_at=args.chosen_at,
        seed=args.seed,
    )
    return exp.with_algorithm(pubsve_impl=args.pubsve_impl) if args.pubsve_impl else exp


def _verify(exp: config.Experiment, out: Path) -> int:
    """--verify: each configuration of ``out`` current or stale (1 line each)."""
    path = out / "manifest.json"
    if not path.is_file():
        print(f"error: {path} is not there: nothing to verify", file=sys.stderr)
        return 2
    try:
        _check_manifest(results.load_json(path), path)
        found = verify_numerics(exp, out)
    except (OSError, ValueError) as err:  # the manifest's or a configuration file's
        print(f"error: {err}", file=sys.stderr)
        return 2
    for name, ok in found.items():
        print(f"{name}: {'current solvers' if ok else 'STALE (older solvers or settings)'}")
    git = results.load_json(path).get("git", {})
    if "recorded" in git:
        print(f"code: clean commit {git['commit'][:10]} ({git['resolved_how']})")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = sweep_cli.parser().parse_args(argv)
    try:
        exp = _load(args)
    except config.ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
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
        return _verify(exp, out)
    message = f"\ninterrupted: finished configurations are in {out} (--resume)"
    restore = _exit_on_ctrl_c(message)
    try:
        run_experiment(exp, out, resume=args.resume, progress=not args.quiet, live=args.live)
    except (ValueError, OSError) as err:  # ConfigError included: the device's memory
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
