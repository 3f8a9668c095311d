"""The contract between environments and the runner.

An environment is a task description plus one pure, single-instance reward
function ``reward_fn(s_raw, a) -> r``; the runner vmaps it. Environments never
import algorithms (STYLE: data flows one way).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class Env:
    """A contextual task: context and action boxes, reward and test grid.

    Attributes:
        name: the benchmark's name.
        context_low, context_high: the raw context box [M] (contexts are sampled
            uniformly from it and normalised onto [0, 1]^M for the learner).
        action_low, action_high: the action box [N]; actions are clipped to it.
        initial_mean: the initial policy mean [N].
        test_contexts: raw test contexts [T, M].
        test_optimum: V(s) = max_a r(a, s) at the test contexts [T].
        reward_fn: pure function (s_raw [M], a [N]) -> r [], jit- and vmap-able.
        params: the benchmark's parameters (for plots and references).
        figure_data: optional () -> {file stem: {name: array}}: what the benchmark's
            own figures need (a landscape, a terrain), written by the sweep into the
            results folder, so that figures never compute.
    """

    name: str
    context_low: np.ndarray
    context_high: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    initial_mean: np.ndarray
    test_contexts: np.ndarray
    test_optimum: np.ndarray
    reward_fn: Callable[..., Any]
    params: Any = field(default=None)
    figure_data: Callable[[], dict[str, dict[str, np.ndarray]]] | None = field(default=None)

    @property
    def n_context_dims(self) -> int:
        return int(self.context_low.shape[0])

    @property
    def n_action_dims(self) -> int:
        return int(self.action_low.shape[0])

    def check_contexts(self, s) -> np.ndarray:
        """Eager validation of user-given raw contexts: shape and box."""
        return check_contexts(self.name, self.context_low, self.context_high, s)


def check_contexts(name: str, low: np.ndarray, high: np.ndarray, s) -> np.ndarray:
    """Raw contexts [B, M] (or one [M]) checked against the box [low, high]: shape,
    finiteness and range, with an error that names the value."""
    s = np.asarray(s, dtype=float)
    if s.ndim == 1:
        s = s[None, :]
    if s.ndim != 2 or s.shape[1] != low.shape[0]:
        raise ValueError(
            f"{name}: contexts must have {low.shape[0]} dimension(s), "
            f"got an array of shape {np.shape(s)}"
        )
    if not np.all(np.isfinite(s)):
        raise ValueError(f"{name}: non-finite context {s[~np.isfinite(s)][0]}")
    bad = (s < low) | (s > high)
    if np.any(bad):
        i = np.argwhere(bad)[0]
        raise ValueError(
            f"{name}: context value {s[tuple(i)]} lies outside the box [{low[i[1]]}, {high[i[1]]}]"
        )
    return s
