"""The RBF kernel shared by Nyström features, PUBSVE and the SVR."""

import jax.numpy as jnp
from jaxtyping import Array, Float


def rbf(gamma, x: Float[Array, "A M"], y: Float[Array, "B M"]) -> Float[Array, "A B"]:
    """k(x, y) = exp(−γ‖x − y‖²), in GEMM form (‖x‖² + ‖y‖² − 2xᵀy), clipped at 0."""
    sq = jnp.sum(x**2, -1)[:, None] + jnp.sum(y**2, -1)[None, :] - 2.0 * x @ y.T
    return jnp.exp(-gamma * jnp.maximum(sq, 0.0))
