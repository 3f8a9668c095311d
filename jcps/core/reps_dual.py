"""C-REPS: contextual relative entropy policy search (Kupcsik et al. 2013; docs/algorithms.md §2).

Dual (docs/algorithms.md §2), minimised over η ≥ η_min and ν ∈ R^F:

    g(η, ν) = η ε + νᵀ φ̄ + η log( (1/n) Σ_i exp((R_i − νᵀφ_i)/η) )

with sample weights d = softmax((R − Φν)/η) at the optimum. Samples may be masked
(mask_i = 0 drops sample i), so that every training set has a static shape.

Solver: g depends on ν only through Φν and on R only up to R → c R + c0 + Φβ
(η scales with c, ν shifts by β and scales with c, g only shifts), so jcps solves
an equivalent, well-conditioned problem: Φ centred (the constant direction carries
no information: the log-mean-exp absorbs it) and replaced by an orthonormal basis ψ
of its span, R by its least-squares residual on ψ, standardised. That makes one fixed
budget fit every reward scale (1e-3 … 1e4) and keeps float32 accurate once a
converging policy's rewards are almost explained by the context. Then damped
Newton on (t, ν') with η = η_min + exp(t): the small (F + 1)² Hessian is made
positive definite by taking absolute eigenvalues, and the step is the best of a
fixed set of (step size, damping) trials that satisfies Armijo's rule; in Newton's
quadratic phase the full step. η starts at 1/√(2ε), its optimum for normal
residuals. It stops once the Newton decrement is at rounding level, after at most
``n_iter`` iterations: under ``vmap`` every run stops at its own iteration (results
do not depend on the batch), and a batch costs its slowest run.

Example:
    >>> import jax, jax.numpy as jnp
    >>> R = jax.random.normal(jax.random.key(0), (50,))
    >>> phi = jnp.ones((50, 1))
    >>> sol, info = solve_dual(R, phi, jnp.ones(50, bool), epsilon=0.5)
    >>> bool(abs(info.kl - 0.5) < 1e-3)
    True
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from jcps.core.kernels import full_precision
from jcps.core.params import Params, positive_ints

# Bumped when a change of code alters the solver's results; part of every sweep
# configuration's hash, so that ``--resume`` reruns it instead of mixing.
# 2: damped Newton (version 1 stalled where the weights collapse); 3: centred features.
# 4: stops once converged (at most the budget) and starts η near its optimum.
VERSION = 4


class CrepsHyper(NamedTuple):
    epsilon: float = 1.0  # KL bound ε
    eta_min: float = 1e-8


@dataclass(frozen=True)
class CrepsSettings:
    dual_iters: int = 20  # Newton iterations of the dual
    # η_min: "relative" to the rewards' spread where that is below η_min / 1e-2 (rewards
    # × c learn alike for any c), or "absolute" (the paper's: η ≥ η_min in reward units)
    eta_floor: str = "relative"
    # The value baseline V(s) = νᵀφ_V(s) of the dual: on the policy's features ("policy",
    # the paper's) or on those plus VALUE_NYSTROEM's ("policy+nystroem": a baseline
    # that can follow a reward the policy's features cannot; docs/algorithms.md §2)
    value_features: str = "policy+nystroem"

    def __post_init__(self):
        positive_ints(self, "", ("dual_iters",))
        if self.eta_floor not in ETA_FLOORS:
            raise ValueError(f"eta_floor must be one of {ETA_FLOORS}, got {self.eta_floor!r}")
        if self.value_features not in VALUE_FEATURES:
            raise ValueError(
                f"value_features must be one of {VALUE_FEATURES}, got {self.value_features!r}"
            )


PARAMS = Params(
    "creps",
    hyper=CrepsHyper,
    rules={"epsilon": (lambda v: v > 0, "> 0"), "eta_min": (lambda v: v > 0, "> 0")},
    settings=CrepsSettings,
    versioned=True,
    labels={"epsilon": "ε", "eta_min": "η_min"},
)
# Converged once the Newton decrement δ² is below eps^TOL_DECREMENT of the dtype
# (float32 1.2e-7, float64 2.2e-16): the last, full step then leaves ~δ⁴.
TOL_DECREMENT = 1.0
# Below this decrement (|δ| < 0.1) Newton's full step is taken without the line search.
QUADRATIC_PHASE = 1e-2
N_LINESEARCH = 12  # step sizes 1, 1/2, ..., 2^-11
# Damping of the Newton system, relative to the largest curvature: every iteration
# tries each (step size, damping) pair at once and keeps the best that satisfies
# Armijo's rule (docs/decisions.md, "C-REPS dual solver").
DAMPING = (0.0, 1e-2)
# The largest floor of η relative to the residual rewards' spread (standardised units):
# far below the optimum for any ε ≤ log n, so it never binds where ε is reachable
# (docs/algorithms.md §2).
ETA_FLOOR_MAX = 1e-2
ETA_FLOORS = ("relative", "absolute")
VALUE_FEATURES = ("policy+nystroem", "policy")
# The extra value-baseline features of "policy+nystroem": Nyström features with this many
# components and RBF width γ on normalised contexts (landmarks from key 0 where M > 1)
VALUE_NYSTROEM = {"n_components": 10, "gamma": 10.0}
# G features' moments leave n samples room for a KL of about log(n / G) + 0.3: beyond
# it the dual's optimum is the largest reward inside those moments, η falls without
# converging. "policy+nystroem" uses its extra features only where
# n ≥ G · exp(ε + VALUE_MARGIN) (docs/algorithms.md §2).
VALUE_MARGIN = 0.5


class DualSolution(NamedTuple):
    eta: Float[Array, ""]  # temperature, in the rewards' units
    nu: Float[Array, " F"]  # baseline parameters, in the rewards' units
    d: Float[Array, " n"]  # sample weights (0 where masked), Σ d = 1


class DualInfo(NamedTuple):
    residual: Float[Array, ""]  # KKT residual of the standardised dual
    n_iter: Float[Array, ""]  # Newton iterations taken (≤ the budget)
    kl: Float[Array, ""]  # Σ d_i log(n d_i), the sample KL; ≈ ε unless η at its bound
    dual_value: Float[Array, ""]  # g(η, ν) in the rewards' units
    eta_at_bound: Bool[Array, ""]


def dual(eta, nu, R, phi, mask, epsilon):
    """g(η, ν) of docs/algorithms.md §2 over the unmasked samples."""
    n = jnp.sum(mask).astype(R.dtype)
    A = R - phi @ nu
    lse = jax.nn.logsumexp(jnp.where(mask, A / eta, -jnp.inf))
    phi_bar = jnp.sum(jnp.where(mask[:, None], phi, 0.0), axis=0) / n
    return eta * epsilon + nu @ phi_bar + eta * (lse - jnp.log(n))


def weights(eta, nu, R, phi, mask):
    """d = softmax((R − Φν)/η) over the unmasked samples (zero where masked)."""
    A = R - phi @ nu
    return jax.nn.softmax(jnp.where(mask, A / eta, -jnp.inf))


# Jitted with its static budget: eager calls (as in the example above) compile once per
# shape instead of once per call (issue 21: ~400 eager calls exhausted the memory maps).
@partial(jax.jit, static_argnames=("n_iter", "eta_floor"))
@full_precision  # TF32 breaks the whitening (an H200: KL off ε by 1.5)
def solve_dual(
    R: Float[Array, " n"],
    phi: Float[Array, "n F"],
    mask: Bool[Array, " n"],
    epsilon,
    eta_min=1e-8,
    n_iter: int = 20,
    eta_floor: str = "relative",
) -> tuple[DualSolution, DualInfo]:
    """Minimise the C-REPS dual with at most ``n_iter`` Newton steps.

    Args:
        R: rewards of the training samples.
        phi: their context features.
        mask: which samples are in the training set (at least one).
        epsilon: the KL bound ε > 0.
        eta_min: lower bound of η, in the rewards' units.
        n_iter: the most Newton iterations (static).
        eta_floor: "relative" (the default): the bound is at most ``ETA_FLOOR_MAX``
            times the residual rewards' spread, so that rewards × c give the same
            weights for any c > 0; "absolute": η ≥ η_min always (the paper's
            experiments: at a tiny spread the bound binds and KL stays below ε).

    Returns:
        ``(DualSolution, DualInfo)``; never raises inside jit.
    """
    if eta_floor not in ETA_FLOORS:
        raise ValueError(f"eta_floor must be one of {ETA_FLOORS}, got {eta_floor!r}")
    z = _standardise(R, phi, mask, eta_min, eta_floor == "relative")
    x, n_taken = _newton(z, mask, epsilon, n_iter)
    return _solution(z, x, n_taken, R, phi, mask, epsilon)


class _Standardised(NamedTuple):
    """The equivalent, well-conditioned problem (module docstring) and its way back."""

    n: Float[Array, ""]  # unmasked samples
    psi: Float[Array, "n F"]  # orthonormal basis of the centred features, ψᵀψ = n I
    keep: Bool[Array, " F"]  # its directions above the rank cut-off
    S: Float[Array, " F"]  # singular values of the centred Φ
    Vt: Float[Array, "F F"]
    Rz: Float[Array, " n"]  # standardised residual rewards
    c: Float[Array, " F"]  # the least-squares baseline's coefficients on ψ
    scale: Float[Array, ""]  # the residual's standard deviation
    pow2: Float[Array, ""]  # the power of two that divided R
    eta_lo: Float[Array, ""]  # η's floor in standardised units


def _standardise(R, phi, mask, eta_min, relative: bool = True) -> _Standardised:
    dtype = R.dtype
    n = jnp.sum(mask).astype(dtype)
    # g depends on ν only through Φν, so any basis of span(Φ) gives the same weights:
    # an orthonormal one (thin SVD of the masked Φ, scaled to ψᵀψ = n I) keeps the
    # Newton system well conditioned (raw quadratic features are nearly collinear).
    # Centred first: g = ηε + η log mean exp((R − (Φ − Φ̄)ν)/η) exactly, so Φ's
    # constant direction (the bias feature; every direction where all contexts are
    # equal) carries no information. Left in, it is a null direction of the Newton
    # system whose float32 gradient noise was divided by a floored curvature: ν ran
    # off to ~1e3 and A = R − ψν lost the digits that set KL (|KL − ε| up to 0.24).
    phi_m = jnp.where(mask[:, None], phi, 0.0)
    phi_m = jnp.where(mask[:, None], phi_m - jnp.sum(phi_m, axis=0) / n, 0.0)
    U, S, Vt = thin_svd(phi_m)
    keep = S > 1e-6 * jnp.maximum(S[0], jnp.finfo(dtype).tiny)
    psi = jnp.where(keep, U * jnp.sqrt(n), 0.0)
    # R → R − m − ψc (the least-squares baseline) is the exact shift ν → ν − c of
    # the dual; it removes the context-dependent part of the rewards, which a
    # converging policy makes much larger than the exploration-induced part, so the
    # float32 softmax sees the part that matters. Then standardise (η, ν scale).
    # First a power of two near the largest |R| divides everything: exact in floating
    # point (results are bit for bit those without it), and no square overflows
    # (rewards of 1e20 in float32 would: e² > 3.4e38).
    R_m = jnp.where(mask, R, 0.0)
    r_max = jnp.max(jnp.abs(R_m))
    pow2 = jnp.where(
        jnp.isfinite(r_max) & (r_max > 0),
        jnp.ldexp(jnp.ones((), dtype), jnp.frexp(r_max)[1] - 1),
        1.0,
    )
    R_m = R_m / pow2
    m = jnp.sum(R_m) / n
    c = psi.T @ jnp.where(mask, R_m - m, 0.0) / n
    e = jnp.where(mask, R_m - m - psi @ c, 0.0)
    e_std = jnp.sqrt(jnp.sum(e**2) / n)
    # Rewards that the features explain exactly: any η gives uniform weights.
    tiny = 1e-12 * (1.0 / pow2 + jnp.max(jnp.abs(R_m)))
    scale = jnp.where(e_std > tiny, e_std, 1.0 / pow2)
    Rz = e / scale
    # η's floor in standardised units: η_min in the rewards' units; with a relative
    # floor never above ETA_FLOOR_MAX of their spread, so that rewards × 1e-12 learn as
    # rewards × 1 do (an absolute floor binds where the spread is below ~η_min /
    # ETA_FLOOR_MAX: KL far below ε). 1e-30 where η_min / scale underflows (reward
    # spreads above ~1e22), so that A/η stays finite. Between the two the floors agree.
    eta_lo = jnp.maximum(eta_min / pow2 / scale, 1e-30)
    if relative:
        eta_lo = jnp.minimum(eta_lo, ETA_FLOOR_MAX)
    return _Standardised(n, psi, keep, S, Vt, Rz, c, scale, pow2, eta_lo)


@full_precision  # TF32 products would lose the basis' orthogonality
def thin_svd(A: Float[Array, "n F"]):
    """A = U diag(S) Vᵀ, U [n, k] orthonormal, S descending, k = min(n, F).

    On the CPU LAPACK's SVD. On accelerators a Householder QR written in jnp (F
    reflectors, unrolled: every batch element at once) followed by the SVD of the
    small F × F factor R: cuSOLVER computes the SVD of a tall matrix one batch
    element at a time, with the full n × n U (``benchmarks/update_cost.py`` measures
    both). The two agree to rounding in S and in the span of U (Householder QR is
    backward stable, and U = Q U_R); U's columns may differ in sign, or by a rotation
    where singular values repeat, which the dual does not see (it uses the span).
    Entries are assumed O(1) (centred features): the column norms are not rescaled.
    """
    return jax.lax.platform_dependent(A, cpu=direct_svd, default=householder_svd)


def direct_svd(A: Float[Array, "n F"]):
    """``jnp.linalg.svd``'s thin SVD as a tuple (the other route's output structure)."""
    return tuple(jnp.linalg.svd(A, full_matrices=False))


def householder_svd(A: Float[Array, "n F"]):
    """Thin SVD through a Householder QR in jnp: A = Q R, R = U_R S Vᵀ, U = Q U_R."""
    n, F = A.shape
    if n < F:  # fewer samples than features: A is small, and its U is n × n
        return direct_svd(A)
    rows = jnp.arange(n)
    R = A
    reflectors = []
    for k in range(F):
        x = jnp.where(rows >= k, R[:, k], 0.0)
        norm = jnp.sqrt(jnp.sum(x**2))
        alpha = jnp.where(x[k] >= 0, -norm, norm)
        v = x.at[k].add(-alpha)
        vv = jnp.sum(v**2)
        beta = jnp.where(vv > 0, 2.0 / jnp.where(vv > 0, vv, 1.0), 0.0)
        R = R - (beta * v)[:, None] * (v @ R)[None, :]
        reflectors.append((v, beta))
    Q = jnp.eye(n, F, dtype=A.dtype)
    for v, beta in reversed(reflectors):
        Q = Q - (beta * v)[:, None] * (v @ Q)[None, :]
    U_R, S, Vt = jnp.linalg.svd(jnp.triu(R[:F]), full_matrices=False)
    return Q @ U_R, S, Vt


def _derivatives(x, z: _Standardised, mask, epsilon):
    """Value, gradient and Hessian in (t, ν') from one pass (docs/algorithms.md §2's gradient).

    With u_i = (A_i/η, ψ_i) and d the weights, ∇²_(η,ν) g = Cov_d(u) / η; the
    chain rule through η = η_lo + eᵗ adds g_η eᵗ to the (t, t) entry.
    """
    n, psi = z.n, z.psi
    et = jnp.exp(x[0])
    eta, nu = z.eta_lo + et, x[1:]
    A = jnp.where(mask, z.Rz - psi @ nu, 0.0)
    logits = jnp.where(mask, A / eta, -jnp.inf)
    lse = jax.nn.logsumexp(logits)
    d = jnp.exp(logits - lse)
    psi_bar = jnp.sum(jnp.where(mask[:, None], psi, 0.0), axis=0) / n
    lme = lse - jnp.log(n)
    value = eta * epsilon + nu @ psi_bar + eta * lme
    u = jnp.concatenate([(A / eta)[:, None], psi], axis=1)
    u_mean = d @ u
    g_eta = epsilon + lme - u_mean[0]
    grad = jnp.concatenate([(g_eta * et)[None], psi_bar - u_mean[1:]])
    centred = u - u_mean
    H = (centred * d[:, None]).T @ centred / eta
    J = jnp.concatenate([et[None], jnp.ones_like(nu)])
    H = H * J[:, None] * J[None, :]
    H = H.at[0, 0].add(g_eta * et)
    return value, grad, H


def _newton(z: _Standardised, mask, epsilon, max_iter: int):
    """Damped Newton steps in x = (t, ν') until converged, at most ``max_iter``.

    Converged: the Newton decrement δ² = gᵀ|H|⁻¹g at the current point is below
    ``TOL_DECREMENT`` of the dtype (the step then taken is the last one), or no trial
    point satisfied Armijo's rule (the point is at rounding level). Returns x and the
    number of iterations taken. Under ``vmap`` each lane stops at its own iteration
    (the batched ``while_loop`` freezes finished lanes), so a run's result does not
    depend on the runs it is batched with; the batch costs its slowest lane.
    """
    dtype = z.Rz.dtype
    eps = jnp.finfo(dtype).eps
    tol = jnp.asarray(eps**TOL_DECREMENT, dtype)

    def objective(x):
        return dual(z.eta_lo + jnp.exp(x[0]), x[1:], z.Rz, z.psi, mask, epsilon)

    steps = 0.5 ** jnp.arange(N_LINESEARCH, dtype=dtype)
    damping = jnp.asarray(DAMPING, dtype)

    def newton(carry):
        x, it, _ = carry
        f0, g, H = _derivatives(x, z, mask, epsilon)
        evals, evecs = jnp.linalg.eigh(H)
        scale_h = 1.0 + jnp.max(jnp.abs(evals))
        # Directions for |Λ| + μ, μ from pure Newton to nearly a gradient step: where
        # the weights collapse onto a few samples H is nearly singular in ν, and the
        # undamped step is useless at any length (the solver stalled there before).
        curv = jnp.maximum(jnp.abs(evals)[None, :], 1e-10 * scale_h) + damping[:, None] * scale_h
        g_eig = evecs.T @ g
        decrement = jnp.sum(g_eig**2 / curv[0])
        directions = -(g_eig[None, :] / curv) @ evecs.T  # [n_damping, F + 1]
        trial = x + steps[:, None, None] * directions[None, :, :]  # [steps, damping, F + 1]
        trial = trial.reshape(-1, x.shape[0])
        f_trial = jax.vmap(objective)(trial)
        decrease = (steps[:, None] * (directions @ g)[None, :]).reshape(-1)
        ok = (f_trial <= f0 + 1e-4 * decrease) & jnp.isfinite(f_trial)
        f_ok = jnp.where(ok, f_trial, jnp.inf)
        k = jnp.argmin(f_ok)  # the best accepted trial
        # Near the optimum (Newton's quadratic phase) the dual values of the trials
        # differ by less than their rounding, and picking the lowest picks noise: take
        # the full undamped step there unless another trial is lower beyond rounding.
        f_full = f_trial[0]  # step size 1, no damping
        f_best = jnp.minimum(f0, f_ok[k])
        full = (
            (decrement <= QUADRATIC_PHASE)
            & jnp.isfinite(f_full)
            & (f_full <= f_best + 8 * eps * (1.0 + jnp.abs(f0)))
        )
        k = jnp.where(full, 0, k)
        move = trial[k] - x
        moved = (full | jnp.any(ok)) & (jnp.max(jnp.abs(move)) > 1e-14)
        x_new = jnp.where(moved, trial[k], x)
        converged = (decrement <= tol) | ~moved
        return x_new, it + 1, converged

    def more(carry):
        _, it, converged = carry
        return (it < max_iter) & ~converged

    x0 = jnp.concatenate([_start_t(z, epsilon)[None], jnp.zeros(z.psi.shape[1], dtype)])
    x, it, _ = jax.lax.while_loop(more, newton, (x0, jnp.zeros((), jnp.int32), False))
    return x, it


def _start_t(z: _Standardised, epsilon):
    """t0 of η = η_lo + eᵗ: η's optimum for normal residuals, η ≈ 1/√(2ε).

    Tilting a standard normal by exp(x/η) gives N(1/η, 1), whose KL is 1/(2η²), so the
    standardised residuals (unit spread) start near their solution; ν' = 0 is the
    least-squares baseline. Above the floor: 2 η_lo where the floor lies above it
    (rewards whose spread is below η_min).
    """
    eta0 = jax.lax.rsqrt(2.0 * jnp.asarray(epsilon, z.Rz.dtype))
    return jnp.log(jnp.maximum(eta0 - z.eta_lo, z.eta_lo))


def _solution(z: _Standardised, x, n_taken, R, phi, mask, epsilon):
    """The weights, the KKT residual and the solution in the rewards' units."""
    eta_z = z.eta_lo + jnp.exp(x[0])
    nu_z = x[1:]
    # KKT residual in (η, ν): the η-part only counts a push away from the bound.
    g_eta, g_nu = jax.grad(dual, argnums=(0, 1))(eta_z, nu_z, z.Rz, z.psi, mask, epsilon)
    at_bound = eta_z <= 2.0 * z.eta_lo + 1e-12
    g_eta = jnp.where(at_bound, jnp.minimum(g_eta, 0.0), g_eta)
    residual = jnp.maximum(jnp.abs(g_eta), jnp.max(jnp.abs(g_nu)))

    d = weights(eta_z, nu_z, z.Rz, z.psi, mask)
    n = z.n
    kl = jnp.sum(jnp.where(d > 0, d * jnp.log(jnp.where(d > 0, n * d, 1.0)), 0.0))
    # Back to the rewards' units: Φν = ψ(c + scale ν'), with Φ = U S Vᵀ and ψ = U √n.
    eta = eta_z * z.scale * z.pow2
    S, keep = z.S, z.keep
    coef = jnp.where(keep, (z.c + z.scale * nu_z) * jnp.sqrt(n) / jnp.where(keep, S, 1.0), 0.0)
    nu = (z.Vt.T @ coef) * z.pow2
    info = DualInfo(
        residual=residual,
        n_iter=n_taken.astype(R.dtype),
        kl=kl,
        dual_value=dual(eta, nu, R, phi, mask, epsilon),
        eta_at_bound=at_bound,
    )
    return DualSolution(eta, nu, d), info
