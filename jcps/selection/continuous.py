"""Continuous active context selection (issue 20; the paper's outlook): the next
context anywhere in the box, without a discretisation into training contexts.

A discounted Nadaraya–Watson model of the intrinsic reward ρ = max(0, r − V̂(s))
(the paper's monotonic progress beyond PUBSVE's upper boundary) over contexts
replaces the bandit's per-arm statistics. With k(s, s') = exp(−w‖s − s'‖²) on
normalised contexts and episode j's discount γ^{t−1−j} (D-UCB's γ):

    N(s) = Σ_j γ^{t−1−j} k(s, s_j) / m(s),   n = Σ_j γ^{t−1−j},
    X(s) = Σ_j γ^{t−1−j} k(s, s_j) ρ_j / Σ_j γ^{t−1−j} k(s, s_j),
    UCB(s) = X(s) + 2B √(ξ log n / N(s))          (D-UCB's bound, soft counts N(s)),

where m(s) is the kernel's mass inside the box relative to the centre's (``box_mass``:
without it a uniform history looks sparser at the edges, which then get over-sampled).

and the next context is the candidate of largest UCB among ``n_candidates`` drawn
uniformly from the box for this episode. It is D-UCB with arms that are everywhere:
with one arm per training context and a kernel that is 1 at its own arm and 0 at
the others, N, X and the bound are the bandit's (for arms inside the box; m(s)
doubles the soft count of an arm on its edge). The model remembers the last
``memory`` episodes (a ring buffer; with γ = 0.99 an episode 1,000 back weighs 4e-5).
Fixed shapes, pure functions, vmappable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from jcps.core import bandit, pubsve
from jcps.core.kernels import rbf
from jcps.core.params import Hyper, Params, Static, positive_ints

BATCHED = False


class ContinuousHyper(NamedTuple):
    width: float = 100.0  # RBF width w of the progress model on normalised contexts


@dataclass(frozen=True)
class ContinuousSettings:
    candidates: int = 256  # uniform candidate contexts per episode
    memory: int = 1000  # episodes the progress model remembers (a ring buffer)

    def __post_init__(self):
        positive_ints(self, "continuous_", ("candidates", "memory"))


PARAMS = Params(
    "continuous",
    hyper=ContinuousHyper,
    hyper_prefix="continuous_",
    rules={"width": (lambda v: v > 0, "> 0")},
    settings=ContinuousSettings,
    settings_prefix="continuous_",
)


class State(NamedTuple):
    s: Float[Array, "L M"]  # the remembered episodes' normalised contexts
    rho: Float[Array, " L"]  # their intrinsic rewards
    weight: Float[Array, " L"]  # their discount γ^{t−1−j} (0: an empty slot)
    t: Int[Array, ""]  # episodes observed


class Info(NamedTuple):
    rho_positive: Float[Array, ""]  # fraction of the batch's episodes with ρ > 0
    rho_mean: Float[Array, ""]  # their mean ρ
    context_spread: Float[Array, ""]  # std of the batch's chosen contexts (mean over axes)


def check(static: Static) -> None:
    """Only the paper's monotonic progress is defined away from fixed arms."""
    if static.bandit.intrinsic_reward != "monotonic_progress":
        raise ValueError(
            "context_selection 'continuous' uses intrinsic_reward 'monotonic_progress' "
            f"(the others compare with an arm's own past), got "
            f"{static.bandit.intrinsic_reward!r}"
        )


USES = ("bandit", "pubsve", "continuous")  # D-UCB's γ, B, ξ; V̂ for ρ; its own model


def init(static: Static, dtype) -> State:
    L, M = static.continuous.memory, static.features.n_context_dims
    zeros = jnp.zeros(L, dtype)
    return State(jnp.zeros((L, M), dtype), zeros, zeros, jnp.zeros((), jnp.int32))


def box_mass(width, s: Float[Array, "C M"]) -> Float[Array, " C"]:
    """∫_box k(s, x) dx relative to the box's centre: 1 inside, down to 2^-M at a
    corner. Dividing the soft counts by it keeps a uniform history from looking
    sparser at the box's edges (which the bound would then over-sample)."""
    r = jnp.sqrt(width)
    mass = jax.scipy.special.erf(r * (1 - s)) + jax.scipy.special.erf(r * s)
    return jnp.prod(mass / (2 * jax.scipy.special.erf(r / 2)), axis=-1)


def ucb(hyper: Hyper, state: State, s: Float[Array, "C M"]) -> Float[Array, " C"]:
    """UCB(s) at the points ``s`` (+inf where nothing was observed nearby)."""
    width = hyper.continuous.width
    k = rbf(width, s, state.s) * state.weight[None, :]
    N = jnp.sum(k, axis=1) / box_mass(width, s)
    n = jnp.sum(state.weight)
    seen = N > 1e-30
    N_safe = jnp.where(seen, N, 1.0)
    K = jnp.sum(k, axis=1)
    mean = (k @ state.rho) / jnp.where(seen, K, 1.0)
    b = hyper.bandit
    bonus = 2 * b.B * jnp.sqrt(b.xi * jnp.log(jnp.maximum(n, 1.0)) / N_safe)
    return jnp.where(seen, mean + bonus, jnp.inf)


def choose(static: Static, hyper: Hyper, state: State, key: jax.Array):
    """The best of ``n_candidates`` uniform candidates under the UCB; ``arm`` is −1
    (no arm). The first episode takes the first candidate (all bounds are +inf)."""
    C, M = static.continuous.candidates, static.features.n_context_dims
    candidates = jax.random.uniform(key, (C, M), state.s.dtype)
    best = jnp.argmax(ucb(hyper, state, candidates))
    return jnp.full((), -1, jnp.int32), candidates[best]


def observe(static: Static, hyper: Hyper, state: State, arm, u, r, upper):
    """Discount the memory by γ and store the episode with its ρ (0 for a non-finite
    reward, and before V̂'s first fit)."""
    baseline = pubsve.predict(upper, u[None])[0]
    rho = jnp.where(jnp.any(upper.mask), bandit.monotonic_progress(r, baseline), 0.0)
    rho = jnp.where(jnp.isfinite(r), rho, 0.0)
    slot = state.t % state.weight.shape[0]
    weight = (hyper.bandit.gamma * state.weight).at[slot].set(1.0)
    new = State(state.s.at[slot].set(u), state.rho.at[slot].set(rho), weight, state.t + 1)
    return new, rho


def info(static: Static, arms, rhos: Float[Array, " B"], contexts=None) -> Info:
    """The batch's ρ statistics (Fig. 5's diagnostics without arms)."""
    spread = jnp.mean(jnp.std(contexts, axis=0)) if contexts is not None else jnp.nan
    return Info(
        rho_positive=jnp.mean((rhos > 0).astype(rhos.dtype)),
        rho_mean=jnp.mean(rhos),
        context_spread=jnp.asarray(spread, rhos.dtype),
    )
