"""aC-CMA-ES, variant (a): C-CMA-ES ranking the last N episodes by the normalised
reward r̄ = (r − r̃(s)) / (V̂(s) − r̃(s)) of aC-REPS (docs/algorithms.md §5, §9) instead of the
polynomial baseline's advantage. V̂ is PUBSVE's upper boundary, r̃ the SVR's reward
level (refitted as in aC-REPS). Variant (b), ``accmaes_draw``, also draws the N
samples from the whole history by aC-REPS's softmax.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jcps.core import policy
from jcps.core import training_set as kernels
from jcps.core.episodes import Batch, Task
from jcps.core.params import Hyper, Static
from jcps.methods import acreps, ccmaes

DRAW = False  # variant (a): the last N episodes


class State(NamedTuple):
    policy: policy.PolicyState
    C: Float[Array, "n n"]
    var: Float[Array, ""]
    p_sigma: Float[Array, " n"]
    p_c: Float[Array, " n"]
    g: Int[Array, ""]
    svr_index: Int[Array, " S"]  # the SVR's reservoir (as aC-REPS's)
    svr_beta: Float[Array, " S"]


class Info(NamedTuple):
    sigma: Float[Array, ""]
    h_sigma: Float[Array, ""]
    p_sigma_norm: Float[Array, ""]
    update_failed: Bool[Array, ""]
    trace_sigma: Float[Array, ""]
    svr_kkt: Float[Array, ""]


check = ccmaes.check


# aC-REPS's normalisation (its hash has carried the C-REPS dual's version since it
# was written) and C-CMA-ES's update.
USES = (*acreps.USES, *ccmaes.USES[1:])


def init(static: Static, hyper: Hyper, task: Task) -> State:
    reservoir = acreps.init(static, hyper, task)
    cma = ccmaes.init(static, hyper, task)._asdict()
    return State(**cma, svr_index=reservoir.svr_index, svr_beta=reservoir.svr_beta)


def update(static: Static, hyper: Hyper, state: State, batch: Batch, key, draw: bool = DRAW):
    """Normalise the history's rewards, take the training set, ``cma_update``."""
    key_reservoir, key_draw = jax.random.split(key)
    r_bar, hist_ok, (index, beta, kkt) = acreps.normalised_rewards(
        static, hyper, state, batch, key_reservoir
    )
    N = static.update_every
    if draw:
        idx, mask = kernels.select(key_draw, r_bar, hist_ok, hyper.acreps.tau, N)
    else:
        idx = batch.history.n - N + jnp.arange(N, dtype=jnp.int32)
        mask = hist_ok[idx]
    # C-CMA-ES's fields by name: the state is C-CMA-ES's plus the SVR's reservoir.
    cma = ccmaes.State(**{k: getattr(state, k) for k in ccmaes.State._fields})
    cma, info = ccmaes.cma_update(static, hyper, cma, batch, idx, mask, r_bar[idx])
    return State(**cma._asdict(), svr_index=index, svr_beta=beta), Info(*info, svr_kkt=kkt)
