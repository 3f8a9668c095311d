"""Contextual BBOB Rastrigin (paper §4.1; docs/algorithms.md §7.1).

r(a, s) = −f3(a; x_opt = a_opt(s)) + sᵀ V s / (10 M),
a_opt,i(s) = sᵀ W_i s / (100 M) + b_i,  s ∈ [−5, 5]^M,  a ∈ [−5, 5]^N.

f3 is the separable Rastrigin of BBOB (Hansen et al. 2009) with f_opt = 0:
z = Λ¹⁰ T_asy^0.2(T_osz(x − x_opt)), f3 = 10 (D − Σ cos 2π z_i) + ‖z‖².
The upper reward boundary is V(s) = sᵀ V s / (10 M), reached at a = a_opt(s).

Example:
    >>> import jax.numpy as jnp
    >>> env = make(seed=0)
    >>> s = jnp.asarray(env.test_contexts[0])  # JAX's default float dtype
    >>> bool(abs(env.reward_fn(s, optimum(env.params, s)) - env.test_optimum[0]) < 1e-5)
    True
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jcps.envs.base import Env

CONTEXT_LIMIT = 5.0
ACTION_LIMIT = 5.0


class RastriginParams(NamedTuple):
    W: Float[Array, "N M M"]
    V: Float[Array, "M M"]
    b: Float[Array, " N"]


def t_osz(x):
    """BBOB's oscillation transformation T_osz, element-wise."""
    xhat = jnp.log(jnp.where(x != 0, jnp.abs(x), 1.0))
    c1 = jnp.where(x > 0, 10.0, 5.5)
    c2 = jnp.where(x > 0, 7.9, 3.1)
    y = jnp.sign(x) * jnp.exp(xhat + 0.049 * (jnp.sin(c1 * xhat) + jnp.sin(c2 * xhat)))
    return jnp.where(x != 0, y, 0.0)


def t_asy(x, beta):
    """BBOB's asymmetry transformation T_asy^β (exponent 1 + β (i−1)/(D−1) √x_i)."""
    D = x.shape[-1]
    frac = jnp.linspace(0.0, 1.0, D, dtype=x.dtype) if D > 1 else jnp.zeros(1, x.dtype)
    xp = jnp.where(x > 0, x, 1.0)
    return jnp.where(x > 0, xp ** (1.0 + beta * frac * jnp.sqrt(xp)), x)


def f3(x: Float[Array, " D"], x_opt: Float[Array, " D"]) -> Float[Array, ""]:
    """Separable Rastrigin f3 of BBOB with f_opt = 0."""
    D = x.shape[-1]
    lam = jnp.sqrt(10.0) ** (jnp.linspace(0.0, 1.0, D, dtype=x.dtype) if D > 1 else 0.0)
    z = lam * t_asy(t_osz(x - x_opt), 0.2)
    return 10.0 * (D - jnp.sum(jnp.cos(2 * jnp.pi * z))) + jnp.sum(z**2)


def optimum(params: RastriginParams, s: Float[Array, " M"]) -> Float[Array, " N"]:
    """a_opt(s), the context's optimal action."""
    M = s.shape[-1]
    return jnp.einsum("m,nmk,k->n", s, params.W, s) / (100.0 * M) + params.b


def upper_boundary(params: RastriginParams, s: Float[Array, " M"]) -> Float[Array, ""]:
    """V(s) = sᵀ V s / (10 M), the best reward in context s."""
    return s @ params.V @ s / (10.0 * s.shape[-1])


def reward(params: RastriginParams, s: Float[Array, " M"], a: Float[Array, " N"]):
    """r(a, s) for one raw context and action (actions clipped to [−5, 5])."""
    a = jnp.clip(a, -ACTION_LIMIT, ACTION_LIMIT)
    return -f3(a, optimum(params, s)) + upper_boundary(params, s)


def _box_points(n_context_dims: int, n_grid: int = 41) -> np.ndarray:
    """Vertices plus a dense grid of the context box, where |sᵀ W s| is checked."""
    axis = np.linspace(-CONTEXT_LIMIT, CONTEXT_LIMIT, n_grid if n_context_dims <= 3 else 5)
    grid = np.array(list(itertools.product(axis, repeat=n_context_dims)))
    return grid


def make_params(seed: int, n_context_dims: int = 1, n_action_dims: int = 1) -> RastriginParams:
    """Draw W, V, b from the benchmark's seed and shrink each W_i so that
    max over the context box of |a_opt,i(s)| ≤ 5 (checked on the box's vertices
    and a dense grid; quadratic forms over a box peak on the vertices when
    indefinite or on the grid's interior points, which include 0).
    """
    rng = np.random.default_rng(seed)
    M, N = n_context_dims, n_action_dims
    W = rng.standard_normal((N, M, M))
    V = rng.standard_normal((M, M))
    b = rng.uniform(-4.0, 4.0, N)
    pts = _box_points(M)
    for i in range(N):
        quad = np.abs(np.einsum("pm,mk,pk->p", pts, W[i], pts)).max() / (100.0 * M)
        room = ACTION_LIMIT - abs(b[i])
        if quad > room:
            W[i] *= 0.999 * room / quad
    return RastriginParams(W, V, b)


def dims(
    seed: int = 0, n_context_dims: int = 1, n_action_dims: int = 1, n_test: int | None = None
) -> tuple[int, int]:
    """(context, action) dimensions, as given."""
    return n_context_dims, n_action_dims


def make(
    seed: int = 0, n_context_dims: int = 1, n_action_dims: int = 1, n_test: int | None = None
) -> Env:
    """The contextual Rastrigin as an ``Env`` (test grid: 51 points in 1-D, 11^M else)."""
    for name, v in (("n_context_dims", n_context_dims), ("n_action_dims", n_action_dims)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"rastrigin: {name} must be an integer >= 1, got {v!r}")
    params = make_params(seed, n_context_dims, n_action_dims)

    def reward_fn(s, a):  # the parameters follow the caller's dtype
        with jax.default_matmul_precision("highest"):  # the rotations, not in TF32
            return reward(RastriginParams(*(jnp.asarray(x, s.dtype) for x in params)), s, a)

    M = n_context_dims
    n_test = n_test or (51 if M == 1 else 11)
    axis = np.linspace(-CONTEXT_LIMIT, CONTEXT_LIMIT, n_test)
    test_contexts = np.array(list(itertools.product(axis, repeat=M)))
    test_optimum = np.array([upper_boundary(params, s) for s in test_contexts])
    return Env(
        name="rastrigin",
        context_low=np.full(M, -CONTEXT_LIMIT),
        context_high=np.full(M, CONTEXT_LIMIT),
        action_low=np.full(n_action_dims, -ACTION_LIMIT),
        action_high=np.full(n_action_dims, ACTION_LIMIT),
        initial_mean=np.zeros(n_action_dims),
        test_contexts=test_contexts,
        test_optimum=test_optimum,
        reward_fn=reward_fn,
        params=params,
        figure_data=(lambda: {"landscape": landscape(reward_fn)})
        if M == 1 == n_action_dims
        else None,
    )


def landscape(reward_fn) -> dict[str, np.ndarray]:
    """Reward over (s, a) and the best action per context, for M = N = 1 (Fig. 2(a))."""
    s = np.linspace(-CONTEXT_LIMIT, CONTEXT_LIMIT, 201)
    a = np.linspace(-ACTION_LIMIT, ACTION_LIMIT, 801)
    S, A = np.meshgrid(s, a, indexing="ij")
    # One jitted call, not op-by-op: eager ops each compile, which in a reproduction's
    # main thread waits on the compile threads (docs/decisions.md, "GPU costs").
    r = jax.jit(jax.vmap(reward_fn))(jnp.asarray(S.reshape(-1, 1)), jnp.asarray(A.reshape(-1, 1)))
    r = np.asarray(r).reshape(S.shape)
    return dict(s=s, a=a, reward=r, a_best=a[np.argmax(r, axis=1)])
