"""Kernel pieces shared by Nyström features, PUBSVE, the SVR and the bandit's arms."""

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float


def full_precision(f):
    """``f`` traced with full float32 matrix products: GPUs default to TF32 (a 10-bit
    mantissa), which the solvers' and kernels' numerics do not survive (measured on
    an H200: the C-REPS KL off ε by 1.5, NaN policies in 16 % of the runs)."""

    @functools.wraps(f)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision("highest"):
            return f(*args, **kwargs)

    return wrapped


@full_precision
def rbf(gamma, x: Float[Array, "A M"], y: Float[Array, "B M"]) -> Float[Array, "A B"]:
    """k(x, y) = exp(−γ‖x − y‖²), in GEMM form (‖x‖² + ‖y‖² − 2xᵀy), clipped at 0."""
    sq = jnp.sum(x**2, -1)[:, None] + jnp.sum(y**2, -1)[None, :] - 2.0 * x @ y.T
    return jnp.exp(-gamma * jnp.maximum(sq, 0.0))


@full_precision
def nystroem_normaliser(K: Float[Array, "m m"], rtol: float) -> Float[Array, "m m"]:
    """K^{-1/2}, the pseudo-inverse square root of a landmark kernel matrix (Williams &
    Seeger 2001): eigenvalues below ``rtol`` · the largest are dropped.

    The features keep 1e-12 (sklearn's Nystroem), the SVR 1e-7 (its ADMM system
    must stay well conditioned in float32).
    """
    evals, evecs = jnp.linalg.eigh(K)
    keep = evals > rtol * jnp.max(evals)
    inv_sqrt = jnp.where(keep, 1.0 / jnp.sqrt(jnp.where(keep, evals, 1.0)), 0.0)
    return (evecs * inv_sqrt) @ evecs.T


def box_grid(n_points: int, n_dims: int, dtype=None) -> Float[Array, "m M"]:
    """About ``n_points`` points on a regular grid over [0, 1]^M (at least 2 per axis).

    Example:
        >>> box_grid(3, 1, jnp.float32)[:, 0].tolist()
        [0.0, 0.5, 1.0]
    """
    per_axis = max(2, round(n_points ** (1.0 / n_dims)))
    axis = jnp.linspace(0.0, 1.0, per_axis, dtype=dtype or jnp.result_type(float))
    mesh = jnp.meshgrid(*([axis] * n_dims), indexing="ij")
    return jnp.stack([m.reshape(-1) for m in mesh], axis=-1)
