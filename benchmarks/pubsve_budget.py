"""PUBSVE's SOR budgets on problems from real aC-REPS runs:
``python -m benchmarks.pubsve_budget [--env rastrigin] [--runs 8] [--episodes 4000]``.

Captures every PUBSVE problem of ``--runs`` aC-REPS runs (update every 200, ε = 1;
the carried support vectors and the new batch, as the runner fits them), solves each
with the budgets below in float32, vmapped, and prints how far V̂ on the training
samples lies from a float64 fit run to tolerance (relative to the reward range:
q50 / q90 / q99 / max), with the time of one 50-problem fit on this machine.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

BUDGETS = {  # label: (full sweeps, active sweeps)
    "version 1: 50 plain sweeps": (50, 0),
    "200 plain sweeps": (200, 0),
    "version 2: 5 full + 50 active": (5, 50),
}


def capture(env_name: str, n_runs: int, n_episodes: int) -> list[np.ndarray]:
    """Stacked (s, r, mask, H, γ, λ0) of every PUBSVE fit in the runs."""
    from jcps import envs
    from jcps.core import pubsve
    from jcps.core.features import FeatureSpec
    from jcps.engine import runner, schema

    store, real_fit = [], pubsve.fit

    def spy(s, r, mask, H, gamma, omega=1.0, tol=1e-6, max_sweeps=500, lam0=None, *a, **k):
        jax.debug.callback(
            lambda *x: store.append([np.asarray(v) for v in x]), s, r, mask, H, gamma, lam0
        )
        return real_fit(s, r, mask, H, gamma, omega, tol, max_sweeps, lam0, *a, **k)

    spec = (
        FeatureSpec("quadratic", 1)
        if env_name == "rastrigin"
        else FeatureSpec("nystroem", 1, n_components=10, gamma=10.0)
    )
    static = schema.make_static(
        spec, n_updates=runner.n_updates_for(n_episodes, 200), update_every=200, method="acreps"
    )
    pubsve.fit = spy
    try:
        run = jax.jit(jax.vmap(runner.make_run(static, envs.make(env_name)), in_axes=(None, 0)))
        keys = jax.random.split(jax.random.key(1), n_runs)
        jax.block_until_ready(run(schema.make_hyper(epsilon=1.0, ridge=1e-10), keys))
    finally:
        pubsve.fit = real_fit
    return [np.stack([p[i] for p in store]) for i in range(6)]


def solver(full: int, active: int, tol: float):
    """V̂ on each problem's own samples after ``pubsve.fit`` with this budget."""
    from jcps.core import pubsve

    def solve(s, r, mask, H, gamma, lam0):
        model, _ = pubsve.fit(
            s,
            r,
            mask,
            H,
            gamma,
            tol=tol,
            max_sweeps=full,
            lam0=lam0,
            impl="xla",
            active_sweeps=active,
        )
        return pubsve.predict(model, s)

    return jax.jit(jax.vmap(solve))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.pubsve_budget")
    parser.add_argument("--env", default="rastrigin", choices=("rastrigin", "catapult"))
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=4000)
    args = parser.parse_args(argv)
    problems = capture(args.env, args.runs, args.episodes)
    mask = problems[2].astype(bool)
    with jax.enable_x64(True):
        exact = np.asarray(solver(20000, 50, 1e-12)(*map(jnp.asarray, problems)))
    scale = np.max(np.where(mask, problems[1], -np.inf), 1) - np.min(
        np.where(mask, problems[1], np.inf), 1
    )
    f32 = [jnp.asarray(p, jnp.float32) if p.dtype.kind == "f" else jnp.asarray(p) for p in problems]
    print(f"{len(mask)} problems from {args.runs} aC-REPS runs on the {args.env}")
    for label, (full, active) in BUDGETS.items():
        fn = solver(full, active, 1e-4)
        V = np.asarray(fn(*f32), np.float64)
        err = np.max(np.where(mask, np.abs(V - exact), 0.0), 1) / scale
        q = np.percentile(err, [50, 90, 99, 100])
        batch = [x[:50] for x in f32]
        jax.block_until_ready(fn(*batch))
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*batch))
            times.append(time.perf_counter() - t0)
        print(
            f"{label:32s} q50 {q[0]:.2g}  q90 {q[1]:.2g}  q99 {q[2]:.2g}  max {q[3]:.2g}  "
            f"{1e3 * min(times):.1f} ms per 50 problems"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
