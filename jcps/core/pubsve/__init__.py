"""PUBSVE: positive upper boundary support vector estimation (paper §3.2; docs/algorithms.md §3).

Rewards are shifted, r ← r − min r ≥ 0. Model V̂(s) = b + Σ α_i k(s_i, s). Primal
min ½αᵀKα + (H/2)b² s.t. b + (Kα)_i ≥ r_i. Dual (α = λ, b = Σλ/H):

    min_{λ ≥ 0}  ½ λᵀ Q λ − rᵀλ,   Q = K + 11ᵀ/H,

which has bound constraints only, so projected SOR applies (Mangasarian &
Musicant 1999): coordinate by coordinate, with the newest λ,

    λ_i ← max(0, λ_i − ω ((Qλ)_i − r_i) / Q_ii),

with Qλ updated incrementally (O(n) per coordinate step). Stops when a sweep's
largest |Δλ_i| is below ``tol`` or after ``max_sweeps``.

Active-set sweeps (version 2; the shrinking of dual coordinate descent for SVMs):
most λ_i are 0 and stay 0 (a few dozen support vectors among hundreds of samples),
yet a sweep spends a sequential step on each. So before every full sweep the solver
sweeps the current support vectors only (λ_i > 0, the first ``active_size`` of them
by index), with the same coordinate rule, at most ``active_sweeps`` times or until
such a sweep changes λ by at most ``tol``; the full sweep that follows re-admits
every coordinate and decides convergence. On PUBSVE problems from aC-REPS runs on
the Rastrigin, 5 full sweeps with 50 active sweeps each left V̂ as close to the
converged fit as 200 plain sweeps (the median deviation 3.6x smaller than after 50
plain sweeps, the largest 1.8x), in a quarter of the time of 50 plain sweeps
(``python -m benchmarks.pubsve_budget``; docs/decisions.md).
``active_sweeps = 0`` is plain SOR (version 1).

Incremental training (paper §3.3): ``incremental_fit`` trains on the new samples
plus the previous fit's support vectors (fixed-capacity buffers with masks); when
the support vectors exceed the capacity, those with the largest λ are kept and
the overflow is counted.

The package: this module holds the model, ``fit``, ``incremental_fit`` and
``predict``; the SOR solve has three implementations, ``sor_xla`` (XLA loops of
coordinate steps: the reference), ``sor_native`` (those loops' sweeps as a C++ CPU
kernel, bit for bit the same, checked against ``sor_xla`` before use) and
``sor_pallas`` (the whole solve as one GPU kernel). ``python -m jcps.core.pubsve``
builds and checks the native kernel and says whether it is on.

Example:
    >>> import jax.numpy as jnp
    >>> s = jnp.linspace(0, 1, 20)[:, None]
    >>> r = -((s[:, 0] - 0.5) ** 2)
    >>> model, info = fit(s, r, jnp.ones(20, bool), H=100.0, gamma=10.0)
    >>> bool(jnp.all(predict(model, s) >= r - 1e-4))
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from numbers import Integral
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from jcps.core.kernels import full_precision, rbf
from jcps.core.params import Params, positive_ints
from jcps.core.pubsve import sor_native, sor_pallas, sor_xla
from jcps.core.pubsve.sor_xla import UNROLL  # noqa: F401  (re-exported: its home until now)

IMPLS = ("auto", "xla", "pallas")
RUN_IMPLS = ("xla", "pallas")  # what a run names (``Static.pubsve.impl``)
# Bumped when a change of code alters the solver's results; part of the hash of every
# sweep configuration that fits PUBSVE. 2: active-set sweeps between the full ones.
VERSION = 2


class PubsveHyper(NamedTuple):
    H: float = 100.0  # offset weight
    gamma: float = 0.0  # RBF width of PUBSVE and SVR; 0: γ = 10·d̄
    omega: float = 1.0  # SOR relaxation


@dataclass(frozen=True)
class PubsveSettings:
    capacity: int = 64  # support vectors carried between fits
    max_sweeps: int = 5  # the SOR budget of full sweeps
    tol: float = 1e-4  # and its stopping rule
    impl: str = "xla"  # "xla" (a fori_loop) or "pallas" (one GPU kernel): same maths
    active_sweeps: int = 50  # before each full sweep, sweeps over the support vectors
    active_size: int = 32  # how many support vectors those cover (the first by index)

    def __post_init__(self):
        positive_ints(self, "pubsve_", ("capacity", "max_sweeps", "active_size"))
        positive_ints(self, "pubsve_", ("active_sweeps",), low=0)
        tol = self.tol
        if isinstance(tol, bool) or not isinstance(tol, int | float) or not 0 < tol < math.inf:
            raise ValueError(f"pubsve_tol must be a finite number > 0, got {tol!r}")
        if self.impl not in RUN_IMPLS:
            raise ValueError(f"pubsve_impl must be one of {RUN_IMPLS}, got {self.impl!r}")


PARAMS = Params(
    "pubsve",
    hyper=PubsveHyper,
    rules={
        "H": (lambda v: v > 0, "> 0"),
        "gamma": (lambda v: v >= 0, ">= 0 (0 selects the rule 10·d̄)"),
        "omega": (lambda v: (v > 0) & (v < 2), "in (0, 2)"),
    },
    settings=PubsveSettings,
    settings_prefix="pubsve_",
    versioned=True,
    first_hashed_version=2,  # version 1 is the absence of these keys in stored hashes
    numerics=("max_sweeps", "active_sweeps", "active_size"),
    labels={"gamma": "γ", "omega": "ω"},
)


class PubsveModel(NamedTuple):
    s: Float[Array, "n M"]  # training contexts
    r: Float[Array, " n"]  # their (unshifted) rewards
    lam: Float[Array, " n"]  # λ = α ≥ 0, zero where masked
    mask: Bool[Array, " n"]
    shift: Float[Array, ""]  # min r, added back by predict
    H: Float[Array, ""]
    gamma: Float[Array, ""]


class PubsveInfo(NamedTuple):
    sweeps: Int[Array, ""]  # full SOR sweeps used (active-set sweeps not counted)
    max_change: Float[Array, ""]  # largest |Δλ_i| of the last sweep
    n_sv: Int[Array, ""]  # support vectors (λ > 0)
    overflow: Int[Array, ""]  # support vectors dropped for lack of capacity
    # max_i (r_i − V̂(s_i)) / range(r) over the training set, ≥ 0: how far the bound
    # undercuts its own data when the sweep budget ends before the tolerance
    violation: Float[Array, ""] | float = 0.0


def kernel_width(s: Float[Array, "n M"], mask: Bool[Array, " n"]):
    """The paper's rule γ = 10 · d̄, d̄ the mean pairwise distance of the contexts."""
    diff = s[:, None, :] - s[None, :, :]
    dist = jnp.sqrt(jnp.maximum(jnp.sum(diff**2, -1), 1e-30))
    pair = mask[:, None] & mask[None, :] & ~jnp.eye(s.shape[0], dtype=bool)
    n_pairs = jnp.maximum(jnp.sum(pair), 1).astype(s.dtype)
    d_bar = jnp.sum(jnp.where(pair, dist, 0.0)) / n_pairs
    return 10.0 * jnp.maximum(d_bar, 1e-6)


def fit(
    s,
    r,
    mask,
    H,
    gamma,
    omega=1.0,
    tol=1e-6,
    max_sweeps: int = 500,
    lam0=None,
    impl: str = "auto",
    active_sweeps: int = 50,
    active_size: int = 32,
):
    """Solve the PUBSVE dual by projected SOR on the unmasked samples.

    Args:
        s: contexts [n, M]; r: rewards [n]; mask: which rows take part.
        H: the offset weight (b → max r as H → 0, b → 0 as H → ∞).
        gamma: RBF width.
        omega: SOR relaxation in (0, 2).
        tol: stop when a sweep's largest |Δλ_i| falls below ``tol`` (in shifted
            reward units, relative to the rewards' range).
        max_sweeps: the budget of full sweeps (static guard of the while loop).
        lam0: a warm start.
        active_sweeps: before each full sweep, at most this many sweeps over the
            support vectors only (static; 0: plain SOR).
        active_size: how many support vectors (the first by index) those sweeps
            cover (static); the others move in the full sweeps only.
        impl: "xla" (``sor_xla``'s ``fori_loop`` of coordinate steps; on the CPU its
            sweeps run as ``sor_native``'s kernel, bit for bit the same), "pallas"
            (the whole solve in one kernel, ``sor_pallas``; interpreted off a GPU) or
            "auto": "pallas" on a GPU, "xla" elsewhere. The two agree to rounding.

    ``impl`` is resolved on every call; the jitted
    solver compiles once per shape and implementation, not once per eager call.

    Returns:
        ``(PubsveModel, PubsveInfo)``; never raises inside jit.
    """
    _check_static(max_sweeps, active_sweeps, active_size)
    return _fit(
        s,
        r,
        mask,
        H,
        gamma,
        omega,
        tol,
        max_sweeps,
        lam0,
        impl=_resolve(impl),
        active_sweeps=active_sweeps,
        active_size=active_size,
    )


def _check_static(max_sweeps, active_sweeps, active_size) -> None:
    for name, value, low in (
        ("max_sweeps", max_sweeps, 1),
        ("active_sweeps", active_sweeps, 0),
        ("active_size", active_size, 1),
    ):
        if isinstance(value, bool) or not isinstance(value, Integral) or value < low:
            raise ValueError(f"pubsve: {name} must be an integer >= {low}, got {value!r}")


_STATIC = ("max_sweeps", "impl", "active_sweeps", "active_size")


@partial(jax.jit, static_argnames=_STATIC)
@full_precision
def _fit(
    s: Float[Array, "n M"],
    r: Float[Array, " n"],
    mask: Bool[Array, " n"],
    H,
    gamma,
    omega=1.0,
    tol=1e-6,
    max_sweeps: int = 500,
    lam0: Float[Array, " n"] | None = None,
    impl: str = "auto",
    active_sweeps: int = 50,
    active_size: int = 32,
) -> tuple[PubsveModel, PubsveInfo]:
    """``fit`` jitted, with ``impl`` already resolved."""
    dtype = r.dtype
    n = s.shape[0]
    shift = jnp.min(jnp.where(mask, r, jnp.inf))
    shift = jnp.where(jnp.isfinite(shift), shift, 0.0)
    rs = jnp.where(mask, r - shift, 0.0)
    scale = jnp.maximum(jnp.max(rs), 1e-30)
    Q = jnp.where(mask[:, None] & mask[None, :], rbf(gamma, s, s) + 1.0 / H, 0.0)
    diag = jnp.where(mask, jnp.diagonal(Q), 1.0)
    lam = jnp.zeros(n, dtype) if lam0 is None else jnp.where(mask, jnp.maximum(lam0, 0.0), 0.0)
    active_size = min(active_size, n)
    if impl == "auto":
        impl = _resolve(impl)
    if impl == "pallas":
        w = jnp.where(mask, omega / diag, 0.0)
        lam, k, change = sor_pallas.sor(
            Q, w, w * rs, lam, tol * scale, max_sweeps, active_sweeps, active_size
        )
    else:
        lam, k, change = sor_xla.sor(
            Q,
            rs,
            diag,
            mask,
            lam,
            omega,
            tol * scale,
            max_sweeps,
            active_sweeps,
            active_size,
            # "native": the kernel's sweeps, where it has λ's dtype (else the loop's)
            native=sor_native.sweeps(dtype) if impl == "native" else None,
        )
    model = PubsveModel(s, r, lam, mask, shift, jnp.asarray(H, dtype), jnp.asarray(gamma, dtype))
    # V̂(s_i) − shift = b + (Kλ)_i = (Qλ)_i, b = Σλ/H (docs/algorithms.md §3)
    violation = jnp.max(jnp.where(mask, rs - Q @ lam, 0.0)) / scale
    info = PubsveInfo(
        k,
        change,
        jnp.sum(lam > 0).astype(jnp.int32),
        jnp.zeros((), jnp.int32),
        jnp.maximum(violation, 0.0),
    )
    return model, info


def _resolve(impl: str) -> str:
    """ "auto" → "pallas" on a GPU, "xla" elsewhere (runs pass theirs explicitly:
    ``Static.pubsve.impl`` is recorded in every sweep's hash); then "xla" → "native"
    where ``jcps.core.pubsve.sor_native`` runs its loops (the same λ, bit for bit)."""
    if impl not in IMPLS:
        raise ValueError(f"pubsve: impl must be one of {IMPLS}, got {impl!r}")
    if impl == "auto":
        impl = default_impl(jax.default_backend())
    if impl == "xla":
        impl = "native" if sor_native.enabled() else "xla"
    return impl


def default_impl(backend: str) -> str:
    """The implementation "auto" resolves to on a backend ("gpu", "cpu", …)."""
    return "pallas" if backend == "gpu" else "xla"


@full_precision
def predict(model: PubsveModel, s: Float[Array, "B M"]) -> Float[Array, " B"]:
    """V̂(s) = min r + Σλ/H + Σ λ_i k(s_i, s)."""
    b = jnp.sum(model.lam) / model.H
    return model.shift + b + rbf(model.gamma, s, model.s) @ model.lam


def incremental_fit(
    previous,
    s_new,
    r_new,
    mask_new,
    H,
    gamma,
    omega=1.0,
    tol=1e-6,
    max_sweeps: int = 500,
    impl: str = "auto",
    active_sweeps: int = 50,
    active_size: int = 32,
):
    """Train on the new samples plus ``previous``'s support vectors (paper §3.3;
    ``_incremental_fit``'s docstring); ``impl`` is resolved on every call."""
    _check_static(max_sweeps, active_sweeps, active_size)
    return _incremental_fit(
        previous,
        s_new,
        r_new,
        mask_new,
        H,
        gamma,
        omega,
        tol,
        max_sweeps,
        impl=_resolve(impl),
        active_sweeps=active_sweeps,
        active_size=active_size,
    )


@partial(jax.jit, static_argnames=_STATIC)
@full_precision
def _incremental_fit(
    previous: PubsveModel,
    s_new: Float[Array, "k M"],
    r_new: Float[Array, " k"],
    mask_new: Bool[Array, " k"],
    H,
    gamma,
    omega=1.0,
    tol=1e-6,
    max_sweeps: int = 500,
    impl: str = "auto",
    active_sweeps: int = 50,
    active_size: int = 32,
) -> tuple[PubsveModel, PubsveInfo]:
    """Train on the new samples plus ``previous``'s support vectors (paper §3.3).

    ``previous`` is a fit over a buffer of capacity C (its support vectors are
    carried, the rest forgotten); the result is again a buffer of capacity C,
    holding the new fit's support vectors with the largest λ, so shapes never
    change. Support vectors beyond C are dropped and counted in ``overflow``.
    """
    capacity = previous.s.shape[0]
    keep = previous.mask & (previous.lam > 0)
    s = jnp.concatenate([previous.s, s_new])
    r = jnp.concatenate([previous.r, r_new])
    mask = jnp.concatenate([keep, mask_new])
    lam0 = jnp.concatenate([jnp.where(keep, previous.lam, 0.0), jnp.zeros_like(r_new)])
    model, info = _fit(
        s,
        r,
        mask,
        H,
        gamma,
        omega,
        tol,
        max_sweeps,
        lam0,
        impl=impl,
        active_sweeps=active_sweeps,
        active_size=active_size,
    )
    # Compact: the C support vectors of largest λ go back into the fixed buffer.
    score = jnp.where(model.lam > 0, model.lam, -1.0)
    _, idx = jax.lax.top_k(score, capacity)
    kept = model.lam[idx] > 0
    overflow = jnp.maximum(info.n_sv - capacity, 0).astype(jnp.int32)
    compact = PubsveModel(
        s[idx],
        r[idx],
        jnp.where(kept, model.lam[idx], 0.0),
        kept,
        model.shift,
        model.H,
        model.gamma,
    )
    return compact, info._replace(overflow=overflow)


def empty(capacity: int, n_context_dims: int, H=100.0, gamma=1.0, dtype=None) -> PubsveModel:
    """A fit with no samples (the start of incremental training)."""
    dtype = dtype or jnp.result_type(float)
    return PubsveModel(
        jnp.zeros((capacity, n_context_dims), dtype),
        jnp.zeros(capacity, dtype),
        jnp.zeros(capacity, dtype),
        jnp.zeros(capacity, bool),
        jnp.zeros((), dtype),
        jnp.asarray(H, dtype),
        jnp.asarray(gamma, dtype),
    )
