"""C-REPS (Kupcsik et al. 2013; paper §3.1; docs/algorithms.md §2) as a method: train on the last
N_upd samples (a sliding window over the history), solve the dual, refit the
linear-Gaussian policy by weighted maximum likelihood (docs/algorithms.md §1).

``reps_update`` is the step that every REPS variant shares once its training set is
chosen: aC-REPS calls it with its own training set.

Example:
    >>> import jax, jax.numpy as jnp
    >>> from jcps import episodes, schema
    >>> from jcps.core.features import FeatureSpec
    >>> static = schema.make_static(FeatureSpec("affine", 1), n_updates=1, update_every=30)
    >>> task = episodes.Task(*(jnp.array(v) for v in ([0.0], [1.0], [-5.0], [5.0], [1.0])))
    >>> state = init(static, schema.make_hyper(), task)
    >>> u = jax.random.uniform(jax.random.key(0), (30, 1))
    >>> theta = state.policy.W[:, 0] + jax.random.normal(jax.random.key(1), (30, 1))
    >>> h = episodes.empty_history(30, 1, 1, jnp.result_type(float))
    >>> h = episodes.append(h, u, theta, -theta[:, 0] ** 2)
    >>> batch = episodes.Batch(h, None, None, None, task)
    >>> state, info = update(static, schema.make_hyper(), state, batch, None)
    >>> bool(abs(info.kl - 1.0) < 1e-2)
    True
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jcps.core import features, policy
from jcps.core import reps_dual as creps
from jcps.core.episodes import Batch, Task
from jcps.core.params import Hyper, Static


class State(NamedTuple):
    policy: policy.PolicyState


class Info(NamedTuple):
    eta: Float[Array, ""]  # the dual's temperature
    kl: Float[Array, ""]  # the update's sample KL (≈ ε)
    dual_residual: Float[Array, ""]
    dual_iters: Float[Array, ""]
    update_failed: Bool[Array, ""]  # non-finite fit: the old policy was kept
    ess: Float[Array, ""]  # effective sample size 1/Σd² of the weights
    trace_sigma: Float[Array, ""]  # trace of the policy's Σ after the update


USES = ("policy", "creps")  # the groups its runs read (their numerics are hashed)


def init(static: Static, hyper: Hyper, task: Task) -> State:
    """W = 0 but the constant feature's column = the initial mean; Σ = σ0² I."""
    return State(policy.init(task.initial_mean, static.features.n_features, hyper.policy.sigma0))


def update(static: Static, hyper: Hyper, state: State, batch: Batch, key) -> tuple[State, Info]:
    """The last N_upd samples as the training set (docs/algorithms.md §2), then ``reps_update``."""
    h, n_upd = batch.history, static.n_samples_per_update
    start = jnp.maximum(h.n - n_upd, 0)
    idx = start + jnp.arange(n_upd, dtype=jnp.int32)
    pol, info = reps_update(static, hyper, state.policy, batch, idx, idx < h.n)
    return State(pol), info


def value_features(
    static: Static,
    s_t: Float[Array, "n M"],
    phi_t: Float[Array, "n F"],
    mask: Bool[Array, " n"],
    epsilon: Float[Array, ""],
) -> Float[Array, "n G"]:
    """φ_V, the features of the dual's value baseline V(s) = νᵀφ_V(s) (docs/algorithms.md
    §2): the policy's ``phi_t``, and with ``value_features = "policy+nystroem"`` beside
    them the Nyström features of ``reps_dual.VALUE_NYSTROEM`` without their constant
    (unless the policy's features are Nyström features already). The extra columns are
    zero (so the dual drops them) where the training set has too few samples for ε:
    fewer than G · exp(ε + VALUE_MARGIN) for G columns."""
    if static.creps.value_features == "policy" or static.features.name == "nystroem":
        return phi_t
    spec = features.FeatureSpec("nystroem", static.features.n_context_dims, **creps.VALUE_NYSTROEM)
    params = features.init(spec, jax.random.key(0), s_t.dtype)
    extra = jax.vmap(lambda s: features.apply(spec, params, s))(s_t)[:, 1:]
    n_columns = phi_t.shape[1] + extra.shape[1]
    dtype = s_t.dtype
    room = n_columns * jnp.exp(jnp.asarray(epsilon, dtype) + creps.VALUE_MARGIN)
    enough = jnp.sum(mask).astype(dtype) >= room
    return jnp.concatenate([phi_t, jnp.where(enough, extra, 0.0)], axis=1)


def reps_update(
    static: Static,
    hyper: Hyper,
    old: policy.PolicyState,
    batch: Batch,
    idx: Int[Array, " n"],
    mask: Bool[Array, " n"],
) -> tuple[policy.PolicyState, Info]:
    """Solve the dual on history rows ``idx`` (where ``mask``) and refit the policy.

    Non-finite rewards leave the training set; a non-finite fit keeps ``old``.
    """
    h = batch.history
    s_t, theta_t, r_t = h.s[idx], h.theta[idx], h.r[idx]
    mask = mask & jnp.isfinite(r_t)
    r_t = jnp.where(mask, r_t, 0.0)
    phi_t = jax.vmap(lambda s: features.apply(static.features, batch.feature_params, s))(s_t)
    c = hyper.creps
    sol, info = creps.solve_dual(
        r_t,
        value_features(static, s_t, phi_t, mask, c.epsilon),
        mask,
        c.epsilon,
        c.eta_min,
        static.creps.dual_iters,
        static.creps.eta_floor,
    )
    p = hyper.policy
    fitted = policy.fit(
        phi_t, theta_t, sol.d, old, p.ridge, static.policy.covariance_mean, p.ridge_constant
    )
    ok = jnp.all(jnp.isfinite(fitted.W)) & jnp.all(jnp.isfinite(jnp.linalg.cholesky(fitted.Sigma)))
    new = jax.tree.map(lambda a, b: jnp.where(ok, a, b), fitted, old)
    return new, Info(
        eta=sol.eta,
        kl=info.kl,
        dual_residual=info.residual,
        dual_iters=info.n_iter,
        update_failed=~ok,
        ess=1.0 / jnp.sum(sol.d**2),
        trace_sigma=jnp.trace(new.Sigma),
    )
