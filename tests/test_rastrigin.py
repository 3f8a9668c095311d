"""Contextual Rastrigin against cma's BBOB F3."""

import cma.bbobbenchmarks as bbob
import jax
import jax.numpy as jnp
import numpy as np
import oracles as reference
import pytest

from jcps.envs import rastrigin


@pytest.mark.parametrize("D", [1, 2, 5, 10])
def test_f3_matches_cma(D):
    rng = np.random.default_rng(D)
    x_opt = rng.uniform(-4, 4, D)
    X = np.concatenate([rng.uniform(-5, 5, (200, D)), x_opt[None] + rng.normal(0, 1e-3, (5, D))])
    f = bbob.F3(1, zerof=True)
    f(X)  # initialise the shape-dependent arrays, then move the optimum to ours
    f.xopt = x_opt
    f.arrxopt = np.resize(x_opt, X.shape)
    ref = f(X)
    ours = jax.vmap(lambda x: rastrigin.f3(x, jnp.asarray(x_opt)))(jnp.asarray(X))
    np.testing.assert_allclose(np.asarray(ours), ref, rtol=1e-10, atol=1e-9)


def test_f3_minimum_is_zero_at_x_opt():
    x_opt = jnp.array([1.5, -2.0, 0.3])
    assert float(rastrigin.f3(x_opt, x_opt)) == 0.0


@pytest.mark.parametrize(("seed", "M", "N"), [(0, 1, 1), (1, 2, 3), (7, 3, 2)])
def test_optima_inside_the_box_on_a_dense_grid(seed, M, N):
    params = rastrigin.make_params(seed, M, N)
    axis = np.linspace(-5, 5, 61 if M < 3 else 21)
    grid = np.stack(np.meshgrid(*([axis] * M), indexing="ij"), -1).reshape(-1, M)
    a_opt = jax.vmap(lambda s: rastrigin.optimum(params, s))(jnp.asarray(grid))
    assert np.abs(np.asarray(a_opt)).max() <= 5.0


def test_upper_boundary_is_the_best_reward():
    env = rastrigin.make(seed=0)
    s = jnp.asarray(env.test_contexts)
    a_opt = jax.vmap(lambda c: rastrigin.optimum(env.params, c))(s)
    np.testing.assert_allclose(
        np.asarray(jax.vmap(env.reward_fn)(s, a_opt)), env.test_optimum, atol=1e-12
    )
    a = jnp.linspace(-5, 5, 2001)[:, None]
    # every tenth test context against the 2001 actions, in one compiled program
    grid = jax.jit(jax.vmap(lambda c: jax.vmap(lambda x: env.reward_fn(c, x))(a)))
    r = np.asarray(grid(s[::10]))
    assert r.shape == (len(s[::10]), 2001)
    assert np.all(r.max(axis=1) <= np.asarray(env.test_optimum)[::10] + 1e-12)


def test_numpy_reference_reward_agrees():
    env = rastrigin.make(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(50):
        s, a = rng.uniform(-5, 5, 1), rng.uniform(-6, 6, 1)
        assert float(env.reward_fn(jnp.asarray(s), jnp.asarray(a))) == pytest.approx(
            reference.rastrigin_reward(env.params, s, a), rel=1e-12, abs=1e-12
        )
