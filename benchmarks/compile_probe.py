"""Compile and run time of one aC-REPS configuration (a probe for slow GPU compiles).

``python -m benchmarks.compile_probe --runs 50 --episodes 2000 --update-every 200``
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from benchmarks.run import bench_static
from jcps import envs
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.compile_probe")
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--update-every", type=int, default=200)
    parser.add_argument("--method", default="acreps")
    parser.add_argument("--svr-max-samples", type=int, default=5000)
    args = parser.parse_args(argv)
    env = envs.make("rastrigin")
    static = bench_static(
        FeatureSpec("quadratic", 1),
        n_updates=runner.n_updates_for(args.episodes, args.update_every),
        update_every=args.update_every,
        method=args.method,
        svr_max_samples=args.svr_max_samples,
    )
    run = jax.jit(jax.vmap(runner.make_run(static, env), in_axes=(None, 0)))
    keys = jax.random.split(jax.random.key(0), args.runs)
    hyper = schema.make_hyper(epsilon=2.0, ridge=1e-10)
    t0 = time.perf_counter()
    compiled = run.lower(hyper, keys).compile()
    t1 = time.perf_counter()
    _, m = jax.block_until_ready(compiled(hyper, keys))
    t2 = time.perf_counter()
    err = np.asarray(m.test_error)
    print(
        f"{args.method} ue={args.update_every} runs={args.runs} episodes={args.episodes}: "
        f"compile {t1 - t0:.1f} s, run {t2 - t1:.1f} s, "
        f"{args.runs * static.n_episodes / (t2 - t1):,.0f} episodes/s, "
        f"final median error {np.median(err[:, -1]):.3g}, device {jax.devices()[0].device_kind}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
