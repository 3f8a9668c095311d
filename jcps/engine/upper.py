"""PUBSVE's upper boundary V̂(s) over a run's history (paper §3.2; docs/algorithms.md §3).

One model per run, refitted after every batch on the new samples plus the support
vectors it carries: aC-REPS's reward normalisation and the active bandit's
monotonic progress read the same V̂. The runner fits it where
``Static.needs_upper``; the kernel is ``jcps.core.pubsve``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jcps.core import pubsve
from jcps.core.episodes import History
from jcps.core.params import Static
from jcps.core.pubsve import PubsveHyper


class Info(NamedTuple):
    pubsve_sweeps: Int[Array, ""]  # full SOR sweeps used
    pubsve_n_sv: Int[Array, ""]  # support vectors
    pubsve_overflow: Int[Array, ""]  # support vectors dropped for lack of capacity
    pubsve_violation: Float[Array, ""]  # max (r_i − V̂(s_i)) / range(r) on its data


def init(static: Static, dtype) -> pubsve.PubsveModel:
    """No support vector yet (V̂ is fitted after the first batch)."""
    return pubsve.empty(static.pubsve.capacity, static.features.n_context_dims, dtype=dtype)


def fit(
    static: Static, hyper: PubsveHyper, previous: pubsve.PubsveModel, h: History
) -> tuple[pubsve.PubsveModel, Float[Array, ""], Info]:
    """Refit on the batch (the last ``update_every`` rows of ``h``) plus the carried
    support vectors. Returns the model, its RBF width γ (shared with the SVR: the
    hyperparameter, or where it is 0 the rule 10·d̄) and the fit's ``Info``."""
    ue = static.update_every
    new = h.n - ue + jnp.arange(ue, dtype=jnp.int32)
    s_new, r_new = h.s[new], h.r[new]
    ok_new = jnp.isfinite(r_new)
    r_new = jnp.where(ok_new, r_new, 0.0)
    rule = pubsve.kernel_width(
        jnp.concatenate([previous.s, s_new]),
        jnp.concatenate([previous.mask & (previous.lam > 0), ok_new]),
    )
    gamma = jnp.where(hyper.gamma > 0, hyper.gamma, rule)
    settings = static.pubsve
    model, info = pubsve.incremental_fit(
        previous,
        s_new,
        r_new,
        ok_new,
        hyper.H,
        gamma,
        hyper.omega,
        settings.tol,
        settings.max_sweeps,
        impl=settings.impl,
        active_sweeps=settings.active_sweeps,
        active_size=settings.active_size,
    )
    return model, gamma, Info(info.sweeps, info.n_sv, info.overflow, info.violation)
