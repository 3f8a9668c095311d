"""ε-SVR against scikit-learn's SVR, and the aC-REPS selection."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats
from sklearn.svm import SVR

from jcps.core import kernels, svr
from jcps.core import training_set as acreps
from jcps.core.kernels import rbf

fit = jax.jit(svr.fit, static_argnames="n_iter")


@pytest.mark.parametrize(
    ("n", "M", "gamma", "n_landmarks"),
    [
        (200, 1, 3.0, 0),
        (1000, 2, 10.0, 0),
        # 2000 FISTA steps on the exact 5000 x 5000 kernel: a minute on two cores
        pytest.param(5000, 1, 3.3, 0, marks=pytest.mark.slow),
        (5000, 1, 3.3, 64),
        (5000, 2, 5.0, 100),
    ],
)
def test_matches_sklearn(n, M, gamma, n_landmarks):
    rng = np.random.default_rng(n)
    s = rng.uniform(size=(n, M))
    y = 2 * np.sin(6 * s.sum(1)) - 0.3 * rng.exponential(size=n) + 3
    z = (y - y.mean()) / y.std()
    ref = SVR(kernel="rbf", gamma=gamma, C=1.0, epsilon=0.1, tol=1e-6).fit(s, z)
    test = rng.uniform(size=(200, M))
    expected = ref.predict(test) * y.std() + y.mean()
    landmarks = kernels.box_grid(n_landmarks, M) if n_landmarks else None
    # The runner's default (ADMM, 50 steps) with landmarks; FISTA needs thousands.
    n_iter = 50 if n_landmarks else 2000
    model, info = fit(
        jnp.asarray(s), jnp.asarray(y), jnp.ones(n, bool), gamma, n_iter=n_iter, landmarks=landmarks
    )
    got = np.asarray(svr.predict(model, jnp.asarray(test)))
    # Within 2 % of the targets' spread (sklearn's tube is 10 %): FISTA after 2000
    # steps on the exact kernel, ADMM after 50 on a Nyström grid of landmarks.
    assert np.abs(got - expected).max() < 0.02 * y.std()
    assert float(info.kkt_violation) < 0.05


def test_admm_dual_is_feasible_and_consistent():
    """β from the ADMM multiplier is a feasible dual point, and w = Zᵀβ at the optimum."""
    rng = np.random.default_rng(3)
    s = rng.uniform(size=(800, 2))
    y = np.cos(4 * s[:, 0]) * s[:, 1] + 0.2 * rng.normal(size=800)
    mask = jnp.asarray(rng.uniform(size=800) < 0.8)
    model, info = svr.fit(
        jnp.asarray(s), jnp.asarray(y), mask, 5.0, n_iter=400, landmarks=kernels.box_grid(64, 2)
    )
    beta = np.asarray(model.beta)
    assert np.all(np.abs(beta) <= 1.0 + 1e-6) and np.all(beta[~np.asarray(mask)] == 0)
    assert abs(beta.sum()) < 1e-2 * np.abs(beta).sum()
    Z = np.where(
        np.asarray(mask)[:, None],
        np.asarray(rbf(5.0, jnp.asarray(s), model.landmarks) @ model.normaliser),
        0.0,
    )
    np.testing.assert_allclose(Z.T @ beta, np.asarray(model.w), atol=2e-2 * np.abs(model.w).max())
    assert float(info.kkt_violation) < 0.05


@pytest.mark.parametrize("n_landmarks", [0, 16])
def test_degenerate_targets_are_finite(n_landmarks):
    s = jnp.linspace(0, 1, 30)[:, None]
    lm = kernels.box_grid(n_landmarks, 1) if n_landmarks else None
    for y in (jnp.full(30, 5.0), jnp.full(30, -1e6), jnp.zeros(30)):
        model, _ = svr.fit(s, y, jnp.ones(30, bool), 3.0, n_iter=50, landmarks=lm)
        np.testing.assert_allclose(np.asarray(svr.predict(model, s)), np.asarray(y), atol=1e-6)
    for one in (jnp.arange(30) == 3, jnp.zeros(30, bool)):  # one sample, none
        model, _ = svr.fit(s, jnp.arange(30.0), one, 3.0, n_iter=50, landmarks=lm)
        assert np.all(np.isfinite(np.asarray(svr.predict(model, s))))
    # Duplicate contexts and rewards of 1e6 or 1e-6 in scale: the fit scales with them.
    dup = jnp.repeat(jnp.linspace(0, 1, 10), 3)[:, None]
    for scale in (1e6, 1e-6):
        y = scale * jnp.sin(4 * dup[:, 0])
        model, _ = svr.fit(dup, y, jnp.ones(30, bool), 3.0, n_iter=200, landmarks=lm)
        err = np.abs(np.asarray(svr.predict(model, dup)) - np.asarray(y)).max()
        assert np.isfinite(err) and err < 0.3 * scale


def test_softmax_selection_probabilities_and_no_repeats():
    r_bar = jnp.array([0.0, 0.1, 0.3, -0.2, 0.25])
    mask = jnp.array([True, True, True, True, False])
    tau = 10.0
    keys = jax.random.split(jax.random.key(0), 20000)
    idx, ok = jax.vmap(lambda k: acreps.select(k, r_bar, mask, tau, 1))(keys)
    counts = np.bincount(np.asarray(idx[:, 0]), minlength=5)
    assert counts[4] == 0 and np.all(np.asarray(ok))
    p = np.exp(tau * np.asarray(r_bar[:4]))
    p /= p.sum()
    # Chi-square goodness of fit with a fixed seed: the draw follows exp(τ r̄).
    assert stats.chisquare(counts[:4], p * counts.sum()).pvalue > 1e-3
    idx3, ok3 = jax.vmap(lambda k: acreps.select(k, r_bar, mask, tau, 4))(keys[:500])
    assert all(len(set(row)) == 4 for row in np.asarray(idx3).tolist())
    assert np.all(np.asarray(ok3))
    _, ok5 = acreps.select(keys[0], r_bar, mask, tau, 5)  # more than valid: one masked
    assert int(np.sum(np.asarray(ok5))) == 4


def test_normalised_rewards_map_bounds_to_one_and_zero():
    r = jnp.array([1.0, 0.0, 0.5])
    upper = jnp.array([1.0, 1.0, 1.0])
    level = jnp.array([0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        np.asarray(acreps.normalised_rewards(r, upper, level, jnp.ones(3, bool))), [1, 0, 0.5]
    )
    # V̂ = r̃: the guarded denominator keeps it finite.
    out = acreps.normalised_rewards(r, level, level, jnp.ones(3, bool))
    assert np.all(np.isfinite(np.asarray(out)))


def test_reservoir_fills_then_samples_uniformly():
    index = jnp.full(10, -1, jnp.int32)
    index, changed = acreps.reservoir(jax.random.key(0), index, jnp.int32(0), 6)
    assert np.asarray(index).tolist()[:6] == list(range(6)) and int(changed.sum()) == 6
    hits = np.zeros(1000)
    reservoir = jax.jit(acreps.reservoir, static_argnums=3)  # one compilation, 200 draws
    for i in range(200):
        idx = jnp.arange(10, dtype=jnp.int32)
        idx, _ = reservoir(jax.random.key(i), idx, jnp.int32(10), 990)
        hits[np.asarray(idx)] += 1
    # Each of the 1,000 rows is kept with probability 10/1000 (roughly uniform).
    assert hits[:500].sum() == pytest.approx(hits[500:].sum(), rel=0.25)
