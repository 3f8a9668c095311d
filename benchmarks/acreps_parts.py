"""Where an aC-REPS run's time goes: ``python -m benchmarks.acreps_parts``.

The bench's Rastrigin configuration (50 runs × 2,000 episodes, update every 200,
ε = 1) as is and with solvers cut to one step (PUBSVE: one plain sweep; SVR: one
ADMM step; the C-REPS dual: one Newton iteration): the time a cut saves is that
part's cost. XLA may run independent parts (the SVR's fit and PUBSVE's) at the same
time on a 2-core CPU, so the savings need not add up; the case with both cut shows
it. Every case is compiled first, then the cases are called in turn, ``--rounds``
times, so that the machine's drift shifts them alike; medians and minima, on the
default device.
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

PUBSVE_CUT = dict(pubsve_max_sweeps=1, pubsve_active_sweeps=0)
CASES = {
    "as is": {},
    "PUBSVE one plain sweep": PUBSVE_CUT,
    "SVR one ADMM step": dict(svr_iters=1),
    "PUBSVE and SVR cut": PUBSVE_CUT | dict(svr_iters=1),
    "dual one iteration": dict(dual_iters=1),
    "all three cut": PUBSVE_CUT | dict(svr_iters=1, dual_iters=1),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.acreps_parts", description=__doc__)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    from benchmarks.run import bench_static
    from jcps import envs
    from jcps.core.features import FeatureSpec
    from jcps.engine import runner, schema

    env = envs.make("rastrigin")
    keys = jax.random.split(jax.random.key(0), 50)
    hyper = schema.make_hyper(epsilon=1.0, ridge=1e-10)
    compiled = {}
    for label, settings in CASES.items():
        static = bench_static(
            FeatureSpec("quadratic", 1), n_updates=10, update_every=200, method="acreps", **settings
        )
        run = jax.jit(jax.vmap(runner.make_run(static, env), in_axes=(None, 0)))
        compiled[label] = run.lower(hyper, keys).compile()
        jax.block_until_ready(compiled[label](hyper, keys))  # warm-up
    times = {label: [] for label in CASES}
    for _ in range(args.rounds):
        for label, call in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(call(hyper, keys))
            times[label].append(time.perf_counter() - t0)
    for label, t in times.items():
        print(f"{label:24s} median {np.median(t):.3f} s   min {min(t):.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
