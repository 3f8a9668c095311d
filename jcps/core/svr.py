"""ε-support vector regression with an RBF kernel: the typical reward level r̃(s)
(docs/algorithms.md §4).

The standard dual (Smola & Schölkopf 2004) in β = α − α*:

    min_β  ½ βᵀKβ − yᵀβ + ε‖β‖₁   s.t.  Σ β = 0,  −C ≤ β ≤ C,

f(s) = Σ β_i k(s_i, s) + b.

Two solvers, one per kernel:

- Nyström (``landmarks``, the runner's default): the kernel is replaced by its
  Nyström approximation K ≈ ZZᵀ, Z = K_nm K_mm^{-1/2} (Williams & Seeger 2001),
  and the equivalent primal in the m-dimensional feature space,
  min ½‖w‖² + C Σ max(0, |Z_i w + b − z_i| − ε), is solved by ADMM: each step is
  two products with the n × (m+1) matrix [Z 1], a solve with a fixed
  (m+1) × (m+1) Cholesky factor and an elementwise proximal map. No bisection, no
  n × n matrix; 50 steps reach sklearn's fit more closely than 2000 FISTA steps.
  On 1-D and 2-D contexts with the paper's smooth kernel widths, a grid of
  landmarks over the normalised context box reproduces the exact fit (tests
  compare both with sklearn). β = −ρy comes from the ADMM multiplier.
- Exact kernel (``landmarks=None``): accelerated proximal gradient on the dual
  (FISTA with adaptive restart): one product with K per step and a proximal step
  whose equality constraint is met by bisection on its multiplier; the intercept b
  comes from the KKT conditions of the free support vectors. It converges
  sublinearly (thousands of steps); it is the reference path for small n.

Warm starts: ``fit`` takes the previous β.

Rewards are standardised (z-score) before the fit and mapped back (docs/algorithms.md §4).

Example:
    >>> import jax.numpy as jnp
    >>> s = jnp.linspace(0, 1, 50)[:, None]
    >>> y = jnp.sin(6 * s[:, 0])
    >>> model, info = fit(s, y, jnp.ones(50, bool), gamma=10.0)
    >>> bool(jnp.max(jnp.abs(predict(model, s) - y)) < 0.2)
    True
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jcps.core.kernels import full_precision, nystroem_normaliser, rbf
from jcps.core.params import Params, positive_ints

# Bumped when a change of code alters the fit (see ``creps.VERSION``).
# 2: ADMM on the Nyström primal (was FISTA on the dual, 300 steps, 64 landmarks).
VERSION = 2
N_BISECT = 30  # brackets shrink by 2^-30: below float32 resolution
# ADMM (Nyström path): penalty in standardised units (C = 1) and over-relaxation;
# ρ = 3 converged fastest over n = 200 … 5000, M = 1, 2, γ = 0.5 … 30 (docs/decisions.md).
ADMM_RHO = 3.0
ADMM_RELAX = 1.6

# The automatic landmark grid grows as 8^M; above this a run's (L+1)² Cholesky factor
# alone passes 67 MB (M = 5 would need 4.3 GB per run): ask for a number.
MAX_AUTO_LANDMARKS = 4096


class SvrHyper(NamedTuple):
    C: float = 1.0
    epsilon: float = 0.1


@dataclass(frozen=True)
class SvrSettings:
    max_samples: int = 5000  # the uniform subsample of the history (a reservoir)
    iters: int = 50  # ADMM steps per fit (warm-started)
    landmarks: int = -1  # Nyström landmarks; 0: the exact kernel; −1: automatic

    def __post_init__(self):
        positive_ints(self, "svr_", ("max_samples", "iters"))
        bad = isinstance(self.landmarks, bool) or not isinstance(self.landmarks, int)
        if bad or self.landmarks < -1:
            raise ValueError(
                f"svr_landmarks must be an integer >= 0, or -1 (automatic), got {self.landmarks!r}"
            )


def check_static(static) -> None:
    """Refuse an automatic landmark grid too large to hold (8^M points on M-D contexts)."""
    M = static.features.n_context_dims
    if static.svr.landmarks == -1 and default_landmarks(M) > MAX_AUTO_LANDMARKS:
        n = default_landmarks(M)
        raise ValueError(
            f"{static.method} on {M}-D contexts would use 8^{M} = {n} SVR landmarks (a "
            f"{(n + 1) ** 2 * 4 / 1e9:.1f} GB factor per run); set svr_landmarks <= "
            f"{MAX_AUTO_LANDMARKS} explicitly"
        )


PARAMS = Params(
    "svr",
    hyper=SvrHyper,
    hyper_prefix="svr_",
    rules={"C": (lambda v: v > 0, "> 0"), "epsilon": (lambda v: v >= 0, ">= 0")},
    settings=SvrSettings,
    settings_prefix="svr_",
    versioned=True,
    numerics=("max_samples", "iters", "landmarks"),
    check=check_static,
)


class SVRModel(NamedTuple):
    s: Float[Array, "n M"]  # training contexts
    beta: Float[Array, " n"]  # dual coefficients (standardised units), 0 where masked
    b: Float[Array, ""]  # intercept (standardised units)
    y_mean: Float[Array, ""]
    y_scale: Float[Array, ""]
    gamma: Float[Array, ""]
    landmarks: Float[Array, "m M"] | None = None  # Nyström landmarks (None: exact kernel)
    normaliser: Float[Array, "m m"] | None = None  # K_mm^{-1/2}
    w: Float[Array, " m"] | None = None  # Zᵀβ, the weights of the Nyström features


class SVRInfo(NamedTuple):
    kkt_violation: Float[Array, ""]  # largest violation of the dual's optimality conditions
    n_sv: Float[Array, ""]


def _prox(v, t, epsilon, C, mask):
    """argmin ½‖β − v‖² + tε‖β‖₁ over −C ≤ β ≤ C, Σβ = 0 (masked β = 0); and μ.

    For a fixed multiplier μ the solution is clip(soft(v − μ, tε), −C, C), which
    decreases in μ: bisection finds Σ = 0.
    """

    def beta_of(mu):
        w = v - mu
        return jnp.where(
            mask, jnp.clip(jnp.sign(w) * jnp.maximum(jnp.abs(w) - t * epsilon, 0), -C, C), 0.0
        )

    lo = jnp.min(jnp.where(mask, v, jnp.inf)) - t * epsilon - C
    hi = jnp.max(jnp.where(mask, v, -jnp.inf)) + t * epsilon + C
    lo, hi = jnp.where(jnp.any(mask), lo, 0.0), jnp.where(jnp.any(mask), hi, 0.0)  # no samples

    def step(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        pos = jnp.sum(beta_of(mid)) > 0
        return jnp.where(pos, mid, lo), jnp.where(pos, hi, mid)

    lo, hi = jax.lax.fori_loop(0, N_BISECT, step, (lo, hi))
    mu = 0.5 * (lo + hi)
    beta = beta_of(mu)
    # Remove the bisection's last rounding from Σβ on the free coordinates.
    free = mask & (jnp.abs(beta) < C) & (beta != 0)
    n_free = jnp.maximum(jnp.sum(free), 1).astype(v.dtype)
    beta = jnp.where(free, beta - jnp.sum(beta) / n_free, beta)
    return beta, mu


# Jitted with its static budget: compiled once per shape, not per eager call.
@partial(jax.jit, static_argnames=("n_iter",))
@full_precision
def fit(
    s: Float[Array, "n M"],
    y: Float[Array, " n"],
    mask: Bool[Array, " n"],
    gamma,
    C=1.0,
    epsilon=0.1,
    n_iter: int = 50,
    beta0: Float[Array, " n"] | None = None,
    landmarks: Float[Array, "m M"] | None = None,
) -> tuple[SVRModel, SVRInfo]:
    """Fit ε-SVR on the unmasked samples (standardised y), warm-started from ``beta0``.

    Args:
        s: contexts.
        y: targets (rewards), in their own units.
        mask: which rows take part.
        gamma: RBF width.
        C, epsilon: the SVR's box and tube (sklearn's defaults).
        n_iter: iterations (static): ADMM steps with ``landmarks``, proximal-gradient
            steps with the exact kernel (which needs many more, see the module text).
        beta0: previous dual coefficients (standardised units) for a warm start.
        landmarks: Nyström landmarks; None uses the exact n × n kernel.

    Returns:
        ``(SVRModel, SVRInfo)``; never raises inside jit.
    """
    dtype = y.dtype
    n = jnp.maximum(jnp.sum(mask), 1).astype(dtype)
    # Sums in units of a power of two near max |y|: exact (the same bits as without),
    # and the squares of rewards near 1e20 cannot overflow float32.
    y_max = jnp.max(jnp.where(mask, jnp.abs(y), 0.0))
    p2 = jnp.where(
        jnp.isfinite(y_max) & (y_max > 0),
        jnp.ldexp(jnp.ones((), dtype), jnp.frexp(y_max)[1] - 1),
        1.0,
    )
    y_mean = jnp.sum(jnp.where(mask, y / p2, 0.0)) / n * p2
    y_std = jnp.sqrt(jnp.sum(jnp.where(mask, ((y - y_mean) / p2) ** 2, 0.0)) / n) * p2
    y_scale = jnp.where(y_std > 1e-12 * (1 + jnp.abs(y_mean)), y_std, 1.0)
    z = jnp.where(mask, (y - y_mean) / y_scale, 0.0)
    C = jnp.asarray(C, dtype)
    epsilon = jnp.asarray(epsilon, dtype)
    beta0 = jnp.zeros_like(z) if beta0 is None else jnp.where(mask, beta0, 0.0)
    gamma = jnp.asarray(gamma, dtype)
    if landmarks is None:
        K = jnp.where(mask[:, None] & mask[None, :], rbf(gamma, s, s), 0.0)
        beta, b_of_mu = _fista(lambda v: K @ v, z, mask, C, epsilon, n_iter, beta0)
        f = K @ beta
        b = _intercept(beta, f - z, mask, C, epsilon, b_of_mu)
        model = SVRModel(s, beta, b, y_mean, y_scale, gamma)
    else:
        normaliser = nystroem_normaliser(rbf(gamma, landmarks, landmarks), 1e-7)
        Z = jnp.where(mask[:, None], rbf(gamma, s, landmarks) @ normaliser, 0.0)
        w, b, beta = _admm(Z, z, mask, C, epsilon, n_iter, beta0)
        f = Z @ w
        model = SVRModel(s, beta, b, y_mean, y_scale, gamma, landmarks, normaliser, w)
    resid = jnp.where(mask, z - (f + b), 0.0)
    viol = jnp.where(beta > -C * (1 - 1e-6), jnp.maximum(0, -resid - epsilon), 0.0) + jnp.where(
        beta < C * (1 - 1e-6), jnp.maximum(0, resid - epsilon), 0.0
    )
    info = SVRInfo(
        kkt_violation=jnp.max(jnp.where(mask, viol, 0.0)),
        n_sv=jnp.sum(jnp.abs(beta) > 1e-6 * C).astype(dtype),
    )
    return model, info


def _admm(Z, z, mask, C, epsilon, n_iter: int, beta0):
    """The primal in the Nyström feature space by ADMM; returns (w, b, β).

    min ½‖w‖² + C Σ max(0, |u_i| − ε)  s.t.  u = Zw + b − z  (Boyd et al. 2011, §6),
    with x = (w, b), A = [Z 1]: the x-step solves the (m+1) × (m+1) system
    (D + ρAᵀA) x = ρAᵀ(z + u − y), factorised once; the u-step is the ε-insensitive
    loss's proximal map, elementwise. Over-relaxed by ``ADMM_RELAX``. The scaled
    multiplier gives the dual coefficients, β = −ρy (|β| ≤ C by construction).
    """
    dtype = z.dtype
    m = Z.shape[1]
    A = jnp.concatenate([Z, mask[:, None].astype(dtype)], axis=1)
    rho = jnp.asarray(ADMM_RHO, dtype)
    # b is not regularised; a tiny weight keeps the system definite without samples.
    D = jnp.diag(jnp.concatenate([jnp.ones(m, dtype), jnp.full((1,), 1e-6, dtype)]))
    factor = jax.scipy.linalg.cho_factor(D + rho * (A.T @ A))
    threshold = C / rho

    def step(carry, _):
        u, yv, _ = carry
        x = jax.scipy.linalg.cho_solve(factor, rho * (A.T @ (z + u - yv)))
        Axh = ADMM_RELAX * (A @ x) + (1 - ADMM_RELAX) * (z + u)
        v = Axh - z + yv
        a = jnp.abs(v)
        u = jnp.where(
            a <= epsilon,
            v,
            jnp.where(a <= epsilon + threshold, jnp.sign(v) * epsilon, v - jnp.sign(v) * threshold),
        )
        u = jnp.where(mask, u, 0.0)
        yv = jnp.where(mask, yv + Axh - z - u, 0.0)
        return (u, yv, x), None

    init = (jnp.zeros_like(z), -beta0 / rho, jnp.zeros(m + 1, dtype))
    (_, yv, x), _ = jax.lax.scan(step, init, None, length=n_iter)
    beta = jnp.where(mask, jnp.clip(-rho * yv, -C, C), 0.0)
    return x[:m], x[m], beta


def _fista(matvec, z, mask, C, epsilon, n_iter: int, beta0):
    """The dual by accelerated proximal gradient; returns β and μ/t of the last prox.

    One product with K per step: Kw for the next step is a combination of the
    products of the last two iterates.
    """
    dtype = z.dtype
    # Lipschitz constant of the smooth part: λ_max(K) by power iteration.
    v = jax.lax.fori_loop(
        0, 30, lambda _, v: matvec(v) / jnp.linalg.norm(matvec(v) + 1e-30), mask.astype(dtype)
    )
    L = jnp.maximum(v @ matvec(v) / jnp.maximum(v @ v, 1e-30), 1e-12) * 1.01
    t = 1.0 / L

    def objective(beta, Kbeta):
        return 0.5 * beta @ Kbeta - z @ beta + epsilon * jnp.sum(jnp.abs(beta))

    beta, _ = _prox(beta0, 0.0, epsilon, C, mask)  # make the warm start feasible
    Kbeta = matvec(beta)

    def step(carry, _):
        beta, Kbeta, w, Kw, momentum, f_old, _ = carry
        new, mu = _prox(w - t * (Kw - z), t, epsilon, C, mask)
        Knew = matvec(new)
        f_new = objective(new, Knew)
        restart = f_new > f_old  # adaptive restart (O'Donoghue & Candès 2015)
        m_next = jnp.where(restart, 1.0, 0.5 * (1 + jnp.sqrt(1 + 4 * momentum**2)))
        c = (momentum - 1) / m_next
        w_next = jnp.where(restart, new, new + c * (new - beta))
        Kw_next = jnp.where(restart, Knew, Knew + c * (Knew - Kbeta))
        return (new, Knew, w_next, Kw_next, m_next, f_new, mu), None

    f0 = objective(beta, Kbeta)
    init = (beta, Kbeta, beta, Kbeta, jnp.ones((), dtype), f0, jnp.zeros((), dtype))
    (beta, _, _, _, _, _, mu), _ = jax.lax.scan(step, init, None, length=n_iter)
    return beta, mu / t


def _intercept(beta, grad, mask, C, epsilon, fallback):
    """b from the KKT conditions (``grad`` = Kβ − z): f(s_i) = z_i − ε sign(β_i) on
    free SVs; without free SVs, the middle of the interval the bounded ones allow."""
    dtype = beta.dtype
    free = mask & (jnp.abs(beta) > 1e-8 * C) & (jnp.abs(beta) < C * (1 - 1e-6))
    b_free = jnp.sum(jnp.where(free, -grad - epsilon * jnp.sign(beta), 0.0)) / jnp.maximum(
        jnp.sum(free), 1
    ).astype(dtype)
    # Bounds on b from the KKT conditions of every sample (LIBSVM's rule).
    up = jnp.where(mask, -grad + epsilon, jnp.inf)  # b ≤ z_i − (Kβ)_i + ε where β_i > −C
    lo = jnp.where(mask, -grad - epsilon, -jnp.inf)
    b_hi = jnp.min(jnp.where(beta > -C * (1 - 1e-6), up, jnp.inf))
    b_lo = jnp.max(jnp.where(beta < C * (1 - 1e-6), lo, -jnp.inf))
    b_mid = jnp.where(jnp.isfinite(b_hi) & jnp.isfinite(b_lo), 0.5 * (b_hi + b_lo), fallback)
    return jnp.where(jnp.any(free), b_free, b_mid)


@full_precision
def predict(model: SVRModel, s: Float[Array, "B M"]) -> Float[Array, " B"]:
    """r̃(s) in the rewards' units."""
    if model.landmarks is None:
        z = rbf(model.gamma, s, model.s) @ model.beta + model.b
    else:
        z = rbf(model.gamma, s, model.landmarks) @ (model.normaliser @ model.w) + model.b
    return model.y_mean + model.y_scale * z


def default_landmarks(n_context_dims: int) -> int:
    """16 landmarks on 1-D contexts, 8 per axis on more (docs/decisions.md).

    Measured against sklearn (2000 points, ADMM 50 steps): in 1-D, 16 landmarks fit
    as closely as 100 for γ = 3.3 … 30; in 2-D, 64 (8 per axis) are needed at γ = 10.
    """
    return 16 if n_context_dims == 1 else 8**n_context_dims
