"""A method written outside jcps, as a user would: C-REPS whose KL bound decays,
ε_k = ε · decay^k at the k-th update, with ``decay`` its own traced hyperparameter
(``epsilon_decay`` in experiment files). One module; ``tests/test_plugins.py``
registers it with one line and sweeps it from a TOML file."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jcps.core.params import Params
from jcps.methods import creps


class DecayHyper(NamedTuple):
    decay: float = 1.0  # ε's factor per update


PARAMS = Params(
    "decayed_creps",
    hyper=DecayHyper,
    hyper_prefix="epsilon_",
    rules={"decay": (lambda v: (v > 0) & (v <= 1), "in (0, 1]")},
)
USES = creps.USES


class State(NamedTuple):
    policy: object
    k: jnp.ndarray  # updates done


Info = creps.Info


def init(static, hyper, task) -> State:
    return State(creps.init(static, hyper, task).policy, jnp.zeros((), jnp.int32))


def update(static, hyper, state, batch, key):
    eps = hyper.creps.epsilon * hyper.decayed_creps.decay ** state.k.astype(batch.history.r.dtype)
    decayed = hyper._replace(creps=hyper.creps._replace(epsilon=eps))
    inner, info = creps.update(static, decayed, creps.State(state.policy), batch, key)
    return State(inner.policy, state.k + 1), info
