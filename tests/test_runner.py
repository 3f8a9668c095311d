"""The runner: vmap equals the loop, one compilation, learning, bad input."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcps import envs
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema

ENV = envs.make("rastrigin")
SMALL = schema.make_static(FeatureSpec("quadratic", 1), n_updates=4, update_every=50)
SMALL_ACREPS = schema.make_static(
    FeatureSpec("quadratic", 1),
    n_updates=4,
    update_every=50,
    method="acreps",
    svr_max_samples=100,
    svr_iters=30,
)


@pytest.mark.parametrize("static", [SMALL, SMALL_ACREPS], ids=["creps", "acreps"])
def test_vmap_equals_loop(static):
    run = runner.make_run(static, ENV)
    keys = jax.random.split(jax.random.key(1), 3)
    eps = jnp.array([0.5, 1.0, 2.0])
    axes = jax.tree.map(lambda _: None, schema.make_hyper())
    axes = axes._replace(creps=axes.creps._replace(epsilon=0))
    _, batched = jax.jit(jax.vmap(run, in_axes=(axes, 0)))(schema.make_hyper(epsilon=eps), keys)
    for i in range(3):
        _, single = jax.jit(run)(schema.make_hyper(epsilon=eps[i]), keys[i])
        flat_b, flat_s = runner.flat_metrics(batched), runner.flat_metrics(single)
        for name in ("test_error", "mean_reward", "eta", "kl", "n_nonfinite"):
            # Batched reductions may sum in another order: agreement to 1e-7.
            np.testing.assert_allclose(
                np.asarray(flat_b[name][i]),
                np.asarray(flat_s[name]),
                rtol=1e-7,
                atol=1e-9,
            )
        # The solver's own residual is at rounding level in both; only its size is checked.
        assert np.asarray(batched.method.dual_residual).max() < 1e-6
        assert np.asarray(single.method.dual_residual).max() < 1e-6


def test_test_errors_belong_to_each_policy():
    """Entry 0 is the initial policy's error, the last the final policy's; the final
    context errors are the last policy's, and there is one entry of every other
    metric per update (the run's last step only evaluates)."""
    state, m = jax.jit(runner.make_run(SMALL, ENV))(
        schema.make_hyper(epsilon=1.0), jax.random.key(4)
    )
    te = np.asarray(m.test_error)
    assert te.shape == (SMALL.n_updates + 1,) and np.asarray(m.method.kl).shape == (
        SMALL.n_updates,
    )
    s = jnp.asarray(ENV.test_contexts)
    mean0 = jnp.broadcast_to(jnp.asarray(ENV.initial_mean), (s.shape[0], ENV.n_action_dims))
    err0 = np.mean(np.asarray(ENV.test_optimum) - np.asarray(jax.vmap(ENV.reward_fn)(s, mean0)))
    np.testing.assert_allclose(te[0], err0, rtol=1e-6)
    np.testing.assert_allclose(te[-1], np.asarray(m.final_context_errors).mean(), rtol=1e-6)
    assert np.isfinite(np.asarray(state.method.policy.W)).all()


def test_compiles_once_for_new_hyperparameters():
    run = jax.jit(runner.make_run(SMALL, ENV))
    for eps in (0.3, 0.7, 1.9):
        run(schema.make_hyper(epsilon=eps, sigma0=eps), jax.random.key(0))
    assert run._cache_size() == 1


def test_learns_on_rastrigin():
    static = schema.make_static(FeatureSpec("quadratic", 1), n_updates=15, update_every=200)
    run = jax.jit(jax.vmap(runner.make_run(static, ENV), in_axes=(None, 0)))
    _, m = run(schema.make_hyper(epsilon=1.0, ridge=1e-10), jax.random.split(jax.random.key(0), 8))
    err = np.asarray(m.test_error)
    # From ~31 at the zero policy to under 1 within 3,000 episodes in every run.
    assert np.all(err[:, 0] > 20)
    assert np.median(err[:, -1]) < 0.1
    assert np.all(err[:, -1] < 1.0)
    assert np.all(np.abs(np.asarray(m.method.kl) - 1.0) < 1e-6)


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_acreps_learns_and_reports_its_models():
    static = schema.make_static(
        FeatureSpec("quadratic", 1),
        n_updates=10,
        update_every=200,
        method="acreps",
        svr_max_samples=500,
        svr_iters=100,
    )
    run = jax.jit(jax.vmap(runner.make_run(static, ENV), in_axes=(None, 0)))
    _, m = run(schema.make_hyper(epsilon=2.0, ridge=1e-10), jax.random.split(jax.random.key(0), 6))
    err = np.asarray(m.test_error)
    assert np.all(err[:, 0] > 20)
    assert np.median(err[:, -1]) < 0.1
    assert np.all(np.asarray(m.upper.pubsve_n_sv) >= 1)
    assert np.all(np.asarray(m.upper.pubsve_overflow) == 0)
    assert not np.any(np.asarray(m.method.update_failed))


def test_common_random_numbers_across_hyperparameters():
    # Same key: the first batch of episodes (before any update) is identical.
    run = jax.jit(runner.make_run(SMALL, ENV))
    a, _ = run(schema.make_hyper(epsilon=0.1), jax.random.key(5))
    b, _ = run(schema.make_hyper(epsilon=2.0), jax.random.key(5))
    np.testing.assert_array_equal(np.asarray(a.history.r[:50]), np.asarray(b.history.r[:50]))


def test_nonfinite_rewards_are_dropped_and_counted():
    nan_env = dataclasses.replace(
        ENV, reward_fn=lambda s, a: jnp.where(a[0] > 0.5, jnp.nan, ENV.reward_fn(s, a))
    )
    state, m = jax.jit(runner.make_run(SMALL, nan_env))(schema.make_hyper(), jax.random.key(0))
    assert int(np.asarray(m.n_nonfinite).sum()) > 0
    assert np.all(np.isfinite(np.asarray(state.method.policy.W)))
    assert np.all(np.isfinite(np.asarray(m.method.eta)))


@pytest.mark.parametrize(
    ("hyper", "match"),
    [
        (schema.make_hyper(epsilon=0.0), "epsilon must be finite and > 0, got 0.0"),
        (schema.make_hyper(epsilon=-1.0), "epsilon"),
        (schema.make_hyper(sigma0=float("nan")), "sigma0"),
        (schema.make_hyper(ridge=-1e-3), "ridge"),
    ],
)
def test_bad_hyperparameters(hyper, match):
    with pytest.raises(ValueError, match=match):
        schema.check_hyper(hyper)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(update_every=0), "update_every must be an integer >= 1, got 0"),
        (dict(n_updates=0), "n_updates"),
        (dict(method="ppo"), "unknown method 'ppo'"),
        (dict(covariance_mean="mid"), "covariance_mean"),
    ],
)
def test_bad_static(kwargs, match):
    base = dict(features=FeatureSpec("quadratic", 1), n_updates=2, update_every=10)
    with pytest.raises(ValueError, match=match):
        schema.make_static(**(base | kwargs))


def test_wrong_context_dimension():
    with pytest.raises(ValueError, match="2-D contexts but rastrigin has 1-D"):
        static = schema.make_static(FeatureSpec("quadratic", 2), n_updates=4, update_every=50)
        runner.make_run(static, ENV)
    with pytest.raises(ValueError, match="must have 1 dimension"):
        ENV.check_contexts(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="outside the box"):
        ENV.check_contexts(np.array([[6.0]]))


def test_float32_run_is_finite():
    with jax.enable_x64(False):
        static = schema.make_static(FeatureSpec("quadratic", 1), n_updates=10, update_every=100)
        _, m = jax.jit(runner.make_run(static, ENV))(
            schema.make_hyper(ridge=1e-10), jax.random.key(0)
        )
        assert m.test_error.dtype == jnp.float32
        assert np.all(np.isfinite(np.asarray(m.test_error)))
        assert float(m.test_error[-1]) < float(m.test_error[0])


@pytest.mark.parametrize(
    ("selection", "intrinsic"),
    [
        pytest.param("round_robin", "monotonic_progress", marks=pytest.mark.slow),
        ("active", "monotonic_progress"),  # the paper's; the others in CI's slow tier
        pytest.param("active", "best_reward", marks=pytest.mark.slow),
    ],
)
def test_context_selection_runs_episode_by_episode(selection, intrinsic):
    env = envs.make("catapult", n_test=11)
    static = schema.make_static(
        FeatureSpec("nystroem", 1, gamma=10.0),
        n_updates=3,
        update_every=34,
        context_selection=selection,
        n_training_contexts=17,
        intrinsic_reward=intrinsic,
    )
    run = runner.make_run(static, env)
    state, m = jax.jit(run)(schema.make_hyper(epsilon=1.0), jax.random.key(0))
    u = np.asarray(state.history.s[:102, 0])
    grid = np.linspace(0, 1, 17)
    # Every episode's context is one of the K training contexts, each played once first.
    np.testing.assert_allclose(u[:17], grid, atol=1e-12)
    assert np.all(np.min(np.abs(u[:, None] - grid[None]), axis=1) < 1e-12)
    if selection == "round_robin":
        np.testing.assert_allclose(u, np.tile(grid, 6), atol=1e-12)
    assert float(np.sum(np.asarray(state.selection.N))) == pytest.approx(
        (1 - 0.99**102) / (1 - 0.99), rel=1e-9
    )
    assert m.final_context_errors.shape == (11,)
    assert np.all(np.isfinite(np.asarray(m.test_error)))
    # The batch of runs equals the loop also with the sequential scan inside.
    keys = jax.random.split(jax.random.key(1), 2)
    _, batched = jax.jit(jax.vmap(run, in_axes=(None, 0)))(schema.make_hyper(epsilon=1.0), keys)
    for i in range(2):
        _, single = jax.jit(run)(schema.make_hyper(epsilon=1.0), keys[i])
        np.testing.assert_allclose(
            np.asarray(batched.test_error[i]), np.asarray(single.test_error), rtol=1e-7, atol=1e-9
        )


def test_numerics_hash_pubsve_where_it_is_fitted(monkeypatch):
    """A configuration's hash carries PUBSVE's version and budget exactly where its
    arrays depend on them: aC-REPS and D-UCB fit V̂, C-REPS with uniform contexts does
    not. Version 1 is recorded by the keys' absence (the stored results' hashes)."""
    from jcps.core import pubsve
    from jcps.core.features import FeatureSpec

    def numerics(method, selection="uniform", **settings):
        static = schema.make_static(
            FeatureSpec("quadratic", 1),
            n_updates=2,
            update_every=10,
            method=method,
            context_selection=selection,
            **settings,
        )
        return runner.numerics(static)

    assert "pubsve" not in numerics("creps")
    for method, selection in (("acreps", "uniform"), ("creps", "active")):
        got = numerics(method, selection)
        assert got["pubsve"] == pubsve.VERSION and got["pubsve_max_sweeps"] == 5
        assert numerics(method, selection, pubsve_active_sweeps=0) != got
    monkeypatch.setattr(pubsve, "VERSION", 1)
    assert "pubsve" not in numerics("acreps")
