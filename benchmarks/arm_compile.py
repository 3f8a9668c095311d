"""Where an arm configuration's time goes on a GPU: trace, lower, compile, run, load.

``python -m benchmarks.arm_compile --out arm_compile.json [--variants A B ...]``

Each variant (a set of ``XLA_FLAGS``) runs in its own process with its own empty
compilation cache, so every compile is cold and no variant sees another's flags. In
each, the paper profile's arm configuration (C-REPS, update every 50, one chunk of
150 runs) is traced, lowered and compiled (each timed), run twice, and its
executable serialized (``jax.experimental.serialize_executable``); a second process
loads that executable without tracing and checks that its arrays are the same. The
bare MJX rollout (``jcps.envs.arm.release_state`` vmapped) is timed at several
batch sizes: the fixed cost of one call and the cost of a throw.

The JSON holds the code, packages and processor of the run (``provenance``) and one
record per process (``records``: its device, JAX version and times).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BASE = "--xla_gpu_autotune_level=0"
VARIANTS = {
    "A": BASE,  # what benchmarks/device.sh sets
    "B": BASE
    + " --xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL"
    + " --xla_gpu_graph_min_graph_size=1",
    "C": BASE + " --xla_gpu_enable_command_buffer=",
}
ROLLOUT_BATCHES = tuple(
    int(n) for n in os.environ.get("ARM_COMPILE_BATCHES", "1024,4096,25650,65536").split(",")
)


def _program(method: str, update_every: int):
    """The sweep's own program for one arm configuration (``jcps.experiment.compiling``)
    and its first chunk's inputs."""
    import jax

    from jcps.engine import schema
    from jcps.experiment import compiling, config, hashing

    # ARM_COMPILE_EPISODES, _RUNS, _BATCHES: a smaller run, to try this script on a CPU.
    episodes = int(os.environ.get("ARM_COMPILE_EPISODES", 0)) or None
    exp = config.load(
        Path("experiments/arm.toml"),
        profile="paper",
        n_episodes=episodes,
        chosen_at=episodes,
    )
    sw = hashing.switches(exp, jax.default_backend()) | {"simulator": "mjx"}
    env = compiling.make_env(exp, sw)
    static = exp.static(method, update_every, sw)
    B = int(os.environ.get("ARM_COMPILE_RUNS", 0)) or min(
        exp.max_batch, exp.n_runs * len(exp.grid_points)
    )
    hyper = jax.tree.map(
        lambda x: jax.numpy.full((B,), x, "float32"), schema.make_hyper(epsilon=1.0)
    )
    keys = jax.random.key_data(jax.random.split(jax.random.key(0), B))
    return jax.jit(compiling.program(exp, env, static, None, None, 1)), (hyper, keys)


def _timed(f, *args):
    import jax

    t = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    return out, time.perf_counter() - t


def child(variant: str, exe_path: Path) -> dict:
    """Run in the variant's process: every timing of the module text."""
    t0 = time.perf_counter()
    import jax
    import numpy as np

    from jcps.envs import arm

    rec = {"variant": variant, "xla_flags": os.environ.get("XLA_FLAGS", "")}
    rec["device"] = jax.devices()[0].device_kind
    rec["jax"] = jax.__version__
    program, args = _program("creps", 50)
    rec["set_up_s"] = time.perf_counter() - t0
    t = time.perf_counter()
    traced = program.trace(*args)
    rec["trace_s"] = time.perf_counter() - t
    t = time.perf_counter()
    lowered = traced.lower()
    rec["lower_s"] = time.perf_counter() - t
    t = time.perf_counter()
    compiled = lowered.compile()
    rec["compile_s"] = time.perf_counter() - t
    out, rec["run1_s"] = _timed(compiled, *args)
    _, rec["run2_s"] = _timed(compiled, *args)
    rec["final_error_median"] = float(np.median(np.asarray(out[1].test_error)[:, -1]))
    try:
        from jax.experimental import serialize_executable as se

        t = time.perf_counter()
        blob = pickle.dumps(se.serialize(compiled))
        rec["serialize_s"] = time.perf_counter() - t
        rec["serialized_bytes"] = len(blob)
        exe_path.write_bytes(blob)
        np.save(exe_path.with_suffix(".npy"), np.asarray(out[1].test_error))
    except Exception as err:
        rec["serialize_error"] = repr(err)[:300]

    release = jax.jit(jax.vmap(arm.release_state))
    w0 = arm.initial_weights().astype("float32")
    rollout = {}
    for n in ROLLOUT_BATCHES:
        w = jax.numpy.asarray(
            w0 + 5.0 * np.random.default_rng(n).standard_normal((n, w0.size)), "float32"
        )
        t = time.perf_counter()
        c = release.lower(w).compile()
        compile_s = time.perf_counter() - t
        _timed(c, w)
        times = [_timed(c, w)[1] for _ in range(5)]
        rollout[str(n)] = {"compile_s": compile_s, "run_s_min": min(times)}
    rec["rollout"] = rollout
    return rec


def load_child(variant: str, exe_path: Path) -> dict:
    """Load the serialized executable in a fresh process: no trace, no compile."""
    t0 = time.perf_counter()
    import numpy as np
    from jax.experimental import serialize_executable as se

    program, args = _program("creps", 50)  # the inputs only; nothing is traced
    rec = {"variant": variant + "-load", "set_up_s": time.perf_counter() - t0}
    t = time.perf_counter()
    loaded = se.deserialize_and_load(*pickle.loads(exe_path.read_bytes()))
    rec["load_s"] = time.perf_counter() - t
    out, rec["run1_s"] = _timed(loaded, *args)
    same = np.array_equal(np.asarray(out[1].test_error), np.load(exe_path.with_suffix(".npy")))
    rec["same_arrays"] = bool(same)
    del program
    return rec


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.arm_compile")
    parser.add_argument("--out", default="arm_compile.json")
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS))
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--load", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--exe", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        fn = load_child if args.load else child
        print("RESULT " + json.dumps(fn(args.child, Path(args.exe))), flush=True)
        return 0
    from jcps.experiment import provenance  # plain Python: no JAX in this process

    # The code, packages and host; each record names its device (the children's JAX).
    made_by = {
        "git": provenance.git_provenance(),
        "versions": provenance.package_versions(),
        "cpu": provenance.host_cpu(),
    }
    records = []
    work = Path(tempfile.mkdtemp(prefix="arm_compile_"))
    for v in args.variants:
        exe = work / f"{v}.exe"
        for load in (False, True):
            if load and not exe.exists():
                continue
            env = os.environ | {
                "XLA_FLAGS": VARIANTS[v],
                "JAX_COMPILATION_CACHE_DIR": str(work / f"cache_{v}"),
            }
            cmd = [sys.executable, "-m", "benchmarks.arm_compile", "--child", v, "--exe", str(exe)]
            proc = subprocess.run(
                cmd + (["--load"] if load else []), env=env, capture_output=True, text=True
            )
            lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
            rec = json.loads(lines[-1][7:]) if lines else {"variant": v, "load": load}
            if proc.returncode:
                rec["returncode"] = proc.returncode
                rec["stderr_tail"] = proc.stderr[-1500:]
            print(json.dumps(rec), flush=True)
            records.append(rec)
            Path(args.out).write_text(
                json.dumps({"provenance": made_by, "records": records}, indent=1)
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
