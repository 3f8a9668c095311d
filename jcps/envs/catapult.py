"""Catapult on hilly terrain (da Silva et al. 2014; paper §4.2; docs/algorithms.md §7.2).

A drag-free shot from (0, 0) with angle θ and speed v follows
y(x) = x tanθ − g x² / (2 v² cos²θ). The terrain is piecewise linear through
``TERRAIN`` and flat beyond its last point. The hit point x_h is the first
intersection of the parabola with the surface at x > 0, found in closed form:
on each segment y = y_k + m_k (x − x_k) the crossing solves
c x² + (m_k − tanθ) x + (y_k − m_k x_k) = 0 with c = g / (2 v² cos²θ); the
smallest root inside its segment wins (vectorised over segments, no loop).

Reward r = −|s − x_h| − 0.5 v; action a = (θ, v) clipped to [0, π/2] × [5, 10];
contexts s ∈ [2, 10].

Inside jit a non-finite action gets the finite penalty ``PENALTY`` (below any
reachable reward), so that one bad sample cannot poison a vmapped sweep; the host-side
``shoot`` raises instead.

Example:
    >>> import jax.numpy as jnp
    >>> round(float(hit_point(jnp.array([jnp.pi / 4, 8.0]))), 2)
    4.51
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jcps.envs.base import Env

TERRAIN = np.array(
    [[0, 0], [2, -0.5], [3, 0.5], [4, 0.25], [5, 2.5], [7, 0], [10, 0.5], [15, 0]], dtype=float
)
GRAVITY = 9.8
THETA_RANGE = (0.0, np.pi / 2)
V_RANGE = (5.0, 10.0)
CONTEXT_RANGE = (2.0, 10.0)
VELOCITY_PENALTY = 0.5
PENALTY = -50.0


def _segments(dtype):
    x0 = jnp.asarray(TERRAIN[:, 0], dtype)
    y0 = jnp.asarray(TERRAIN[:, 1], dtype)
    x1 = jnp.concatenate([x0[1:], jnp.array([jnp.inf], dtype)])
    slope = jnp.concatenate([(y0[1:] - y0[:-1]) / (x0[1:] - x0[:-1]), jnp.zeros(1, dtype)])
    return x0, y0, x1, slope


def hit_point(a):
    """x_h for one action (θ, v), both clipped to their ranges."""
    theta = jnp.clip(a[0], *THETA_RANGE)
    v = jnp.clip(a[1], *V_RANGE)
    cos = jnp.maximum(jnp.cos(theta), 1e-12)
    tan = jnp.sin(theta) / cos
    c = GRAVITY / (2 * v**2 * cos**2)
    x0, y0, x1, m = _segments(a.dtype)
    # c x² + B x + C0 = 0 per segment, roots by the cancellation-free formula.
    B = m - tan
    C0 = y0 - m * x0
    disc = B**2 - 4 * c * C0
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    q = -0.5 * (B + jnp.where(B >= 0, sq, -sq))
    r1 = q / c
    r2 = jnp.where(q != 0, C0 / jnp.where(q != 0, q, 1.0), jnp.inf)
    roots = jnp.stack([r1, r2])
    # The start (0, 0) lies on the surface: crossings must be beyond it.
    eps = 1e-9 * (1 + jnp.abs(roots))
    valid = (disc >= 0) & (roots > x0 - eps) & (roots <= x1 + eps) & (roots > 1e-9)
    x_hit = jnp.min(jnp.where(valid, roots, jnp.inf))
    return jnp.where(jnp.isfinite(x_hit), jnp.maximum(x_hit, 0.0), 0.0)


def trajectory_height(a, x):
    """y(x) of the shot (for plots and references)."""
    theta = jnp.clip(a[0], *THETA_RANGE)
    v = jnp.clip(a[1], *V_RANGE)
    cos = jnp.maximum(jnp.cos(theta), 1e-12)
    return x * jnp.tan(theta) - GRAVITY * x**2 / (2 * v**2 * cos**2)


def reward(s, a, velocity_penalty=VELOCITY_PENALTY):
    """r = −|s − x_h| − 0.5 v for one raw context [1] and action [2] (the paper's
    penalty 0.5 on v; the authors' library defaults to 0.1)."""
    finite = jnp.all(jnp.isfinite(a))
    a_safe = jnp.where(finite, a, jnp.zeros_like(a))
    v = jnp.clip(a_safe[1], *V_RANGE)
    r = -jnp.abs(s[0] - hit_point(a_safe)) - velocity_penalty * v
    return jnp.where(finite, r, PENALTY)


# Jitted once per batch size: run op by op, one shot took ~16 ms on the CPU (0.1 ms jitted).
_batched_reward = jax.jit(jax.vmap(reward))


def shoot(s, a) -> np.ndarray:
    """Host-side, validated rewards for arrays of contexts [B] or [B, 1] and actions
    [B, 2] (NumPy in, NumPy out; ``reward`` jitted and vmapped)."""
    s = np.asarray(s, dtype=float).reshape(-1, 1)
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[None, :]
    if a.shape != (s.shape[0], 2):
        raise ValueError(f"catapult: actions must have shape ({s.shape[0]}, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"catapult: non-finite action {a[~np.isfinite(a).all(1)][0]}")
    lo, hi = CONTEXT_RANGE
    bad = (s[:, 0] < lo) | (s[:, 0] > hi) | ~np.isfinite(s[:, 0])
    if np.any(bad):
        raise ValueError(f"catapult: context {s[bad, 0][0]} lies outside [{lo}, {hi}]")
    return np.asarray(_batched_reward(jnp.asarray(s), jnp.asarray(a)))


def best_rewards(
    n_test: int = 51, velocity_penalty: float = VELOCITY_PENALTY
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """V(s) = max_a r(a, s) on the test contexts. Returns (contexts, V, best actions),
    computed once per (n_test, velocity_penalty) however the call spells them."""
    return _best_rewards(int(n_test), float(velocity_penalty))


@functools.lru_cache(maxsize=8)
def _best_rewards(n_test: int, velocity_penalty: float):
    """``best_rewards``, cached on its normalised arguments.

    A dense action grid (1441 × 401), then a pattern search from the 16 best grid
    points of each context: 8 rounds of a 21 × 21 local grid of ±1 cell, the cell
    shrinking 4× a round. r is discontinuous in a (shots that clear a hill top), and
    its optimum often lies on the thin ridge x_h(a) = s, hence many starting points.
    """
    r_fn = functools.partial(reward, velocity_penalty=velocity_penalty)
    s = np.linspace(*CONTEXT_RANGE, n_test)
    lo = np.array([THETA_RANGE[0], V_RANGE[0]])
    hi = np.array([THETA_RANGE[1], V_RANGE[1]])
    th = np.linspace(*THETA_RANGE, 1441)
    vv = np.linspace(*V_RANGE, 401)
    grid = jnp.asarray(np.stack(np.meshgrid(th, vv, indexing="ij"), -1).reshape(-1, 2))
    # The grid is an argument, not a closure constant: XLA would constant-fold it.
    top = jax.vmap(lambda c, g: jax.lax.top_k(jax.vmap(r_fn, (None, 0))(c, g), 16), (0, None))
    r_top, i_top = jax.jit(top)(jnp.asarray(s[:, None]), grid)
    cand = np.asarray(grid)[np.asarray(i_top)]  # [T, 16, 2]
    value = np.asarray(r_top)
    cell = np.array([th[1] - th[0], vv[1] - vv[0]])
    offsets = np.stack(np.meshgrid(np.linspace(-1, 1, 21), np.linspace(-1, 1, 21)), -1)
    offsets = offsets.reshape(-1, 2)
    local = jax.jit(jax.vmap(jax.vmap(jax.vmap(r_fn, (None, 0)), (None, 0)), (0, 0)))
    for _ in range(8):
        trial = np.clip(cand[:, :, None, :] + offsets * cell, lo, hi)  # [T, 16, 441, 2]
        rt = np.asarray(local(jnp.asarray(s[:, None]), jnp.asarray(trial)))
        j = np.argmax(rt, axis=-1)
        r_best = np.take_along_axis(rt, j[..., None], -1)[..., 0]
        better = r_best > value
        cand = np.where(
            better[..., None], np.take_along_axis(trial, j[..., None, None], 2)[:, :, 0], cand
        )
        value = np.maximum(value, r_best)
        cell = cell / 4
    k = np.argmax(value, axis=1)
    return s, value[np.arange(n_test), k], cand[np.arange(n_test), k]


def figure_data() -> dict[str, dict[str, np.ndarray]]:
    """Terrain and the best shots at a few targets, for Fig. 3(a)."""
    s, _, best = best_rewards(51)
    pick = np.searchsorted(s, [3.0, 4.5, 6.0, 8.0, 10.0])
    x = np.linspace(0, 12, 600)
    # One jitted call, not op-by-op (see ``rastrigin.landscape``).
    shots, hits = jax.jit(
        lambda a, x: (jax.vmap(lambda a: trajectory_height(a, x))(a), jax.vmap(hit_point)(a))
    )(jnp.asarray(best[pick]), jnp.asarray(x))
    shots, hits = np.asarray(shots), np.asarray(hits)
    return {
        "terrain": {
            "terrain": TERRAIN,
            "x": x,
            "targets": s[pick],
            "actions": best[pick],
            "shots": shots,
            "hits": hits,
        }
    }


def dims(n_test: int = 51, velocity_penalty: float = VELOCITY_PENALTY) -> tuple[int, int]:
    """(context, action) dimensions: the target distance; the angle and the speed."""
    return 1, 2


def make(n_test: int = 51, velocity_penalty: float = VELOCITY_PENALTY) -> Env:
    """The catapult as an ``Env`` (51 evenly spaced test contexts); ``velocity_penalty``
    is the weight of v in the reward (the test error's V(s) uses the same one)."""
    if not (isinstance(velocity_penalty, int | float) and 0 <= velocity_penalty < np.inf):
        raise ValueError(f"velocity_penalty must be a finite number >= 0, got {velocity_penalty!r}")
    velocity_penalty = float(velocity_penalty)
    s, value, _ = best_rewards(n_test, velocity_penalty)
    return Env(
        name="catapult",
        context_low=np.array([CONTEXT_RANGE[0]]),
        context_high=np.array([CONTEXT_RANGE[1]]),
        action_low=np.array([THETA_RANGE[0], V_RANGE[0]]),
        action_high=np.array([THETA_RANGE[1], V_RANGE[1]]),
        initial_mean=np.array([np.pi / 4, 7.5]),
        test_contexts=s[:, None],
        test_optimum=value,
        reward_fn=functools.partial(reward, velocity_penalty=velocity_penalty),
        params=None,
        figure_data=figure_data,
    )
