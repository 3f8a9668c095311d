"""The arm's initial throw: plain REPS into the middle of the target area (docs/algorithms.md §7.3).

``python -m jcps.envs.initial_throw`` learns DMP weights with non-contextual REPS (the
C-REPS dual and weighted fit of this package with the constant feature alone)
from the hand-chosen start and goal poses of ``jcps.envs.arm`` until the ball
lands at the centre of the target area, and saves them to
``jcps/envs/assets/arm6_initial_weights.npy``: the contextual policy's initial mean.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

from jcps.core import policy
from jcps.core import reps_dual as creps
from jcps.envs import arm

CENTRE = (0.5 * (arm.CONTEXT_LOW + arm.CONTEXT_HIGH)).tolist()  # (0, 4.5) m


def fit(
    n_updates: int = 40,
    n_samples: int = 120,
    sigma0: float = 20.0,  # n_samples > 60: the fitted Σ must have full rank
    epsilon: float = 1.0,
    seed: int = 0,
    target=CENTRE,
    tol: float = 0.005,
    verbose: bool = False,
) -> tuple[np.ndarray, float]:
    """REPS on r(w) = −‖landing(w) − target‖; returns (mean weights, its distance).

    Stops early once the mean's throw lands within ``tol`` metres of the target.
    """
    dtype = jnp.result_type(float)
    target = jnp.asarray(target, dtype)
    n = arm.DMP.n_weights
    lo, hi = jnp.full(n, -arm.WEIGHT_LIMIT, dtype), jnp.full(n, arm.WEIGHT_LIMIT, dtype)
    env = arm.make()
    phi = jnp.ones((n_samples, 1), dtype)
    mask = jnp.ones(n_samples, bool)

    @jax.jit
    def update(state, key):
        keys = jax.random.split(key, n_samples)
        theta = jax.vmap(lambda k: policy.sample(k, state, phi[0], lo, hi))(keys)
        r = jax.vmap(env.reward_fn)(jnp.broadcast_to(target, (n_samples, 2)), theta)
        sol, _ = creps.solve_dual(r, phi, mask, epsilon, eta_floor="absolute")  # as stored
        new = policy.fit(phi, theta, sol.d, state, ridge=1e-10)
        # Σ collapses once the throw is good (few samples carry the weight): keep
        # the last factorable policy, as the runner does.
        ok = jnp.all(jnp.isfinite(jnp.linalg.cholesky(new.Sigma)))
        return jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, state), jnp.mean(r)

    distance = jax.jit(lambda w: -env.reward_fn(target, w))
    state = policy.init(jnp.zeros(n, dtype), 1, sigma0)
    key = jax.random.key(seed)
    for i in range(n_updates):
        key, sub = jax.random.split(key)
        state, mean_r = update(state, sub)
        d = float(distance(state.W[:, 0]))
        if verbose:
            print(f"update {i + 1:3d}: mean reward {float(mean_r):.4f}, mean's distance {d:.4f} m")
        if d < tol:
            break
    w = np.asarray(state.W[:, 0], dtype=np.float64)
    return w, float(distance(jnp.asarray(w, dtype)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jcps.envs.initial_throw", description=__doc__)
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--samples", type=int, default=120)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(arm.INITIAL_WEIGHTS_PATH))
    args = parser.parse_args(argv)
    w, dist = fit(args.updates, args.samples, seed=args.seed, verbose=True)
    np.save(args.out, w)
    print(f"saved {args.out}: the mean throw lands {dist * 100:.1f} cm from {CENTRE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
