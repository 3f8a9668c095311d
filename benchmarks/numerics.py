"""Numerics at the runner's budget: how far PUBSVE's bound undercuts its training data
and how far float32 C-REPS misses ε, over 1,000 random problems each.

``python -m benchmarks.numerics [--out FILE.json]``

- PUBSVE: 264 samples (64 carried support vectors + 200 new, as in an aC-REPS update),
  1-D contexts, rewards r = V(s) − |noise| with V a random smooth function; the
  runner's budget (tol 1e-4, 50 sweeps) and more (500, 5000) for comparison. Reports
  the fraction of fits with V̂(s_i) < r_i − 1e-3·range(r) (the violation metric that
  the runner now records per update) and its quantiles.
- C-REPS: 200 samples, float32, ε ∈ {0.5, 1, 2}, with all-equal contexts (the case
  the issue measured) and with 11 random features; |KL − ε| quantiles where η is
  not at its bound.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

from jcps.core import pubsve
from jcps.core import reps_dual as creps


def pubsve_problems(key, B: int, n: int = 264):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    s = jax.random.uniform(k1, (B, n, 1))
    freq = jax.random.uniform(k2, (B, 1, 1), minval=1.0, maxval=6.0)
    phase = jax.random.uniform(k3, (B, 1, 1), maxval=6.0)
    v = jnp.sin(freq * s + phase)[..., 0]
    r = v - jnp.abs(jax.random.normal(k4, (B, n))) * 0.5
    return s, r


def pubsve_stats(B: int = 1000, seed: int = 0) -> dict:
    s, r = pubsve_problems(jax.random.key(seed), B)
    mask = jnp.ones(r.shape, bool)
    gamma = jax.vmap(pubsve.kernel_width)(s, mask)
    out = {}
    for sweeps in (50, 500, 5000):
        fit = jax.jit(
            jax.vmap(lambda s, r, m, g: pubsve.fit(s, r, m, 100.0, g, 1.0, 1e-4, sweeps))  # noqa: B023
        )
        _, info = fit(s, r, mask, gamma)
        v = np.asarray(info.violation)
        out[f"max_sweeps={sweeps}"] = {
            "fits": B,
            "hit_budget": int(np.sum(np.asarray(info.sweeps) >= sweeps)),
            "violation_above_1e-3": int(np.sum(v > 1e-3)),
            "violation_q50_q99_max": [float(np.quantile(v, q)) for q in (0.5, 0.99, 1.0)],
        }
    return out


def creps_stats(B: int = 1000, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    out = {}
    for name, F in (("equal contexts", 1), ("11 features", 11)):
        for eps in (0.5, 1.0, 2.0):
            R = rng.normal(size=(B, 200)) * 10.0 ** rng.uniform(-2, 2, (B, 1))
            phi = np.concatenate([np.ones((B, 200, 1)), rng.normal(size=(B, 200, F - 1))], 2)
            solve = jax.jit(jax.vmap(lambda R, p: creps.solve_dual(R, p, jnp.ones(200, bool), eps)))  # noqa: B023
            _sol, info = solve(jnp.asarray(R, jnp.float32), jnp.asarray(phi, jnp.float32))
            free = ~np.asarray(info.eta_at_bound)
            miss = np.abs(np.asarray(info.kl) - eps)[free]
            out[f"{name}, eps={eps}"] = {
                "fits": int(free.sum()),
                "abs_kl_minus_eps_q50_q90_q99_max": [
                    float(np.quantile(miss, q)) for q in (0.5, 0.9, 0.99, 1.0)
                ],
                "above_0.02": int(np.sum(miss > 0.02)),
            }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.numerics", description=__doc__)
    parser.add_argument("--out", help="write the numbers as JSON here")
    args = parser.parse_args(argv)
    with jax.default_matmul_precision("highest"):
        from benchmarks.run import provenance  # the commit, host, processor and versions

        res = {"device": jax.devices()[0].device_kind, **provenance(), "pubsve": pubsve_stats()}
        res["creps_float32"] = creps_stats()
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
