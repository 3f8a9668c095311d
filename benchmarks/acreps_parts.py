"""Where an aC-REPS run's time goes: ``python -m benchmarks.acreps_parts``.

The bench's Rastrigin configuration (50 runs × 2,000 episodes, update every 200,
ε = 1) as is and with each solver cut to one step (PUBSVE: one plain sweep; SVR: one
ADMM step; the C-REPS dual: one Newton iteration), then all three: the time a part
saves is its cost. Medians of five calls after a warm-up, on the default device.
"""

from __future__ import annotations

import time

import jax
import numpy as np

CASES = {
    "as is": {},
    "PUBSVE one plain sweep": dict(pubsve_max_sweeps=1, pubsve_active_sweeps=0),
    "SVR one ADMM step": dict(svr_iters=1),
    "dual one iteration": dict(dual_iters=1),
    "all three cut": dict(pubsve_max_sweeps=1, pubsve_active_sweeps=0, svr_iters=1, dual_iters=1),
}


def main() -> int:
    from benchmarks.run import bench_static
    from jcps import envs, runner, schema
    from jcps.features import FeatureSpec

    env = envs.make("rastrigin")
    keys = jax.random.split(jax.random.key(0), 50)
    hyper = schema.make_hyper(epsilon=1.0, ridge=1e-10)
    for label, settings in CASES.items():
        static = bench_static(
            FeatureSpec("quadratic", 1), n_updates=10, update_every=200, method="acreps", **settings
        )
        run = jax.jit(jax.vmap(runner.make_run(static, env), in_axes=(None, 0)))
        compiled = run.lower(hyper, keys).compile()
        jax.block_until_ready(compiled(hyper, keys))
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(hyper, keys))
            times.append(time.perf_counter() - t0)
        print(f"{label:24s} {np.median(times):.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
