"""The C-REPS dual's iterations, KKT residuals and |KL − ε| inside learning runs:
``python -m benchmarks.dual_stats [--out FILE.json]``.

50 runs of C-REPS and aC-REPS on the contextual Rastrigin (quadratic features, ridge
1e-10) and the catapult (Nyström features), ε ∈ {0.5, 1, 2}, update every 100
(C-REPS 10,000 episodes, aC-REPS 3,000), float32, every update's solve. "Learning"
restricts to updates whose test error before the update is above 1e-3 (once a
Rastrigin run has converged its float32 rewards no longer carry the signal). To
compare solver versions, run it from a checkout of each (``PYTHONPATH=CHECKOUT``).
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

from jcps import envs
from jcps.core import reps_dual as creps
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema


def stats(env_name: str, method: str, epsilon: float, n_runs: int = 50) -> dict:
    env = envs.make(env_name)
    spec = (
        FeatureSpec("quadratic", 1)
        if env_name == "rastrigin"
        else FeatureSpec("nystroem", 1, n_components=10, gamma=10.0)
    )
    n_episodes = 10000 if method == "creps" else 3000
    static = schema.make_static(
        spec, n_updates=runner.n_updates_for(n_episodes, 100), update_every=100, method=method
    )
    run = jax.jit(jax.vmap(runner.make_run(static, env), in_axes=(None, 0)))
    keys = jax.random.split(jax.random.key(0), n_runs)
    hyper = schema.make_hyper(epsilon=epsilon, ridge=1e-10 if env_name == "rastrigin" else 1e-4)
    compiled = run.lower(hyper, keys).compile()
    jax.block_until_ready(compiled(hyper, keys))
    t0 = time.perf_counter()
    _, metrics = jax.block_until_ready(compiled(hyper, keys))
    seconds = time.perf_counter() - t0
    m = runner.flat_metrics(metrics)
    iters, res, kl = (np.asarray(m[k], float) for k in ("dual_iters", "dual_residual", "kl"))
    miss = np.abs(kl - epsilon)
    test_error = np.asarray(m["test_error"], float)
    learning = test_error[:, :-1] > 1e-3

    def q(x, p):
        return float(np.quantile(x, p)) if x.size else None

    return dict(
        solver_version=creps.VERSION,
        seconds=seconds,
        iters_mean=float(iters.mean()),
        slowest_run_per_update_mean=float(iters.max(0).mean()),
        residual_q50=q(res, 0.5),
        residual_q99=q(res, 0.99),
        residual_max=float(res.max()),
        kl_miss_q50=q(miss, 0.5),
        kl_miss_q99=q(miss, 0.99),
        learning_fraction=float(learning.mean()),
        learning_residual_q99=q(res[learning], 0.99),
        learning_kl_miss_q99=q(miss[learning], 0.99),
        final_test_error_median=float(np.median(test_error[:, -1])),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.dual_stats", description=__doc__)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    out = {}
    for env_name in ("rastrigin", "catapult"):
        for method in ("creps", "acreps"):
            for epsilon in (0.5, 1.0, 2.0):
                key = f"{env_name}/{method}/{epsilon}"
                out[key] = stats(env_name, method, epsilon)
                print(key, json.dumps(out[key]), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
