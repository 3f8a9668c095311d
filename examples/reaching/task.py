"""A user's own task for ``jcps sweep``: a planar two-link arm reaching for a target.

The context is the target (its angle φ ∈ [−π/2, π/2] and distance ρ ∈ [0.6, 1.8]
from the shoulder); the parameters are the two joint angles; the reward is minus the
distance between the fingertip and the target, minus a small effort penalty. Every
target in the box is reachable (links of 1.0 and 0.9), so the best reward is known
to within the effort term (``V(s)``, computed here by a dense search), and the test
error is how far the policy's reach falls short of it.

The experiment file names this module's factory, with its keyword arguments in
[env] (``examples/reaching/reaching.toml``):

    [experiment]
    env = "examples.reaching.task:make_task"

    jcps sweep examples/reaching/reaching.toml --profile quick --out build/reaching
    jcps plot build/reaching && jcps report build/reaching

(``build/`` is ignored by git; without ``--out`` a sweep writes ``results/<name>``.)
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jcps.envs.base import Env

LINKS = (1.0, 0.9)


def fingertip(q):
    """The fingertip's (x, y) for joint angles q = (shoulder, elbow)."""
    l1, l2 = LINKS
    return jnp.stack(
        [
            l1 * jnp.cos(q[0]) + l2 * jnp.cos(q[0] + q[1]),
            l1 * jnp.sin(q[0]) + l2 * jnp.sin(q[0] + q[1]),
        ]
    )


def make_task(effort: float = 0.01, n_test: int = 7) -> Env:
    """The reaching task; ``effort`` weighs ‖q‖² in the reward, ``n_test`` test
    targets per context axis."""

    def reward(s, q):
        target = s[1] * jnp.stack([jnp.cos(s[0]), jnp.sin(s[0])])
        return -jnp.linalg.norm(fingertip(q) - target) - effort * jnp.sum(q**2)

    low, high = np.array([-np.pi / 2, 0.6]), np.array([np.pi / 2, 1.8])
    axes = [np.linspace(lo, hi, n_test) for lo, hi in zip(low, high, strict=True)]
    test = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
    return Env(
        name="reaching",
        context_low=low,
        context_high=high,
        action_low=np.array([-np.pi, 0.0]),
        action_high=np.array([np.pi, np.pi]),
        initial_mean=np.array([0.0, np.pi / 2]),
        test_contexts=test,
        test_optimum=_best_rewards(test, effort),
        reward_fn=reward,
    )


def _best_rewards(targets: np.ndarray, effort: float) -> np.ndarray:
    """V(s) = max_q r(s, q): a dense grid over the joint box, then two finer grids
    around its best point."""
    out = []
    for phi, rho in targets:
        grid = (np.linspace(-np.pi, np.pi, 361), np.linspace(0.0, np.pi, 181))
        for width in (0.2, 0.01):
            _, q = _grid_search(phi, rho, effort, *grid)
            grid = (
                np.linspace(q[0] - width, q[0] + width, 41),
                np.linspace(max(q[1] - width, 0.0), q[1] + width, 41),
            )
        out.append(_grid_search(phi, rho, effort, *grid)[0])
    return np.array(out)


def _grid_search(phi, rho, effort, q0, q1):
    """The best reward on the grid q0 × q1 and where it is."""
    l1, l2 = LINKS
    Q0, Q1 = np.meshgrid(q0, q1, indexing="ij")
    x = l1 * np.cos(Q0) + l2 * np.cos(Q0 + Q1)
    y = l1 * np.sin(Q0) + l2 * np.sin(Q0 + Q1)
    r = -np.hypot(x - rho * np.cos(phi), y - rho * np.sin(phi)) - effort * (Q0**2 + Q1**2)
    i = np.unravel_index(np.argmax(r), r.shape)
    return float(r[i]), (Q0[i], Q1[i])
