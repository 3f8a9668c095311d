"""Contexts drawn uniformly from the box, a batch per update (the paper's default)."""

from __future__ import annotations

import jax

from jcps.core.params import Static

BATCHED = True


USES = ()


def contexts(static: Static, key: jax.Array, dtype) -> jax.Array:
    """``update_every`` normalised contexts, uniform over [0, 1]^M."""
    return jax.random.uniform(key, (static.update_every, static.features.n_context_dims), dtype)
