"""C-CMA-ES: contextual covariance matrix adaptation (Abdolmaleki et al. 2017, IJCAI,
"Contextual Covariance Matrix Adaptation Evolution Strategies"), in the variant of
the authors' library, as docs/algorithms.md §9 fixes it.

The training set is the last N = ``update_every`` episodes. Advantages are rewards
minus a context-dependent baseline (ridge regression on the degree-2 polynomial
features of the raw context, intercept unpenalised); the better half gets the
CMA-ES log-rank weights; the linear-Gaussian policy's mean W φ(s) is refitted by
weighted ridge regression; the evolution paths follow the mean's change at the mean
context φ̄, and the covariance Σ = σ² C gets CMA-ES's rank-one and rank-μ updates
with the h_σ stall correction and a step size capped at a factor e^0.6 per update.
Constants (D = n + M, μ = ⌊N/2⌋; ``constants``) are listed with their sources in
docs/decisions.md, "C-CMA-ES".

``cma_update`` is the update on a given training set and score (the advantage A or,
in aC-CMA-ES, the normalised reward r̄): ``jcps.methods.accmaes`` calls it.

Example:
    >>> k = constants(n=2, M=1, N=10)
    >>> round(k.mu_eff, 4), round(k.c_sigma, 4)
    (3.1673, 0.4627)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jcps.core import episodes, features, policy
from jcps.core.episodes import Batch, Task
from jcps.core.kernels import full_precision
from jcps.core.params import Hyper, Params, Static

VERSION = 1  # bumped when a change of code alters this update's results
STEP_CAP = 0.6  # log of the largest step-size factor per update (docs/algorithms.md §9 step 8)


class State(NamedTuple):
    policy: policy.PolicyState  # W and Σ = σ² C
    C: Float[Array, "n n"]  # the covariance's shape
    var: Float[Array, ""]  # σ², the step size squared
    p_sigma: Float[Array, " n"]  # the step-size path
    p_c: Float[Array, " n"]  # the covariance path
    g: Int[Array, ""]  # updates done


class Info(NamedTuple):
    sigma: Float[Array, ""]  # the step size σ after the update
    h_sigma: Float[Array, ""]  # 1: the covariance path was updated; 0: it stalled
    p_sigma_norm: Float[Array, ""]  # ‖p_σ‖ after the update
    update_failed: Bool[Array, ""]  # non-finite update: the old state was kept
    trace_sigma: Float[Array, ""]  # trace of Σ = σ² C after the update


class Constants(NamedTuple):
    """The CMA-ES constants for n parameters, M context dims and N samples (§9)."""

    weights: np.ndarray  # [N]: log-rank weights of the μ best, 0 beyond; Σ = 1
    mu_eff: float
    c_1: float
    c_mu: float
    c_c: float
    c_sigma: float
    d_sigma: float
    chi_n: float


def constants(n: int, M: int, N: int) -> Constants:
    """Weights and learning rates from the total dimension D = n + M (docs/algorithms.md §9)."""
    D, mu = n + M, N // 2
    k = np.arange(1, N + 1)
    w = np.where(k <= mu, np.log(mu + 0.5) - np.log(k), 0.0)
    w = w / w.sum()
    mu_eff = float(1.0 / np.sum(w**2))
    c_1 = 2.0 / ((D + 1.3) ** 2 + mu_eff)
    c_mu = min(1.0 - c_1, 2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((D + 2.0) ** 2 + mu_eff))
    c_c = (4.0 + mu_eff / D) / (4.0 + D + 2.0 * mu_eff / D)
    c_sigma = (mu_eff + 2.0) / (D + mu_eff + 5.0)
    d_sigma = 1.0 + 2.0 * max(0.0, math.sqrt((mu_eff - 1.0) / (D + 1.0)) - 1.0) + c_sigma
    d_sigma += math.log(M + 1.0)  # the contextual version's extra damping
    chi_n = math.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n**2))
    return Constants(w, float(mu_eff), c_1, c_mu, c_c, c_sigma, d_sigma, chi_n)


def check(static: Static) -> None:
    """μ = ⌊N/2⌋ ≥ 1: N = update_every must be at least 2."""
    if static.update_every < 2:
        raise ValueError(
            f"C-CMA-ES ranks the best half of N = update_every samples: update_every "
            f"must be >= 2, got {static.update_every}"
        )


PARAMS = Params("ccmaes", versioned=True)  # no values of its own; σ0 and λ are the policy's
USES = ("policy", "ccmaes")


def init(static: Static, hyper: Hyper, task: Task) -> State:
    """W's constant column = the initial mean; C = I, σ² = σ0², paths 0."""
    pol = policy.init(task.initial_mean, static.features.n_features, hyper.policy.sigma0)
    n, dtype = task.initial_mean.shape[0], task.initial_mean.dtype
    zeros = jnp.zeros(n, dtype)
    var = jnp.asarray(hyper.policy.sigma0, dtype) ** 2
    return State(pol, jnp.eye(n, dtype=dtype), var, zeros, zeros, jnp.zeros((), jnp.int32))


def update(static: Static, hyper: Hyper, state: State, batch: Batch, key) -> tuple[State, Info]:
    """The last N = ``update_every`` episodes, ranked by their advantages."""
    h, N = batch.history, static.update_every
    idx = h.n - N + jnp.arange(N, dtype=jnp.int32)
    mask = jnp.isfinite(h.r[idx])
    s_raw = episodes.raw(batch.task, h.s[idx])
    advantage = advantages(s_raw, jnp.where(mask, h.r[idx], 0.0), mask, hyper.policy.ridge)
    return cma_update(static, hyper, state, batch, idx, mask, advantage)


@full_precision
def advantages(
    s_raw: Float[Array, "N M"], r: Float[Array, " N"], mask, ridge
) -> Float[Array, " N"]:
    """A = R − baseline(s): ridge regression on [1, degree-2 monomials of s] (no
    penalty on the intercept), fitted and evaluated on the unmasked samples."""
    M = s_raw.shape[1]
    X = jax.vmap(lambda s: features.apply(features.FeatureSpec("quadratic", M), None, s))(s_raw)
    Xm = jnp.where(mask[:, None], X, 0.0)
    penalty = jnp.full(X.shape[1], ridge, X.dtype).at[0].set(0.0)
    beta = jnp.linalg.solve(Xm.T @ Xm + jnp.diag(penalty), Xm.T @ jnp.where(mask, r, 0.0))
    return jnp.where(mask, r - X @ beta, 0.0)


@full_precision
def cma_update(
    static: Static,
    hyper: Hyper,
    state: State,
    batch: Batch,
    idx: Int[Array, " N"],
    mask: Bool[Array, " N"],
    score: Float[Array, " N"],
) -> tuple[State, Info]:
    """docs/algorithms.md §9's steps 2–8 on history rows ``idx`` ranked by ``score`` (higher is
    better; masked rows get no weight). A non-finite result keeps the old state."""
    h, W = batch.history, state.policy.W
    n, N = W.shape[0], idx.shape[0]
    k = constants(n, static.features.n_context_dims, N)
    dtype = W.dtype
    phi = jax.vmap(lambda s: features.apply(static.features, batch.feature_params, s))(h.s[idx])
    theta = h.theta[idx]
    # The k-th best gets w_k; masked rows rank last and their weight is dropped.
    order = jnp.argsort(-jnp.where(mask, score, -jnp.inf))
    w = jnp.zeros(N, dtype).at[order].set(jnp.asarray(k.weights, dtype))
    w = jnp.where(mask, w, 0.0)
    w = w / jnp.sum(w)
    sigma = jnp.sqrt(state.var)
    phi_bar = jnp.sum(jnp.where(mask[:, None], phi, 0.0), axis=0) / jnp.sum(mask).astype(dtype)
    m_old = W @ phi_bar
    Y = (theta - phi @ W.T) / sigma  # step 2, with the old W and σ
    A = (phi * w[:, None]).T @ phi + hyper.policy.ridge * jnp.eye(phi.shape[1], dtype=dtype)
    W_new = jnp.linalg.solve(A, (phi * w[:, None]).T @ theta).T  # step 3
    delta = (W_new @ phi_bar - m_old) / sigma  # step 4
    evals, evecs = jnp.linalg.eigh(state.C)
    inv_sqrt_C = (evecs / jnp.sqrt(jnp.maximum(evals, 1e-30))) @ evecs.T
    rate_sigma = math.sqrt(k.c_sigma * (2 - k.c_sigma) * k.mu_eff)
    p_sigma = (1 - k.c_sigma) * state.p_sigma + rate_sigma * (inv_sqrt_C @ delta)
    g = state.g + 1
    norm2 = jnp.sum(p_sigma**2)
    stall = norm2 / n / jnp.sqrt(1 - (1 - k.c_sigma) ** (2 * g.astype(dtype)))
    h_sigma = (stall < 2 + 4 / (n + 1)).astype(dtype)  # step 5
    p_c = (1 - k.c_c) * state.p_c + h_sigma * math.sqrt(k.c_c * (2 - k.c_c) * k.mu_eff) * delta
    c_1a = k.c_1 * (1 - (1 - h_sigma) * k.c_c * (2 - k.c_c))  # step 7
    rank_mu = (Y * w[:, None]).T @ Y
    C = (1 - c_1a - k.c_mu) * state.C + k.c_mu * rank_mu + k.c_1 * jnp.outer(p_c, p_c)
    C = 0.5 * (C + C.T)
    log_step = jnp.minimum(STEP_CAP, (k.c_sigma / k.d_sigma) * (jnp.sqrt(norm2) / k.chi_n - 1))
    var = state.var * jnp.exp(log_step) ** 2  # step 8
    new = State(policy.PolicyState(W_new, var * C), C, var, p_sigma, p_c, g)
    leaves = jax.tree.leaves(new)
    ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves])) & jnp.any(mask)
    ok = ok & jnp.all(jnp.isfinite(jnp.linalg.cholesky(new.policy.Sigma)))
    kept = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, state)
    return kept, Info(
        sigma=jnp.sqrt(kept.var),
        h_sigma=h_sigma,
        p_sigma_norm=jnp.sqrt(jnp.sum(kept.p_sigma**2)),
        update_failed=~ok,
        trace_sigma=jnp.trace(kept.policy.Sigma),
    )
