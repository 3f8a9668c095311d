"""Context selection as a non-stationary bandit (paper §5; docs/algorithms.md §6).

Discounted UCB (Garivier & Moulines 2008), one arm per training context:

    N_i = Σ_{u<t} γ^{t−1−u} 1[I_u = i],   n = Σ_i N_i,
    X_i = Σ_{u<t} γ^{t−1−u} ρ_u 1[I_u = i] / N_i,
    I_t = argmax_i  X_i + 2B sqrt(ξ log n / N_i),

every arm played once first (in order). Round robin, the baseline, sits behind the
same ``init / select / update`` interface. Pure functions over a NamedTuple state;
γ, B, ξ are traced (vmappable) hyperparameters.

Intrinsic rewards (Fabisch & Metzen 2014) that cost little:
``monotonic_progress`` (max(0, r − baseline), the paper's choice with the PUBSVE
V̂ as baseline), ``one_step_progress`` (r − previous reward in this context) and
``best_reward`` (max(0, r − best reward so far in this context)).

Example:
    >>> import jax.numpy as jnp
    >>> state = init(3)
    >>> arms = []
    >>> for rho in [0.0, 1.0, 0.0, 1.0]:
    ...     arm = select(state, DUCB())
    ...     arms.append(int(arm))
    ...     state = update(state, arm, rho, DUCB())
    >>> arms
    [0, 1, 2, 1]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jcps.core.params import Params, positive_ints

STRATEGIES = ("active", "round_robin")


INTRINSIC_REWARDS = ("monotonic_progress", "best_reward", "one_step_progress")


class BanditState(NamedTuple):
    N: Float[Array, " K"]  # discounted play counts
    S: Float[Array, " K"]  # discounted sums of intrinsic rewards
    t: Int[Array, ""]  # rounds played
    last: Float[Array, " K"]  # the last extrinsic reward per arm (NaN: none yet)
    best: Float[Array, " K"]  # the best extrinsic reward per arm (NaN: none yet)


class DUCB(NamedTuple):
    """Traced hyperparameters of discounted UCB (the paper's values as defaults)."""

    gamma: Float[Array, ""] | float = 0.99
    B: Float[Array, ""] | float = 10.0
    xi: Float[Array, ""] | float = 1e-4


@dataclass(frozen=True)
class BanditSettings:
    n_training_contexts: int = 17  # K, evenly spaced over the box (a grid for M > 1)
    intrinsic_reward: str = "monotonic_progress"  # ρ: beyond V̂ (the paper), or others

    def __post_init__(self):
        positive_ints(self, "", ("n_training_contexts",))
        if self.intrinsic_reward not in INTRINSIC_REWARDS:
            raise ValueError(
                f"unknown intrinsic_reward {self.intrinsic_reward!r}; "
                f"choose one of {INTRINSIC_REWARDS}"
            )


PARAMS = Params(
    "bandit",
    hyper=DUCB,
    hyper_prefix="ducb_",
    rules={
        "gamma": (lambda v: (v > 0) & (v <= 1), "in (0, 1]"),
        "B": (lambda v: v >= 0, ">= 0"),
        "xi": (lambda v: v >= 0, ">= 0"),
    },
    settings=BanditSettings,
    labels={"ducb_gamma": "D-UCB γ", "ducb_B": "D-UCB B", "ducb_xi": "D-UCB ξ"},
)


def init(n_arms: int, dtype=None) -> BanditState:
    """No arm played yet."""
    dtype = dtype or jnp.result_type(float)
    zeros, none = jnp.zeros(n_arms, dtype), jnp.full(n_arms, jnp.nan, dtype)
    return BanditState(zeros, zeros, jnp.zeros((), jnp.int32), none, none)


def ucb(state: BanditState, hyper: DUCB) -> Float[Array, " K"]:
    """X_i + 2B sqrt(ξ log n / N_i) (docs/algorithms.md §6); +inf for arms never played."""
    n = jnp.sum(state.N)
    played = state.N > 0
    N = jnp.where(played, state.N, 1.0)
    bonus = 2 * hyper.B * jnp.sqrt(hyper.xi * jnp.log(jnp.maximum(n, 1.0)) / N)
    return jnp.where(played, state.S / N + bonus, jnp.inf)


def select(state: BanditState, hyper: DUCB, strategy: str = "active") -> Int[Array, ""]:
    """The arm of the next round: D-UCB (``active``) or ``round_robin``."""
    n_arms = state.N.shape[0]
    in_order = (state.t % n_arms).astype(jnp.int32)
    if strategy == "round_robin":
        return in_order
    if strategy != "active":
        raise ValueError(f"unknown context selection {strategy!r}; choose one of {STRATEGIES}")
    # Every arm once first, in order; then the largest upper confidence bound.
    return jnp.where(state.t < n_arms, in_order, jnp.argmax(ucb(state, hyper)).astype(jnp.int32))


def update(state: BanditState, arm, reward, hyper: DUCB, extrinsic=None) -> BanditState:
    """Discount every arm by γ, then credit the intrinsic ``reward`` to ``arm``;
    ``extrinsic`` (the task's reward) updates the arm's last and best reward."""
    hit = jnp.arange(state.N.shape[0], dtype=jnp.int32) == jnp.asarray(arm, jnp.int32)
    last, best = state.last, state.best
    if extrinsic is not None:
        last = jnp.where(hit, extrinsic, last)
        best = jnp.where(hit, jnp.fmax(best, extrinsic), best)  # fmax: NaN means none
    return BanditState(
        hyper.gamma * state.N + hit.astype(state.N.dtype),
        hyper.gamma * state.S + jnp.where(hit, reward, 0.0),
        state.t + 1,
        last,
        best,
    )


def intrinsic_reward(kind: str, r, arm, state: BanditState, upper):
    """ρ of an episode with reward ``r`` in ``arm``'s context (0 without a baseline yet).

    ``monotonic_progress`` uses ``upper`` (the PUBSVE V̂(s), the paper's choice);
    ``best_reward`` and ``one_step_progress`` the arm's own best and last reward.
    """
    if kind == "monotonic_progress":
        return monotonic_progress(r, upper)
    if kind == "best_reward":
        rho = best_reward(r, state.best[arm])
    elif kind == "one_step_progress":
        rho = one_step_progress(r, state.last[arm])
    else:
        raise ValueError(f"unknown intrinsic reward {kind!r}; choose one of {INTRINSIC_REWARDS}")
    return jnp.where(jnp.isnan(rho), 0.0, rho)


def monotonic_progress(r, baseline):
    """ρ = max(0, r − baseline): progress beyond the baseline (V̂(s) in the paper)."""
    return jnp.maximum(0.0, r - baseline)


def one_step_progress(r, previous):
    """ρ = r − the previous reward in the same context."""
    return r - previous


def best_reward(r, best_so_far):
    """ρ = max(0, r − the best reward so far in the same context)."""
    return jnp.maximum(0.0, r - best_so_far)
