"""Catapult: closed-form hit points against a stepping-and-bisection NumPy reference."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles as reference
import pytest

from jcps.envs import catapult


def test_hit_points_match_stepping_reference():
    rng = np.random.default_rng(0)
    theta = np.concatenate([rng.uniform(0, np.pi / 2, 2000), [0.0, np.pi / 2, 0.0, np.pi / 2]])
    v = np.concatenate([rng.uniform(5, 10, 2000), [5.0, 10.0, 10.0, 5.0]])
    a = np.stack([theta, v], 1)
    ours = np.asarray(jax.vmap(catapult.hit_point)(jnp.asarray(a)))
    ref = np.array([reference.catapult_hit(t, u) for t, u in zip(theta, v, strict=True)])
    # The reference resolves the crossing to its bisection's precision; 1e-6 m.
    np.testing.assert_allclose(ours, ref, atol=1e-6)
    # Shots that land on the hill's slopes are among them.
    on_slope = (ref > 4) & (ref < 7)
    assert on_slope.sum() > 100


def test_extreme_angles():
    assert float(catapult.hit_point(jnp.array([np.pi / 2, 7.0]))) == pytest.approx(0.0, abs=1e-9)
    # θ = 0 lands on the first (downhill) segment at x = v² / (2 g) · 2 · 0.25.
    assert float(catapult.hit_point(jnp.array([0.0, 5.0]))) == pytest.approx(25 / 19.6, rel=1e-12)


def test_reward_and_clipping():
    s = jnp.array([4.0])
    r = catapult.reward(s, jnp.array([0.8, 7.0]))
    x = catapult.hit_point(jnp.array([0.8, 7.0]))
    assert float(r) == pytest.approx(-abs(4.0 - float(x)) - 3.5)
    # Out-of-range actions are clipped inside the reward.
    assert float(catapult.reward(s, jnp.array([3.0, 20.0]))) == float(
        catapult.reward(s, jnp.array([np.pi / 2, 10.0]))
    )


def test_best_reward_bounds_every_sample():
    s, value, best = catapult.best_rewards(21)
    # computed once however the call spells its arguments (make() passes them all)
    assert catapult.best_rewards(21.0, catapult.VELOCITY_PENALTY)[1] is value
    rng = np.random.default_rng(1)
    a = np.stack([rng.uniform(0, np.pi / 2, 20000), rng.uniform(5, 10, 20000)], 1)
    r = np.asarray(
        jax.vmap(jax.vmap(catapult.reward, (None, 0)), (0, None))(
            jnp.asarray(s[:, None]), jnp.asarray(a)
        )
    )
    assert np.all(r.max(axis=1) <= value + 1e-9)
    # The stored best actions reach the stored values.
    rb = np.asarray(jax.vmap(catapult.reward)(jnp.asarray(s[:, None]), jnp.asarray(best)))
    np.testing.assert_allclose(rb, value, atol=1e-12)


def test_shoot_returns_the_jitted_reward():
    """``shoot`` (host-side, jitted once per batch size) gives ``reward``'s values, for
    a batch and for one shot, to float32 rounding."""
    rng = np.random.default_rng(1)
    s = rng.uniform(2, 10, 64)
    a = np.stack([rng.uniform(0, np.pi / 2, 64), rng.uniform(5, 10, 64)], 1)
    ref = np.asarray(jax.vmap(catapult.reward)(jnp.asarray(s[:, None]), jnp.asarray(a)))
    np.testing.assert_allclose(catapult.shoot(s, a), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(catapult.shoot(s[3], a[3]), ref[3:4], rtol=1e-5, atol=1e-5)


def test_bad_input():
    with pytest.raises(ValueError, match="outside"):
        catapult.shoot([11.0], [[0.5, 7.0]])
    with pytest.raises(ValueError, match="non-finite action"):
        catapult.shoot([4.0], [[np.nan, 7.0]])
    with pytest.raises(ValueError, match="shape"):
        catapult.shoot([4.0, 5.0], [[0.5, 7.0]])
    # Inside jit: a finite penalty instead of NaN (one bad sample must not poison a sweep).
    r = jax.jit(catapult.reward)(jnp.array([4.0]), jnp.array([jnp.inf, 7.0]))
    assert float(r) == catapult.PENALTY
    assert catapult.PENALTY < -(15 + 10 * 0.5)


def test_the_benchmark_baseline_computes_the_same_reward():
    """``make bench``'s NumPy loop on the catapult must do jcps's task: its reward
    (benchmarks/reference.py) equals the JAX one on random shots, to rounding."""
    from benchmarks import reference as baseline

    rng = np.random.default_rng(1)
    for _ in range(300):
        s = rng.uniform(2, 10)
        a = np.array([rng.uniform(-0.2, 1.8), rng.uniform(4, 11)])
        r = float(catapult.reward(jnp.array([s]), jnp.asarray(a)))
        assert baseline.catapult_reward(np.array([s]), a) == pytest.approx(r, abs=1e-12)
