"""Linear-Gaussian upper-level policy π(θ | s) = N(W φ(s), Σ) (docs/algorithms.md §1).

Pure functions over a ``PolicyState``; one instance, vmapped by the caller.

Example:
    >>> import jax, jax.numpy as jnp
    >>> state = init(jnp.array([0.0, 1.0]), n_features=3, sigma0=0.5)
    >>> phi = jnp.array([1.0, 0.2, 0.04])
    >>> mean(state, phi, jnp.array([-5.0, -5.0]), jnp.array([5.0, 5.0])).tolist()
    [0.0, 1.0]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jcps.core.kernels import full_precision
from jcps.core.params import Params

# Added to Σ after every fit so that it stays positive definite when the weights
# collapse onto one sample (Σ d_i² → 1). Small against any σ that still explores.
SIGMA_JITTER = 1e-12
# Where the fitted Σ cannot be factored (fewer effective samples than parameters,
# as for the arm's 60 DMP weights at ε = 2: rank-deficient, and float32 Cholesky
# fails), this fraction of its mean variance is added to the diagonal: the
# directions the samples did not span keep 1 % of the typical standard deviation.
# Factorable fits are left exactly as they are.
SIGMA_FLOOR = 1e-4


class PolicyHyper(NamedTuple):
    sigma0: float = 1.0  # initial exploration σ0 (Σ0 = σ0² I)
    ridge: float = 1e-10  # λ of the weighted fit (docs/tuning.md: 1e-4 drifts)
    ridge_constant: float = 1.0  # λ's factor on the constant feature


@dataclass(frozen=True)
class PolicySettings:
    covariance_mean: str = "old"  # Σ around the old or the new mean (docs/algorithms.md §1)

    def __post_init__(self):
        if self.covariance_mean not in ("old", "new"):
            raise ValueError(
                f"covariance_mean must be 'old' or 'new', got {self.covariance_mean!r}"
            )


PARAMS = Params(
    "policy",
    hyper=PolicyHyper,
    rules={
        "ridge": (lambda v: v >= 0, ">= 0"),
        "ridge_constant": (lambda v: v >= 0, ">= 0 (0: an unpenalised intercept)"),
        # σ0² must be a normal float32 (Σ0 = σ0² I): below ~1e-19 it underflows to 0.
        "sigma0": (lambda v: v >= 1e-15, ">= 1e-15 (σ0² underflows float32 below ~1e-19)"),
    },
    settings=PolicySettings,
    labels={"sigma0": "σ0", "ridge": "ridge λ"},
)


class PolicyState(NamedTuple):
    W: Float[Array, "N F"]  # mean = W φ(s)
    Sigma: Float[Array, "N N"]  # exploration covariance


def init(initial_mean: Float[Array, " N"], n_features: int, sigma0) -> PolicyState:
    """W = 0 except the constant-feature column (index 0) = initial mean; Σ = σ0² I."""
    n_params = initial_mean.shape[0]
    W = jnp.zeros((n_params, n_features), initial_mean.dtype).at[:, 0].set(initial_mean)
    Sigma = jnp.eye(n_params, dtype=initial_mean.dtype) * jnp.asarray(sigma0) ** 2
    return PolicyState(W, Sigma)


@full_precision
def mean(state: PolicyState, phi: Float[Array, " F"], low, high) -> Float[Array, " N"]:
    """Deterministic policy W φ(s), clipped to the action box."""
    return jnp.clip(state.W @ phi, low, high)


@full_precision
def sample(key: jax.Array, state: PolicyState, phi: Float[Array, " F"], low, high):
    """θ ~ N(W φ, Σ), clipped to the action box (the clipped θ is stored and fitted)."""
    L = jnp.linalg.cholesky(state.Sigma)
    z = jax.random.normal(key, state.W.shape[:1], state.W.dtype)
    return jnp.clip(state.W @ phi + L @ z, low, high)


@full_precision
def fit(
    phi: Float[Array, "n F"],
    theta: Float[Array, "n N"],
    d: Float[Array, " n"],
    old: PolicyState,
    ridge,
    covariance_mean: str = "old",
    ridge_constant=1.0,
) -> PolicyState:
    """Weighted maximum likelihood with ridge (docs/algorithms.md §1).

    Wᵀ = (Φᵀ D Φ + λ I)⁻¹ Φᵀ D Θ and
    Σ = Σ_i d_i (θ_i − μ_i)(θ_i − μ_i)ᵀ / (1 − Σ d_i²), μ_i the OLD policy's mean at
    s_i (``covariance_mean="old"``, the authors' library) or the NEW one's. A Σ
    that Cholesky cannot factor gets ``SIGMA_FLOOR`` of its mean variance added.

    Args:
        phi: features of the training samples.
        theta: their parameters.
        d: weights, d ≥ 0, Σ d = 1 (zero for masked samples).
        old: the policy that generated the samples.
        ridge: λ ≥ 0.
        covariance_mean: "old" or "new".
        ridge_constant: the constant feature's (column 0) penalty is
            ``ridge_constant · λ``; 0 leaves the intercept unpenalised.

    Returns:
        The new ``PolicyState``.
    """
    if covariance_mean not in ("old", "new"):
        raise ValueError(f"covariance_mean must be 'old' or 'new', got {covariance_mean!r}")
    n_features = phi.shape[1]
    A = (phi * d[:, None]).T @ phi
    # A rank-deficient ΦᵀDΦ (weights on fewer than F samples) with a tiny ridge
    # would make Cholesky fail; a jitter of machine epsilon relative to its trace
    # keeps it factorable and changes nothing measurable.
    jitter = jnp.finfo(phi.dtype).eps * jnp.trace(A) / n_features
    penalty = jnp.full(n_features, ridge, phi.dtype).at[0].multiply(ridge_constant)
    A = A + jnp.diag(penalty + jitter)
    B = (phi * d[:, None]).T @ theta
    cho = jax.scipy.linalg.cho_factor(A)
    W = jax.scipy.linalg.cho_solve(cho, B).T
    mu = phi @ (old.W if covariance_mean == "old" else W).T
    diff = theta - mu
    denom = jnp.maximum(1.0 - jnp.sum(d**2), 1e-12)
    Sigma = (diff * d[:, None]).T @ diff / denom
    eye = jnp.eye(theta.shape[1], dtype=theta.dtype)
    Sigma = 0.5 * (Sigma + Sigma.T) + SIGMA_JITTER * eye
    factorable = jnp.all(jnp.isfinite(jnp.linalg.cholesky(Sigma)))
    floor = SIGMA_FLOOR * jnp.trace(Sigma) / theta.shape[1]
    Sigma = jnp.where(factorable, Sigma, Sigma + floor * eye)
    return PolicyState(W, Sigma)
