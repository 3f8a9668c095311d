"""Active context selection (paper §5; docs/algorithms.md §6): a discounted-UCB bandit over K
training contexts on a regular grid of the box, rewarded by an intrinsic reward ρ
(the paper's monotonic progress max(0, r − V̂(s)) beyond PUBSVE's upper boundary).
The bandit's kernel is ``jcps.core.bandit``; its traced parameters are ``Hyper.bandit``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jcps.core import bandit, kernels, pubsve
from jcps.core.params import Hyper, Static

BATCHED = False
STRATEGY = "active"


class Info(NamedTuple):
    arm_counts: Int[Array, " K"]  # episodes per training context in the batch
    arm_rho: Float[Array, " K"]  # their mean intrinsic reward ρ
    rho_positive: Float[Array, ""]  # the fraction of the batch's episodes with ρ > 0


def uses(static: Static) -> tuple[str, ...]:
    """The bandit, and PUBSVE's V̂ where ρ is the monotonic progress beyond it."""
    if static.bandit.intrinsic_reward == "monotonic_progress":
        return ("bandit", "pubsve")
    return ("bandit",)


def training_contexts(static: Static, dtype) -> Float[Array, "K M"]:
    """The K arms' normalised contexts: a grid over [0, 1]^M."""
    return kernels.box_grid(
        static.bandit.n_training_contexts, static.features.n_context_dims, dtype
    )


def init(static: Static, dtype) -> bandit.BanditState:
    return bandit.init(training_contexts(static, dtype).shape[0], dtype)


def choose(
    static: Static, hyper: Hyper, state: bandit.BanditState, key=None, strategy: str = STRATEGY
):
    """The next episode's arm and its normalised context (``key``: unused, the bandit
    is deterministic)."""
    arm = bandit.select(state, hyper.bandit, strategy)
    return arm, training_contexts(static, state.N.dtype)[arm]


def observe(static: Static, hyper: Hyper, state: bandit.BanditState, arm, u, r, upper):
    """Credit the episode's ρ to its arm. ρ = 0 for a non-finite reward, and for
    monotonic progress before V̂'s first fit or where the run fits no V̂."""
    kind = static.bandit.intrinsic_reward
    if kind != "monotonic_progress":
        rho = bandit.intrinsic_reward(kind, r, arm, state, None)
    elif upper is not None:
        baseline = pubsve.predict(upper, u[None])[0]
        rho = jnp.where(jnp.any(upper.mask), bandit.monotonic_progress(r, baseline), 0.0)
    else:
        rho = jnp.zeros_like(r)
    ok = jnp.isfinite(r)
    rho = jnp.where(ok, rho, 0.0)
    return bandit.update(state, arm, rho, hyper.bandit, jnp.where(ok, r, jnp.nan)), rho


def info(static: Static, arms: Int[Array, " B"], rhos: Float[Array, " B"], contexts=None) -> Info:
    """Per training context: how often it was played and its mean ρ (Fig. 5's
    diagnostics: is the bandit steered by ρ or by its exploration bonus?)."""
    n_arms = training_contexts(static, rhos.dtype).shape[0]
    hits = arms[:, None] == jnp.arange(n_arms, dtype=jnp.int32)
    counts = jnp.sum(hits, axis=0).astype(jnp.int32)
    rho_sum = jnp.sum(jnp.where(hits, rhos[:, None], 0.0), axis=0)
    return Info(
        arm_counts=counts,
        arm_rho=rho_sum / jnp.maximum(counts, 1).astype(rhos.dtype),
        rho_positive=jnp.mean((rhos > 0).astype(rhos.dtype)),
    )
