"""What the learner knows of a task, and the episodes it has seen.

``Task`` is the part of an environment that learning needs: the context and
parameter boxes and the initial mean, as arrays (no reward function, no test grid),
so that the batched runner and the ask/tell learner share it. ``History`` holds
every episode of a run in fixed-capacity buffers (static shapes under jit).

Example:
    >>> import jax.numpy as jnp
    >>> h = empty_history(4, 1, 2, jnp.result_type(float))
    >>> h = append(h, jnp.ones((2, 1)), jnp.zeros((2, 2)), jnp.array([1.0, 2.0]))
    >>> int(h.n), h.r.tolist()
    (2, [1.0, 2.0, 0.0, 0.0])
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int


class Task(NamedTuple):
    context_low: Float[Array, " M"]  # the raw context box
    context_high: Float[Array, " M"]
    action_low: Float[Array, " N"]  # the parameter box (samples are clipped to it)
    action_high: Float[Array, " N"]
    initial_mean: Float[Array, " N"]


def task_of(env, dtype) -> Task:
    """An environment's boxes and initial mean as ``dtype`` arrays."""
    c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return Task(
        c(env.context_low),
        c(env.context_high),
        c(env.action_low),
        c(env.action_high),
        c(env.initial_mean),
    )


def raw(task: Task, u: Float[Array, "... M"]) -> Float[Array, "... M"]:
    """Normalised contexts [0, 1]^M -> raw contexts (docs/algorithms.md §0)."""
    return task.context_low + u * (task.context_high - task.context_low)


def normalise(task: Task, s: Float[Array, "... M"]) -> Float[Array, "... M"]:
    """Raw contexts -> [0, 1]^M."""
    return (s - task.context_low) / (task.context_high - task.context_low)


class History(NamedTuple):
    s: Float[Array, "cap M"]  # normalised contexts
    theta: Float[Array, "cap N"]  # clipped parameters
    r: Float[Array, " cap"]  # rewards (non-finite ones are kept and masked by readers)
    n: Int[Array, ""]  # episodes stored


def empty_history(capacity: int, n_context_dims: int, n_action_dims: int, dtype) -> History:
    """No episode yet."""
    return History(
        jnp.zeros((capacity, n_context_dims), dtype),
        jnp.zeros((capacity, n_action_dims), dtype),
        jnp.zeros((capacity,), dtype),
        jnp.zeros((), jnp.int32),
    )


def append(h: History, u, theta, r) -> History:
    """The batch (u [B, M], θ [B, N], r [B]) stored after the last episode."""
    return History(
        jax.lax.dynamic_update_slice(h.s, u, (h.n, jnp.int32(0))),
        jax.lax.dynamic_update_slice(h.theta, theta, (h.n, jnp.int32(0))),
        jax.lax.dynamic_update_slice(h.r, r, (h.n,)),
        h.n + r.shape[0],
    )


class Batch(NamedTuple):
    """What a method's update sees after a batch of episodes."""

    history: History  # every episode so far; the batch is its last update_every rows
    feature_params: Any  # the feature map's parameters (features.init)
    upper: Any  # PUBSVE's V̂ on the history (where ``static.needs_upper``), else None
    kernel_width: Any  # γ of that fit, shared with the SVR, else None
    task: Task  # the boxes (to map the history's normalised contexts back to raw ones)
