"""aC-REPS's training set: normalised rewards and a softmax draw (paper §3.3, §4;
docs/algorithms.md §5).

r̄_i = (r_i − r̃(s_i)) / (V̂(s_i) − r̃(s_i)) maps the PUBSVE upper boundary V̂ onto 1
and the SVR's typical reward level r̃ onto 0, so rewards of contexts of different
difficulty become comparable. The training set is N_upd samples drawn from the
whole history without replacement with probabilities ∝ exp(τ r̄_i), by Gumbel
top-k (Kool et al. 2019): the k largest of τ r̄_i + Gumbel noise.

Example:
    >>> import jax, jax.numpy as jnp
    >>> idx, ok = select(jax.random.key(0), jnp.array([0.0, 1.0, 0.5]), jnp.ones(3, bool), 10.0, 2)
    >>> sorted(idx.tolist())
    [1, 2]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


def normalised_rewards(r, upper, level, mask) -> Float[Array, " n"]:
    """r̄ = (r − r̃) / (V̂ − r̃), the denominator guarded from below (docs/algorithms.md §5)."""
    spread = jnp.max(jnp.where(mask, r, -jnp.inf)) - jnp.min(jnp.where(mask, r, jnp.inf))
    spread = jnp.where(jnp.isfinite(spread), spread, 0.0)
    floor = 1e-6 * spread + 1e-12
    return jnp.where(mask, (r - level) / jnp.maximum(upper - level, floor), 0.0)


def select(
    key: jax.Array, r_bar: Float[Array, " n"], mask: Bool[Array, " n"], tau, k: int
) -> tuple[Int[Array, " k"], Bool[Array, " k"]]:
    """k indices drawn without replacement with p_i ∝ exp(τ r̄_i) among ``mask``.

    Returns the indices and which of them are real samples (fewer than k valid
    samples leave the rest masked).
    """
    g = jax.random.gumbel(key, r_bar.shape, r_bar.dtype)
    logits = jnp.where(mask, tau * r_bar + g, -jnp.inf)
    top, idx = jax.lax.top_k(logits, k)
    return idx, jnp.isfinite(top)


def reservoir(
    key: jax.Array, index: Int[Array, " S"], n_old, n_new: int
) -> tuple[Int[Array, " S"], Bool[Array, " S"]]:
    """Insert history rows n_old … n_old + n_new − 1 into a uniform reservoir sample.

    Row t enters slot t while the reservoir fills, later a uniform slot with
    probability S / (t + 1) (Vitter's algorithm R, vectorised over the batch).
    Returns the new index and which slots changed (their warm start is reset).
    """
    size = index.shape[0]
    t = n_old + jnp.arange(n_new, dtype=jnp.int32)
    v = jax.random.randint(key, (n_new,), 0, jnp.maximum(t + 1, 1), dtype=jnp.int32)
    slot = jnp.where(t < size, t, jnp.where(v < size, v, size))  # size = dropped
    new_index = index.at[slot].set(t, mode="drop")
    changed = jnp.zeros(size, bool).at[slot].set(True, mode="drop")
    return new_index, changed
