"""aC-REPS (paper §4; docs/algorithms.md §5) as a method: C-REPS on a training set of N_upd samples
drawn from the whole history by a softmax over normalised rewards.

r̄ = (r − r̃(s)) / (V̂(s) − r̃(s)): V̂ is PUBSVE's upper boundary (fitted by the runner,
``jcps.engine.upper``, and handed over in the batch), r̃ an ε-SVR's reward level, refitted
after every batch on a uniform reservoir subsample of the history and warm-started.
The kernels are ``jcps.core.training_set`` (normalisation, draw, reservoir) and ``jcps.core.svr``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jcps.core import kernels, policy, pubsve, svr
from jcps.core import training_set as acreps
from jcps.core.episodes import Batch, Task
from jcps.core.params import Hyper, Params, Static
from jcps.methods import creps


class State(NamedTuple):
    policy: policy.PolicyState
    svr_index: Int[Array, " S"]  # history rows of the SVR's reservoir subsample (−1: none)
    svr_beta: Float[Array, " S"]  # warm start of the SVR dual


class Info(NamedTuple):
    eta: Float[Array, ""]
    kl: Float[Array, ""]
    dual_residual: Float[Array, ""]
    dual_iters: Float[Array, ""]
    update_failed: Bool[Array, ""]
    ess: Float[Array, ""]
    trace_sigma: Float[Array, ""]
    svr_kkt: Float[Array, ""]  # the SVR fit's KKT violation


class AcrepsHyper(NamedTuple):
    tau: float = 10.0  # softmax temperature of the training-set draw


PARAMS = Params(
    "acreps", hyper=AcrepsHyper, rules={"tau": (lambda v: v >= 0, ">= 0")}, labels={"tau": "τ"}
)
# V̂ (PUBSVE) and r̃ (the SVR) normalise the rewards; the draw reads τ.
USES = (*creps.USES, "acreps", "pubsve", "svr")


def _reservoir_size(static: Static) -> int:
    return min(static.svr.max_samples, static.history_capacity)  # never beyond the history


def init(static: Static, hyper: Hyper, task: Task) -> State:
    """C-REPS's initial policy and an empty reservoir."""
    n_svr, dtype = _reservoir_size(static), task.initial_mean.dtype
    pol = creps.init(static, hyper, task).policy
    return State(pol, jnp.full(n_svr, -1, jnp.int32), jnp.zeros(n_svr, dtype))


def _landmarks(static: Static, dtype):
    """The SVR's Nyström landmarks: a grid over the box (None: the exact kernel)."""
    n_landmarks, M = static.svr.landmarks, static.features.n_context_dims
    if n_landmarks == 0:
        return None
    if n_landmarks < 0:
        n_landmarks = svr.default_landmarks(M)
    return kernels.box_grid(n_landmarks, M, dtype)


def update(static: Static, hyper: Hyper, state: State, batch: Batch, key) -> tuple[State, Info]:
    """Refit the SVR, normalise every reward, draw the training set, ``reps_update``."""
    key_reservoir, key_draw = jax.random.split(key)
    r_bar, hist_ok, level = normalised_rewards(static, hyper, state, batch, key_reservoir)
    idx, mask = acreps.select(
        key_draw, r_bar, hist_ok, hyper.acreps.tau, static.n_samples_per_update
    )
    pol, info = creps.reps_update(static, hyper, state.policy, batch, idx, mask)
    index, beta, kkt = level
    return State(pol, index, beta), Info(*info, svr_kkt=kkt)


def normalised_rewards(static: Static, hyper: Hyper, state, batch: Batch, key):
    """r̄ of every history row (docs/algorithms.md §5) after the SVR's refit on its reservoir.

    ``state`` has ``svr_index`` and ``svr_beta`` (aC-REPS's, or any method that keeps
    them). Returns r̄ [cap], which rows are real finite episodes, and the SVR's new
    (reservoir index, warm start, KKT violation).
    """
    h, ue, cap = batch.history, static.update_every, static.history_capacity
    dtype, M = h.r.dtype, static.features.n_context_dims
    index, changed = acreps.reservoir(key, state.svr_index, h.n - ue, ue)
    valid = (index >= 0) & jnp.isfinite(h.r[jnp.maximum(index, 0)])
    rows = jnp.maximum(index, 0)
    y = jnp.where(valid, h.r[rows], 0.0)
    level, s_info = svr.fit(
        h.s[rows],
        y,
        valid,
        batch.kernel_width,
        hyper.svr.C,
        hyper.svr.epsilon,
        static.svr.iters,
        jnp.where(changed, 0.0, state.svr_beta),
        _landmarks(static, dtype),
    )
    hist_ok = (jnp.arange(cap, dtype=jnp.int32) < h.n) & jnp.isfinite(h.r)
    r_hist = jnp.where(hist_ok, h.r, 0.0)
    # r̃ over the whole history in blocks: a [cap, S] kernel would not fit.
    block = min(cap, 1024)
    n_blocks = -(-cap // block)
    s_pad = jnp.zeros((n_blocks * block, M), dtype).at[:cap].set(h.s)
    level_hist = jax.lax.map(
        lambda sb: svr.predict(level, sb), s_pad.reshape(n_blocks, block, M)
    ).reshape(-1)[:cap]
    r_bar = acreps.normalised_rewards(r_hist, pubsve.predict(batch.upper, h.s), level_hist, hist_ok)
    return r_bar, hist_ok, (index, level.beta, s_info.kkt_violation)
