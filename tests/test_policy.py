"""Weighted ML fit against NumPy least squares; sampling and bounds."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as reference
import pytest

from jcps.core import policy


@pytest.mark.parametrize("covariance_mean", ["old", "new"])
@pytest.mark.parametrize("ridge", [0.0, 1e-4, 1.0])
def test_fit_matches_lstsq(covariance_mean, ridge):
    rng = np.random.default_rng(0)
    n, F, N = 200, 4, 3
    phi = np.concatenate([np.ones((n, 1)), rng.uniform(size=(n, F - 1))], 1)
    theta = rng.normal(size=(n, N))
    d = rng.dirichlet(np.ones(n))
    old = policy.PolicyState(jnp.asarray(rng.normal(size=(N, F))), jnp.eye(N))
    new = policy.fit(
        jnp.asarray(phi), jnp.asarray(theta), jnp.asarray(d), old, ridge, covariance_mean
    )
    mean_old = phi @ np.asarray(old.W).T if covariance_mean == "old" else None
    W_ref, Sigma_ref = reference.weighted_fit(phi, theta, d, ridge, mean_old)
    np.testing.assert_allclose(np.asarray(new.W), W_ref, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(np.asarray(new.Sigma), Sigma_ref, rtol=1e-9, atol=1e-11)
    S = np.asarray(new.Sigma)
    np.testing.assert_array_equal(S, S.T)
    assert np.linalg.eigvalsh(S).min() > 0


def test_collapsed_weights_keep_sigma_positive_definite():
    phi = jnp.asarray(np.random.default_rng(1).uniform(size=(50, 3)))
    theta = jnp.zeros((50, 2))
    d = jnp.zeros(50).at[7].set(1.0)
    old = policy.init(jnp.zeros(2), 3, 1.0)
    new = policy.fit(phi, theta, d, old, 1e-10)
    assert np.all(np.isfinite(np.asarray(new.W)))
    assert np.linalg.eigvalsh(np.asarray(new.Sigma)).min() > 0


def test_init_and_clipped_mean_and_samples():
    state = policy.init(jnp.array([0.5, 9.0]), 3, 2.0)
    np.testing.assert_array_equal(np.asarray(state.W[:, 1:]), 0)
    np.testing.assert_allclose(np.asarray(state.Sigma), 4.0 * np.eye(2))
    lo, hi = jnp.array([-1.0, -1.0]), jnp.array([1.0, 1.0])
    phi = jnp.array([1.0, 0.3, 0.09])
    np.testing.assert_allclose(np.asarray(policy.mean(state, phi, lo, hi)), [0.5, 1.0])
    keys = jax.random.split(jax.random.key(0), 2000)
    samples = np.asarray(jax.vmap(lambda k: policy.sample(k, state, phi, lo, hi))(keys))
    assert samples.min() >= -1.0 and samples.max() <= 1.0
    assert np.mean(samples[:, 1] == 1.0) > 0.99  # mean 9 clipped to the box edge


def test_bad_covariance_mean():
    with pytest.raises(ValueError, match="covariance_mean"):
        policy.fit(
            jnp.ones((3, 1)),
            jnp.ones((3, 1)),
            jnp.ones(3) / 3,
            policy.init(jnp.zeros(1), 1, 1.0),
            0.0,
            "newest",
        )


def test_rank_deficient_fit_stays_factorable_in_float32():
    """30 weighted samples of 60 parameters: Σ is floored, not left singular."""
    rng = np.random.default_rng(3)
    theta = jnp.asarray(rng.normal(0, 50, (30, 60)), jnp.float32)
    phi = jnp.ones((30, 1), jnp.float32)
    d = jnp.asarray(rng.dirichlet(np.ones(30)), jnp.float32)
    old = policy.init(jnp.zeros(60, jnp.float32), 1, 50.0)
    new = policy.fit(phi, theta, d, old, ridge=1e-4)
    L = np.asarray(jnp.linalg.cholesky(new.Sigma))
    assert np.all(np.isfinite(L))
    # the floor is SIGMA_FLOOR of the mean variance, no more
    raw = np.asarray(new.Sigma) - policy.SIGMA_FLOOR * np.trace(new.Sigma) / 60 * np.eye(60)
    assert np.linalg.eigvalsh(raw.astype(np.float64)).min() < 1e-2 * np.trace(raw) / 60
