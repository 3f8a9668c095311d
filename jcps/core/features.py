"""Context features φ(s) for the linear-Gaussian upper-level policy (docs/algorithms.md §1).

Contexts arrive normalised onto [0, 1]^M (docs/algorithms.md §0). Every feature map puts the
constant feature first (index 0), so that an initial policy mean is the first
column of W for every map.

Maps:
- ``constant``: [1]
- ``linear``: [1, s]  (a linear map alone would be s; jcps keeps the constant so that an
  initial mean can be expressed, see docs/decisions.md)
- ``affine``, ``quadratic``, ``cubic``: all monomials of total degree ≤ 1, 2, 3
- ``nystroem``: [1, k(s, c) K_cc^{-1/2}] with an RBF kernel and ``n_components``
  landmarks (Williams & Seeger 2001).

Example:
    >>> import jax.numpy as jnp
    >>> spec = FeatureSpec("quadratic", n_context_dims=1)
    >>> params = init(spec, None)
    >>> apply(spec, params, jnp.array([0.5])).tolist()
    [1.0, 0.5, 0.25]
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jcps.core.kernels import full_precision, nystroem_normaliser, rbf

FEATURE_NAMES = ("constant", "linear", "affine", "quadratic", "cubic", "nystroem")
_DEGREE = {"constant": 0, "linear": 1, "affine": 1, "quadratic": 2, "cubic": 3}


@dataclass(frozen=True)
class FeatureSpec:
    """Static description of a feature map.

    Args:
        name: one of ``FEATURE_NAMES``.
        n_context_dims: M, the context dimension.
        n_components: Nyström landmarks (``nystroem`` only).
        gamma: RBF width of the Nyström kernel on normalised contexts.
    """

    name: str
    n_context_dims: int
    n_components: int = 10
    gamma: float = 10.0

    def __post_init__(self):
        if self.name not in FEATURE_NAMES:
            raise ValueError(
                f"unknown context feature map {self.name!r}; choose one of {FEATURE_NAMES}"
            )
        if int(self.n_context_dims) < 1:
            raise ValueError(f"n_context_dims must be >= 1, got {self.n_context_dims}")
        if self.name == "nystroem":
            if int(self.n_components) < 1:
                raise ValueError(f"n_components must be >= 1, got {self.n_components}")
            if not float(self.gamma) > 0:
                raise ValueError(f"nystroem gamma must be > 0, got {self.gamma}")

    @property
    def n_features(self) -> int:
        """F, the number of features."""
        if self.name == "nystroem":
            return self.n_components + 1
        return len(_monomials(self.n_context_dims, _DEGREE[self.name]))


class NystroemParams(NamedTuple):
    landmarks: Float[Array, "C M"]
    normaliser: Float[Array, "C C"]  # K_cc^{-1/2}


def _monomials(n_dims: int, degree: int) -> tuple[tuple[int, ...], ...]:
    """Index tuples of all monomials of total degree ≤ ``degree`` (constant first)."""
    out: list[tuple[int, ...]] = []
    for d in range(degree + 1):
        out.extend(itertools.combinations_with_replacement(range(n_dims), d))
    return tuple(out)


def init(spec: FeatureSpec, key: jax.Array | None, dtype=None) -> NystroemParams | None:
    """Parameters of the feature map: Nyström landmarks and K_cc^{-1/2}; None otherwise.

    Landmarks are evenly spaced over [0, 1] for M = 1 and drawn uniformly from the
    normalised context box with ``key`` otherwise (docs/algorithms.md §1).
    """
    if spec.name != "nystroem":
        return None
    dtype = dtype or jnp.result_type(float)
    if spec.n_context_dims == 1:
        landmarks = jnp.linspace(0.0, 1.0, spec.n_components, dtype=dtype)[:, None]
    else:
        if key is None:
            raise ValueError("nystroem features with M > 1 need a key for the landmarks")
        landmarks = jax.random.uniform(key, (spec.n_components, spec.n_context_dims), dtype)
    # sklearn's Nystroem drops eigenvalues below 1e-12 · the largest.
    K = rbf(spec.gamma, landmarks, landmarks)
    return NystroemParams(landmarks, nystroem_normaliser(K, 1e-12))


@full_precision
def apply(spec: FeatureSpec, params, s: Float[Array, " M"]) -> Float[Array, " F"]:
    """φ(s) for one normalised context."""
    if spec.name == "nystroem":
        k = rbf(spec.gamma, s[None, :], params.landmarks)[0]
        return jnp.concatenate([jnp.ones((1,), s.dtype), k @ params.normaliser])
    # Integer powers (lax.integer_pow): exact, and 0**0 = 1 for the constant.
    E = exponents(spec)
    return jnp.stack(
        [jnp.prod(jnp.stack([s[m] ** int(e) for m, e in enumerate(row)])) for row in E]
    )


def exponents(spec: FeatureSpec) -> np.ndarray:
    """Exponent matrix [F, M] of the polynomial maps (for references and docs)."""
    monos = _monomials(spec.n_context_dims, _DEGREE[spec.name])
    out = np.zeros((len(monos), spec.n_context_dims), dtype=int)
    for f, m in enumerate(monos):
        for i in m:
            out[f, i] += 1
    return out
