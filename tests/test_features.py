"""Context feature maps."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcps.core import features
from jcps.core.features import FeatureSpec


@pytest.mark.parametrize(("name", "degree"), [("affine", 1), ("quadratic", 2), ("cubic", 3)])
@pytest.mark.parametrize("M", [1, 2, 3])
def test_polynomial_features_are_all_monomials(name, degree, M):
    spec = FeatureSpec(name, M)
    s = np.random.default_rng(M).uniform(size=M)
    phi = np.asarray(features.apply(spec, None, jnp.asarray(s)))
    # Reference: every exponent vector with total degree <= degree, by brute force.
    ref = sorted(
        np.prod(s ** np.array(e))
        for e in itertools.product(range(degree + 1), repeat=M)
        if sum(e) <= degree
    )
    assert phi[0] == 1.0
    assert spec.n_features == len(ref)
    np.testing.assert_allclose(sorted(phi), ref, rtol=1e-12)


def test_nystroem_reproduces_the_kernel_on_landmarks():
    spec = FeatureSpec("nystroem", 1, n_components=10, gamma=5.0)
    params = features.init(spec, None)
    phi = jax.vmap(lambda s: features.apply(spec, params, s))(params.landmarks)
    assert phi.shape == (10, 11)
    np.testing.assert_array_equal(np.asarray(phi[:, 0]), 1.0)
    K = np.exp(-5.0 * (np.asarray(params.landmarks) - np.asarray(params.landmarks).T) ** 2)
    np.testing.assert_allclose(np.asarray(phi[:, 1:] @ phi[:, 1:].T), K, atol=1e-8)


def test_nystroem_2d_landmarks_from_key():
    spec = FeatureSpec("nystroem", 2, n_components=5)
    a = features.init(spec, jax.random.key(0))
    b = features.init(spec, jax.random.key(0))
    np.testing.assert_array_equal(np.asarray(a.landmarks), np.asarray(b.landmarks))
    assert a.landmarks.shape == (5, 2)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(name="quartic", n_context_dims=1), "unknown context feature map 'quartic'"),
        (dict(name="affine", n_context_dims=0), "n_context_dims"),
        (dict(name="nystroem", n_context_dims=1, gamma=-1.0), "gamma"),
    ],
)
def test_bad_specs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FeatureSpec(**kwargs)
