"""How aC-REPS's cost grows with the work: ``python -m benchmarks.scaling``.

Two measurements on the contextual Rastrigin (aC-REPS, update every 200, N_upd = 200,
float32), written as JSON and drawn as one figure:

- **batch**: time per episode against the number of runs vmapped in one jitted run
  (one compilation per batch size; the median of three calls after a warm-up). Flat
  once the device is full.
- **history**: the time of one update against the number of episodes in the history,
  for a fixed batch of runs. The steps of the batched engine (``runner.sample_batch``,
  ``runner.learn``) are jitted once and called update by update from Python, so each update is timed
  on its own; the history buffer has the run's full length from the start, and the
  SVR subsample (≤ 5000 rows) and the PUBSVE buffer (64 support vectors) cap what
  grows. Peak device memory is read after each update where the device reports it,
  and three solver counts, the largest over the batch (C-REPS's dual iterations,
  PUBSVE's full sweeps, and its support vectors, which bound the active-set sweeps'
  length up to ``active_size``; the active-set sweeps themselves are not recorded).

The machine is noisy: compare numbers from one call only, and name the card.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.run import (
    add_pubsve_impl_flag,
    bench_jcps,
    bench_static,
    provenance,
    pubsve_impl,
    set_pubsve_impl,
)
from jcps import envs
from jcps.core import episodes
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema
from jcps.experiment.sweep import peak_bytes_in_use

UPDATE_EVERY = 200
# Per update, the largest over the batch of three solver counts (keys of a history row).
LOOPS = {
    "dual_iters_max": "C-REPS dual iterations",
    "pubsve_sweeps_max": "PUBSVE full sweeps",
    "pubsve_n_sv_max": "PUBSVE support vectors",
}


def _static(n_episodes: int) -> schema.Static:
    return bench_static(
        FeatureSpec("quadratic", 1),
        n_updates=runner.n_updates_for(n_episodes, UPDATE_EVERY),
        update_every=UPDATE_EVERY,
        method="acreps",
    )


def _peak_bytes() -> int | None:
    return peak_bytes_in_use(jax.devices()[0])


def batch_scaling(sizes: list[int], n_episodes: int) -> list[dict]:
    """Seconds per episode of whole jitted runs, by the number of runs in the batch
    (``benchmarks.run.bench_jcps``: the median of three calls after a warm-up)."""
    rows = []
    for n_runs in sizes:
        row = bench_jcps(n_runs, n_episodes, UPDATE_EVERY, "acreps")
        row |= dict(us_per_episode=1e6 / row["episodes_per_s"], peak_bytes=_peak_bytes())
        rows.append(row)
        print(
            f"batch {n_runs:5d} runs: {row['us_per_episode']:8.3f} µs/episode, "
            f"{row['seconds']:7.2f} s, compile {row['compile_s']:5.1f} s",
            flush=True,
        )
    return rows


def history_scaling(n_runs: int, n_episodes: int) -> list[dict]:
    """Seconds of each update of ``n_runs`` vmapped runs as the history grows."""
    env = envs.make("rastrigin")
    static = _static(n_episodes)
    task = episodes.task_of(env, jnp.result_type(float))
    hyper = schema.make_hyper(epsilon=1.0, ridge=1e-10)

    def one_update(state, key_update):
        u, theta, key_select = runner.sample_batch(static, task, state, key_update)
        r = jax.vmap(env.reward_fn)(episodes.raw(task, u), theta)
        state, stats = runner.learn(static, task, hyper, state, u, theta, r, None, key_select)
        # Per run; their largest over the batch is what the vmapped loops run for.
        counts = {
            "dual_iters_max": stats["method"].dual_iters,
            "pubsve_sweeps_max": stats["upper"].pubsve_sweeps,
            "pubsve_n_sv_max": stats["upper"].pubsve_n_sv,
        }
        return state, (stats["mean_reward"], counts)

    init = jax.jit(jax.vmap(lambda k: runner.init(static, task, hyper, k)))
    state, update_keys = init(jax.random.split(jax.random.key(0), n_runs))
    step = jax.jit(jax.vmap(one_update), donate_argnums=0)
    t0 = time.perf_counter()
    compiled = step.lower(state, update_keys[:, 0]).compile()
    t_compile = time.perf_counter() - t0
    rows = []
    for i in range(static.n_updates):
        t0 = time.perf_counter()
        state, (reward, counts) = compiled(state, update_keys[:, i])
        jax.block_until_ready((reward, counts))
        dt = time.perf_counter() - t0
        rows.append(
            dict(
                update=i + 1,
                history=(i + 1) * UPDATE_EVERY,
                seconds=dt,
                us_per_episode=1e6 * dt / (n_runs * UPDATE_EVERY),
                peak_bytes=_peak_bytes(),
            )
            | {k: int(np.max(counts[k])) for k in LOOPS}
        )
    times = np.array([r["seconds"] for r in rows[1:]])
    # A bare correlation: every count grows with the history, so it is no cause.
    for k in LOOPS if len(times) > 1 else ():
        counts = np.array([r[k] for r in rows[1:]], float)
        corr = np.corrcoef(counts, times)[0, 1] if np.ptp(counts) > 0 else float("nan")
        print(f"  {k}: {counts.min():.0f}-{counts.max():.0f}, correlation with time {corr:+.2f}")
    first = rows[0]["seconds"]
    print(
        f"history ({n_runs} runs): compile {t_compile:.1f} s; update 1 {1e3 * first:.1f} ms, "
        f"median {1e3 * np.median([r['seconds'] for r in rows[1:]]):.1f} ms, "
        f"last {1e3 * rows[-1]['seconds']:.1f} ms",
        flush=True,
    )
    return rows


def draw(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hist = data["history"]
    loops = [k for k in LOOPS if k in hist[0]]
    ncols = 3 if loops else 2
    fig, axes = plt.subplots(1, ncols, figsize=(4.5 * ncols, 3.4), constrained_layout=True)
    a, b = axes[:2]
    batch = data["batch"]
    a.loglog([r["runs"] for r in batch], [r["us_per_episode"] for r in batch], "o-")
    a.set_xlabel("runs in the batch")
    a.set_ylabel("µs per episode")
    a.set_title(f"whole runs of {data['n_episodes']} episodes")
    b.plot([r["history"] for r in hist][1:], [r["us_per_episode"] for r in hist][1:], ".-")
    b.set_xlabel("episodes in the history")
    b.set_ylabel("µs per episode of the update")
    b.set_title(f"update by update, {data['history_runs']} runs")
    b.set_ylim(bottom=0)
    if all(r["peak_bytes"] for r in hist):
        c = b.twinx()
        c.plot([r["history"] for r in hist], [r["peak_bytes"] / 2**30 for r in hist], "C1:")
        c.set_ylabel("peak device memory (GiB, dotted)", color="C1")
        c.set_ylim(bottom=0)
    if loops:
        for k in loops:
            axes[2].plot([r["history"] for r in hist], [r[k] for r in hist], ".-", label=LOOPS[k])
        axes[2].set_xlabel("episodes in the history")
        axes[2].set_ylabel("largest over the batch")
        axes[2].set_title("solver counts, largest over the batch")
        axes[2].set_ylim(bottom=0)
        axes[2].legend(fontsize=8)
    impl = data.get("pubsve_impl", "unrecorded")
    git = data.get("git", {})
    commit = str(git.get("commit", "unrecorded"))[:7] + (" (dirty)" if git.get("dirty") else "")
    fig.suptitle(
        f"aC-REPS on the contextual Rastrigin, {data['device']}, PUBSVE: {impl}, commit {commit}",
        fontsize=10,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    fig.savefig(path.with_suffix(".pdf"))
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.scaling", description=__doc__)
    parser.add_argument("--runs", type=int, nargs="+", default=[1, 10, 50, 250, 750, 1500])
    parser.add_argument("--episodes", type=int, default=2000, help="episodes a run (batch)")
    parser.add_argument("--history-runs", type=int, default=250)
    parser.add_argument("--history-episodes", type=int, default=10000)
    parser.add_argument("--out", default="results/bench/scaling", help="path stem")
    add_pubsve_impl_flag(parser)
    args = parser.parse_args(argv)
    set_pubsve_impl(args)
    device = jax.devices()[0]
    name = f"{device.platform} ({device.device_kind})"
    print(f"device: {name}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    data = dict(
        device=name,
        pubsve_impl=pubsve_impl(),
        n_episodes=args.episodes,
        history_runs=args.history_runs,
        **provenance(),
    )
    with jax.default_matmul_precision("highest"):
        data["batch"] = batch_scaling(args.runs, args.episodes)
        out.with_suffix(".json").write_text(json.dumps(data, indent=2))  # kept if cut off
        data["history"] = history_scaling(args.history_runs, args.history_episodes)
    out.with_suffix(".json").write_text(json.dumps(data, indent=2))
    draw(data, out.with_suffix(".png"))
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
