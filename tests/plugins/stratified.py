"""A context selection written outside jcps: each batch's contexts are stratified
(a Latin hypercube over the box: one context in each of ``update_every`` equal
slices of every axis). One module; ``tests/test_plugins.py`` registers it."""

from __future__ import annotations

import jax

BATCHED = True
USES = ()


def contexts(static, key, dtype):
    """``update_every`` normalised contexts, one per stratum of every axis."""
    B, M = static.update_every, static.features.n_context_dims
    key_perm, key_jitter = jax.random.split(key)
    perms = jax.vmap(lambda k: jax.random.permutation(k, B))(jax.random.split(key_perm, M))
    jitter = jax.random.uniform(key_jitter, (B, M), dtype)
    return (perms.T.astype(dtype) + jitter) / B
