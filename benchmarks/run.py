"""``make bench``: jcps against the NumPy/SciPy reference loop, measured in one run.

Prints a table of episodes per second and the ratio. The machine is noisy, so
only the ratio of two numbers measured side by side here means anything;
absolute times count only on a named GPU.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

from benchmarks import reference
from jcps import envs
from jcps.core import kernels, pubsve
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema


def _reference_call(n_episodes: int, update_every: int, method: str, env_name: str):
    """(a) One episode at a time in NumPy/SciPy/scikit-learn, one run (the authors' style),
    on the Rastrigin or the catapult (a NumPy reward and Nyström features, as jcps's),
    from seed 0, as a callable, after one untimed run: a first run also times
    scikit-learn's import (the aC-REPS loop imports it on its first call)."""
    loop = {
        "creps": reference.creps_loop,
        "acreps": reference.acreps_loop,
        "ccmaes": reference.ccmaes_loop,
    }[method]
    if env_name == "rastrigin":
        env = envs.make("rastrigin")
        task = dict(reward=lambda s, a: reference.rastrigin_reward(env.params, np.array([s]), a))
    else:  # the catapult's boxes, initial mean and features (_jcps_call's)
        task = dict(
            reward=lambda s, a: reference.catapult_reward(np.array([s]), a),
            context_box=(2.0, 10.0),
            action_box=(np.array([0.0, 5.0]), np.array([np.pi / 2, 10.0])),
            features=reference.nystroem_features(10, 10.0),
            initial_mean=(np.pi / 4, 7.5),
        )

    def call():
        rng = np.random.default_rng(0)
        loop(n_episodes=n_episodes, update_every=update_every, epsilon=1.0, rng=rng, **task)

    call()  # the warm-up
    return call


def _timed(call) -> float:
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def _rate(runs: int, episodes: int, times: list[float], **extra) -> dict:
    dt = float(np.median(times))
    return {
        "runs": runs,
        "episodes": episodes,
        "seconds": dt,
        "all_seconds": times,
        "episodes_per_s": episodes / dt,
        **extra,
    }


# PUBSVE's implementation in every benchmark: None picks the backend's, as the sweeps do
# (the Pallas kernel on GPUs, the XLA loop elsewhere). The benchmarks' ``--pubsve-impl``
# sets it (benchmarks/device.sh passes "xla" where the Pallas probe failed).
PUBSVE_IMPL: str | None = None


def pubsve_impl() -> str:
    return PUBSVE_IMPL or pubsve.default_impl(jax.default_backend())


def add_pubsve_impl_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--pubsve-impl",
        choices=("xla", "pallas"),
        default=None,
        help="PUBSVE's implementation (default: the Pallas kernel on GPUs, else the XLA loop)",
    )


def set_pubsve_impl(args: argparse.Namespace) -> None:
    global PUBSVE_IMPL
    PUBSVE_IMPL = args.pubsve_impl


def provenance() -> dict:
    """What a benchmark's numbers come from, stored with them: the code (commit, and
    whether files outside ``results/`` differed from it), the host and its processor,
    the packages and the solvers' versions."""
    from jcps.core import reps_dual as creps
    from jcps.core import svr
    from jcps.core.pubsve import sor_native
    from jcps.experiment import sweep

    return {
        "git": sweep.git_provenance(),
        "host": platform.node(),
        "cpu": sweep.host_cpu(),  # the host name is the same "vm" on every machine here
        "versions": sweep.package_versions(),
        "solvers": {"creps": creps.VERSION, "pubsve": pubsve.VERSION, "svr": svr.VERSION},
        # whether PUBSVE's "xla" loop ran as jcps.core.pubsve.sor_native's kernel (the same λ)
        "pubsve_native": sor_native.enabled(),
    }


def bench_static(spec: FeatureSpec, **settings) -> schema.Static:
    """``schema.make_static`` with PUBSVE's implementation from ``pubsve_impl()``:
    ``make_static``'s own default is the XLA loop everywhere, which on a GPU costs ~40x
    the Pallas kernel per fit."""
    settings.setdefault("pubsve_impl", pubsve_impl())
    return schema.make_static(spec, **settings)


def bench_jcps(
    n_runs: int,
    n_episodes: int,
    update_every: int,
    method: str = "creps",
    env_name: str = "rastrigin",
    context_selection: str = "uniform",
) -> dict:
    """(b) jcps: n_runs seeds vmapped in one jitted run, the median of three calls."""
    call, total, t_compile = _jcps_call(
        n_runs, n_episodes, update_every, method, env_name, context_selection
    )
    return _rate(n_runs, total, [_timed(call) for _ in range(3)], compile_s=t_compile)


def _jcps_call(
    n_runs: int,
    n_episodes: int,
    update_every: int,
    method: str = "creps",
    env_name: str = "rastrigin",
    context_selection: str = "uniform",
    value_features: str | None = None,
):
    """The compiled, warmed-up run as a callable; its episodes and compile time.
    ``value_features``: the C-REPS dual's value baseline (None: jcps's default)."""
    env = envs.make(env_name)
    spec = (
        FeatureSpec("quadratic", 1)
        if env_name == "rastrigin"
        else FeatureSpec("nystroem", 1, n_components=10, gamma=10.0)
    )
    static = bench_static(
        spec,
        n_updates=runner.n_updates_for(n_episodes, update_every),
        update_every=update_every,
        method=method,
        context_selection=context_selection,
        **({} if value_features is None else {"value_features": value_features}),
    )
    run = jax.jit(jax.vmap(runner.make_run(static, env), in_axes=(None, 0)))
    keys = jax.random.split(jax.random.key(0), n_runs)
    hyper = schema.make_hyper(epsilon=1.0, ridge=1e-10)
    t0 = time.perf_counter()
    compiled = run.lower(hyper, keys).compile()
    t_compile = time.perf_counter() - t0

    def call():
        jax.block_until_ready(compiled(hyper, keys))

    call()  # the warm-up
    return call, n_runs * static.n_episodes, t_compile


def bench_pair(
    n_runs: int,
    n_episodes: int,
    update_every: int,
    method: str,
    env_name: str = "rastrigin",
    ref_episodes: int = 2000,
    pairs: int = 7,
) -> dict:
    """The reference loop and jcps timed in turn, ``pairs`` times after a warm-up of
    each, the order alternating (reference first in even pairs, jcps first in odd):
    drift slower than one pair then moves both of a pair's times. ``ratio`` is the
    median of the pairs' ratios (seven pairs; five in the runs before 2026-12-23: on
    the shared 2-core machine single pairs of one run spread from 78x to 136x, and
    the median of more pairs moves less with one slow pair); ``load_avg`` is the host's
    1-, 5- and 15-minute load when the row began; ``ratio_of_medians``, the quotient of each side's
    median rate, is the statistic of the runs before 027e920 (each side's calls timed
    apart). Over the four runs at 027e920 the two differed by 2 % (median of the 20
    ratios; 9 % at most), and a pair's two times correlated from −0.82 to +0.83
    (median 0.43): much of the noise here is not shared by the two sides, so pairing
    removes little of it."""
    load = os.getloadavg()
    ref_call = _reference_call(ref_episodes, update_every, method, env_name)
    # Like for like: the reference solves the dual on the policy's features (the
    # paper's value baseline), so jcps's side does too. jcps's default adds Nyström
    # features where the policy's are not (the Rastrigin's quadratic ones): timed
    # beside it as "jcps_default", a ratio of unlike work (docs/performance.md).
    call, total, t_compile = _jcps_call(
        n_runs, n_episodes, update_every, method, env_name, value_features="policy"
    )
    default = None
    if method in ("creps", "acreps") and env_name == "rastrigin":
        default = _jcps_call(n_runs, n_episodes, update_every, method, env_name)[0]
    ref_t, ours_t, default_t = [], [], []
    for i in range(pairs):
        if i % 2:
            ours_t.append(_timed(call))
            ref_t.append(_timed(ref_call))
        else:
            ref_t.append(_timed(ref_call))
            ours_t.append(_timed(call))
        if default is not None:
            default_t.append(_timed(default))
    ratios = [(total / b) / (ref_episodes / a) for a, b in zip(ref_t, ours_t, strict=True)]
    ref, ours = _rate(1, ref_episodes, ref_t), _rate(n_runs, total, ours_t, compile_s=t_compile)
    row = {
        "reference": ref,
        "jcps": ours,
        "value_features": "policy",
        "ratio": float(np.median(ratios)),
        "ratio_of_medians": ours["episodes_per_s"] / ref["episodes_per_s"],
        "pair_ratios": ratios,
        "load_avg": list(load),
    }
    if default is not None:
        row["jcps_default"] = _rate(n_runs, total, default_t, value_features="policy+nystroem")
        row["jcps_default"]["ratio_of_medians"] = (
            row["jcps_default"]["episodes_per_s"] / ref["episodes_per_s"]
        )
    return row


def _pairs_text(row: dict) -> str:
    """A ``bench_pair`` row's pairs and the quotient of its medians, for the table."""
    pairs = ", ".join(f"{x:,.0f}" for x in row["pair_ratios"])
    return (
        f"median of pairs {pairs}; ratio of the medians {row['ratio_of_medians']:,.0f}x; "
        f"load {row['load_avg'][0]:.2f}"
    )


def bench_arm(batches: tuple[int, ...] = (256,)) -> dict:
    """Throws per second: the jitted, vmapped MJX rollout against C MuJoCo on all cores
    (``mujoco.rollout``) on the same model and the same joint targets, at each batch
    size; the top-level numbers are the largest batch's (a paper-scale sweep throws
    25,000-48,000 balls per step). The C simulator's rate does not depend on the batch."""
    import jax.numpy as jnp

    from jcps.envs import arm

    rng = np.random.default_rng(0)
    mjx_fn = jax.jit(jax.vmap(arm.release_state))
    by_batch = []
    for n in batches:
        W = jnp.asarray(arm.initial_weights() + rng.normal(0, 50, (n, 60)), jnp.float32)
        jax.block_until_ready(mjx_fn(W))  # compile
        best = np.inf
        for _ in range(2):
            t0 = time.perf_counter()
            jax.block_until_ready(mjx_fn(W))
            best = min(best, time.perf_counter() - t0)
        by_batch.append(dict(n_throws=n, mjx_throws_per_s=n / best))
    targets = np.asarray(jax.jit(jax.vmap(arm.joint_targets))(W))[:, : arm.RELEASE_STEP + 1]
    arm.release_states_c(targets[:64])  # the worker pool
    t0 = time.perf_counter()
    arm.release_states_c(targets)
    c_rate = len(targets) / (time.perf_counter() - t0)
    top = by_batch[-1]
    return dict(
        **top,
        c_throws_per_s=c_rate,
        ratio=top["mjx_throws_per_s"] / c_rate,
        by_batch=[r | {"ratio": r["mjx_throws_per_s"] / c_rate} for r in by_batch],
    )


def bench_kernels(
    n_runs: int, n_svr: int = 5000, n_iter: int = 50, n_sweeps: int | None = None
) -> dict:
    """One PUBSVE update (64 carried + 200 new samples, the runs' SOR budget: ``n_sweeps``
    full sweeps, default ``PubsveSettings``'s, each after its active-set sweeps) and one
    SVR fit (``n_svr`` points, 1-D, default landmarks, ``n_iter`` ADMM steps), each
    vmapped over ``n_runs`` runs, with the bytes each must move at least."""
    import jax.numpy as jnp

    from jcps.core import pubsve, svr

    key = jax.random.key(0)
    s = jax.random.uniform(key, (n_runs, n_svr, 1))
    y = jnp.sin(6 * s[..., 0]) - 0.3 * jax.random.exponential(key, (n_runs, n_svr))
    mask = jnp.ones((n_runs, n_svr), bool)
    landmarks = kernels.box_grid(svr.default_landmarks(1), 1)
    m = landmarks.shape[0]

    def fit_svr(s, y, mask):
        return svr.fit(s, y, mask, 3.3, 1.0, 0.1, n_iter, None, landmarks)[0].w

    settings = pubsve.PubsveSettings()
    n_sweeps = settings.max_sweeps if n_sweeps is None else n_sweeps
    cap, k = 64, 200
    carried = jax.vmap(lambda s, r: pubsve.fit(s, r, jnp.ones(cap, bool), 100.0, 3.3)[0])(
        s[:, :cap], y[:, :cap]
    )

    def fit_pubsve(impl):
        def fit(up, s_new, r_new):
            model, info = pubsve.incremental_fit(
                up,
                s_new,
                r_new,
                jnp.ones(k, bool),
                100.0,
                3.3,
                1.0,
                0.0,
                n_sweeps,
                impl,
                settings.active_sweeps,
                settings.active_size,
            )
            return model.lam, info.sweeps

        return fit

    # Named, not "auto": a row measures one implementation. "pubsve" is the benchmarks'
    # (the Pallas kernel on a GPU), and the kernel is checked against the loop,
    # "pubsve_xla"; elsewhere only the loop.
    impl = pubsve_impl()
    pubsve_args = (carried, s[:, cap : cap + k], y[:, cap : cap + k])
    cases = [("svr", fit_svr, (s, y, mask)), ("pubsve", fit_pubsve(impl), pubsve_args)]
    if impl == "pallas":
        cases.append(("pubsve_xla", fit_pubsve("xla"), pubsve_args))
    out, results = {}, {}
    for name, fn, args in cases:
        compiled = jax.jit(jax.vmap(fn)).lower(*args).compile()
        results[name] = jax.block_until_ready(compiled(*args))
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*args))
            times.append(time.perf_counter() - t0)
        out[name] = {"seconds": min(times)}
    if "pubsve_xla" in results:  # the kernel checked against the loop on the same card
        lam, lam_xla = results["pubsve"][0], results["pubsve_xla"][0]
        out["pubsve"]["max_abs_diff_vs_xla"] = float(jnp.max(jnp.abs(lam - lam_xla)))
        out["pubsve"]["max_abs_lambda"] = float(jnp.max(jnp.abs(lam_xla)))
    # The floors: bytes that must cross the memory bus at least once per dependent step.
    # SVR: every ADMM step reads the n x (m+1) matrix [Z 1] twice (x- and y-products).
    out["svr"]["min_bytes"] = n_runs * n_iter * 2 * n_svr * (m + 1) * 4
    # PUBSVE: every coordinate step reads row i of Q (n floats; Qλ and λ can stay in
    # registers, as the Pallas kernel keeps them), so a full sweep reads Q once (the
    # active-set sweeps read more: this floor counts the full sweeps only).
    n = cap + k
    for name in ("pubsve", "pubsve_xla"):
        if name in out:
            out[name]["min_bytes"] = n_runs * n_sweeps * n * n * 4
            out[name]["dependent_steps"] = n_sweeps * n
    out.update(runs=n_runs, svr_points=n_svr, svr_iters=n_iter, pubsve_samples=n)
    return out


def bench_ask_tell(n_updates: int = 5, update_every: int = 200) -> dict:
    """Overhead of the ask/tell learner: round trips between updates and the update."""
    from jcps import Learner
    from jcps.envs import catapult

    env = envs.make("catapult")
    learner = Learner(
        env.context_low,
        env.context_high,
        env.action_low,
        env.action_high,
        env.initial_mean,
        method="acreps",
        features="nystroem",
        update_every=update_every,
        max_episodes=(n_updates + 1) * update_every,
        algorithm=dict(svr_max_samples=1000, pubsve_impl=pubsve_impl()),
    )
    rewards = [
        float(r)
        for r in catapult.shoot(
            np.full(update_every, 5.0), np.tile(env.initial_mean, (update_every, 1))
        )
    ]
    for r in rewards:  # first update: compiles
        learner.ask()
        learner.tell(r)
    trips, updates = [], []
    for _ in range(n_updates):
        for r in rewards[:-1]:
            t0 = time.perf_counter()
            learner.ask()
            learner.tell(r)
            trips.append(time.perf_counter() - t0)
        learner.ask()
        t0 = time.perf_counter()
        learner.tell(rewards[-1])
        updates.append(time.perf_counter() - t0)
    batched = bench_jcps(1, n_updates * update_every, update_every, "acreps", "catapult")
    return dict(
        round_trip_us=1e6 * float(np.median(trips)),
        update_ms=1e3 * float(np.median(updates)),
        batched_us_per_episode=1e6 / batched["episodes_per_s"],
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.run", description=__doc__)
    parser.add_argument("--ref-episodes", type=int, default=2000)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--episodes", type=int, default=10000)
    parser.add_argument("--update-every", type=int, default=200)
    parser.add_argument("--out", default=None, help="also write the numbers as JSON here")
    add_pubsve_impl_flag(parser)
    args = parser.parse_args(argv)
    set_pubsve_impl(args)
    device = jax.devices()[0]
    load_start = os.getloadavg()
    print(
        f"device: {device.platform} ({device.device_kind}), {platform.node()}; "
        f"load {load_start[0]:.2f} {load_start[1]:.2f} {load_start[2]:.2f}"
    )
    rows = {}
    for method in ("creps", "acreps", "ccmaes"):
        # aC-REPS's cost per episode grows with the history: both sides get the same length.
        n_ours = args.ref_episodes if method == "acreps" else args.episodes
        rows[method] = bench_pair(
            args.runs, n_ours, args.update_every, method, ref_episodes=args.ref_episodes
        )
    print(
        f"\ncontextual Rastrigin, update every {args.update_every}, N_upd = 200, eps = 1; "
        f"reference {args.ref_episodes} episodes; jcps C-REPS {args.episodes}, "
        f"aC-REPS {args.ref_episodes} episodes a run; C-CMA-ES N = update every, sigma0 = 1; "
        "the C-REPS dual's value baseline on the policy's features on both sides"
    )
    print(
        f"{'method':8} {'implementation':40} {'runs':>5} {'s':>8} {'episodes/s':>12} "
        f"{'compile s':>10}"
    )
    for method, row in rows.items():
        ref, ours = row["reference"], row["jcps"]
        print(
            f"{method:8} {'(a) NumPy/SciPy/sklearn, one episode':40} {1:>5} "
            f"{ref['seconds']:>8.2f} {ref['episodes_per_s']:>12,.0f} {'':>10}"
        )
        print(
            f"{method:8} {'(b) jcps, seeds vmapped, one jit':40} {ours['runs']:>5} "
            f"{ours['seconds']:>8.2f} {ours['episodes_per_s']:>12,.0f} "
            f"{ours['compile_s']:>10.1f}"
        )
        print(f"{method:8} ratio (b)/(a): {row['ratio']:,.0f}x ({_pairs_text(row)})")
        if "jcps_default" in row:
            d = row["jcps_default"]
            print(
                f"{method:8} jcps's default value baseline (policy + Nyström features, unlike "
                f"the reference's): {d['episodes_per_s']:,.0f} episodes/s, "
                f"{d['ratio_of_medians']:,.0f}x the reference"
            )
    # Active context selection steps the episodes one by one (a lax.scan inside each
    # update); the batched runner evaluates them at once. Same work, same machine.
    selection = {
        name: bench_jcps(args.runs, 4000, args.update_every, "creps", "catapult", name)
        for name in ("uniform", "round_robin", "active", "continuous")
    }
    print(f"\ncatapult, C-REPS, {args.runs} runs x 4000 episodes: context selection")
    for name, row in selection.items():
        slow = selection["uniform"]["episodes_per_s"] / row["episodes_per_s"]
        print(
            f"{name:12} {row['episodes_per_s']:>12,.0f} episodes/s   {slow:5.2f}x the batched time"
        )
    rows["context_selection"] = selection
    # The catapult: the same two loops against jcps, side by side (N = 2 actions,
    # Nyström features, a NumPy reward transcribed from jcps's and tested equal).
    catapult = {}
    for method in ("creps", "acreps"):
        n_ours = args.ref_episodes if method == "acreps" else args.episodes
        catapult[method] = bench_pair(
            args.runs, n_ours, args.update_every, method, "catapult", args.ref_episodes
        )
    print(f"\ncatapult, update every {args.update_every}, eps = 1: jcps vs the NumPy loop")
    for method, row in catapult.items():
        print(
            f"{method:8} reference {row['reference']['episodes_per_s']:>10,.0f} episodes/s, "
            f"jcps {row['jcps']['episodes_per_s']:>12,.0f}: {row['ratio']:,.0f}x "
            f"({_pairs_text(row)})"
        )
    rows["catapult"] = catapult
    rows["arm"] = bench_arm((4096, 16384, 65536) if device.platform == "gpu" else (256,))
    a = rows["arm"]
    print(
        f"\narm throw (140 ms, 70 physics steps): C MuJoCo (mujoco.rollout, all cores) "
        f"{a['c_throws_per_s']:,.0f}/s"
    )
    for r in a["by_batch"]:
        print(
            f"  MJX vmapped over {r['n_throws']:>6} throws: {r['mjx_throws_per_s']:>10,.0f}/s, "
            f"MJX/C {r['ratio']:.2f}x"
        )
    runs = 750 if device.platform == "gpu" else 50
    k = rows["kernels"] = bench_kernels(runs)
    print(f"\nkernels vmapped over {runs} runs:")
    for name in ("svr", "pubsve", "pubsve_xla"):
        if name not in k:
            continue
        row = k[name]
        rate = row["min_bytes"] / row["seconds"] / 1e9
        print(
            f"{name:7} {1e3 * row['seconds']:9.1f} ms   at least {row['min_bytes'] / 1e9:6.2f} GB "
            f"moved: {rate:7.1f} GB/s effective"
        )
    print(
        f"        (SVR {k['svr_points']} points, {k['svr_iters']} ADMM steps; PUBSVE "
        f"{k['pubsve_samples']} samples, "
        f"{k['pubsve']['dependent_steps'] // k['pubsve_samples']} full sweeps = "
        f"{k['pubsve']['dependent_steps']:,} dependent coordinate steps, active-set sweeps "
        "between them not counted)"
    )
    if "max_abs_diff_vs_xla" in k["pubsve"]:
        print(
            f"        Pallas SOR against the XLA loop: largest |Δλ| "
            f"{k['pubsve']['max_abs_diff_vs_xla']:.2e} "
            f"(largest λ {k['pubsve']['max_abs_lambda']:.2e})"
        )
    rows["ask_tell"] = bench_ask_tell()
    a = rows["ask_tell"]
    print(
        f"\nask/tell (catapult, aC-REPS, update every 200): one ask + tell round trip "
        f"{a['round_trip_us']:.0f} µs between updates; one update inside tell "
        f"{a['update_ms']:.1f} ms; the batched runner {a['batched_us_per_episode']:.2f} µs "
        f"per episode of one run"
    )
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(
            json.dumps(
                {
                    "device": str(device),
                    "pubsve_impl": pubsve_impl(),
                    **provenance(),
                    # the host's 1-, 5-, 15-minute load averages at the start and the end
                    "load_avg": {"start": list(load_start), "end": list(os.getloadavg())},
                    **rows,
                },
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
