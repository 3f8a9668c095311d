"""C-CMA-ES against a loop-by-loop float64 transcription of docs/algorithms.md §9
(tests/oracles.py),
vmap against the loop, and learning on the contextual Rastrigin."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles
import pytest

from jcps import envs
from jcps.core import episodes, features
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema
from jcps.methods import ccmaes

# Both sides are float64 with the same formulas; they differ only in the order of
# sums and in the linear solvers (Cholesky/LU in XLA vs LAPACK via NumPy).
RTOL = 1e-10


# One jitted update for the module: a problem's shapes compile once for every test.
update = jax.jit(ccmaes.update, static_argnums=0)


def _problem(key, n=2, M=1, N=20, p_scale=0.1, g=3):
    """A random state and training set (raw contexts in [2, 10]^M, as the catapult's)."""
    spec = FeatureSpec("quadratic", M)
    F = spec.n_features
    k = jax.random.split(key, 8)
    W = jax.random.normal(k[0], (n, F))
    L = jax.random.normal(k[1], (n, n)) * 0.3 + jnp.eye(n)
    C = L @ L.T + 0.1 * jnp.eye(n)
    var = jnp.asarray(0.3)
    p_sigma = p_scale * jax.random.normal(k[2], (n,))
    p_c = 0.1 * jax.random.normal(k[3], (n,))
    u = jax.random.uniform(k[4], (N, M))
    phi = jax.vmap(lambda x: features.apply(spec, None, x))(u)
    # θ near the policy's mean: the mean moves little (h_σ = 1 unless p_σ is large)
    theta = phi @ W.T + 0.05 * jax.random.normal(k[5], (N, n))
    R = -jnp.sum(theta**2, axis=1) + jnp.sum(u, axis=1) + 0.1 * jax.random.normal(k[6], (N,))
    task = episodes.Task(
        jnp.full(M, 2.0), jnp.full(M, 10.0), jnp.full(n, -50.0), jnp.full(n, 50.0), jnp.zeros(n)
    )
    static = schema.make_static(spec, n_updates=1, update_every=N, method="ccmaes")
    h = episodes.append(episodes.empty_history(N, M, n, jnp.float64), u, theta, R)
    batch = episodes.Batch(h, None, None, None, task)
    pol = jax.tree.map(jnp.asarray, (W, var * C))
    state = ccmaes.State(
        ccmaes.policy.PolicyState(*pol), C, var, p_sigma, p_c, jnp.asarray(g, jnp.int32)
    )
    return static, batch, state


def _reference(static, batch, state, ridge):
    h, task = batch.history, batch.task
    s_raw = np.asarray(episodes.raw(task, h.s))
    phi = np.asarray(jax.vmap(lambda x: features.apply(static.features, None, x))(h.s))
    ref_state = dict(
        W=np.asarray(state.policy.W),
        C=np.asarray(state.C),
        var=float(state.var),
        p_sigma=np.asarray(state.p_sigma),
        p_c=np.asarray(state.p_c),
        g=int(state.g),
    )
    return oracles.ccmaes_update(
        ref_state, s_raw, phi, np.asarray(h.theta), np.asarray(h.r), ridge, s_raw.shape[1]
    )


@pytest.mark.parametrize(
    ("p_scale", "h_sigma", "capped"),
    [(0.1, 1.0, False), (30.0, 0.0, True)],
    ids=["h_sigma=1", "h_sigma=0 and the step-size cap"],
)
def test_update_equals_the_numpy_transcription(p_scale, h_sigma, capped):
    hyper = schema.make_hyper(ridge=1e-4)
    for seed in range(3):
        static, batch, state = _problem(jax.random.key(seed), p_scale=p_scale)
        new, info = update(static, hyper, state, batch, None)
        ref, ref_h = _reference(static, batch, state, 1e-4)
        assert float(info.h_sigma) == ref_h == h_sigma
        k = ccmaes.constants(2, 1, 20)
        log_step = (k.c_sigma / k.d_sigma) * (np.linalg.norm(ref["p_sigma"]) / k.chi_n - 1)
        assert (log_step > ccmaes.STEP_CAP) == capped
        np.testing.assert_allclose(np.asarray(new.policy.W), ref["W"], rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(np.asarray(new.C), ref["C"], rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(float(new.var), ref["var"], rtol=RTOL)
        np.testing.assert_allclose(np.asarray(new.p_sigma), ref["p_sigma"], rtol=RTOL)
        np.testing.assert_allclose(np.asarray(new.p_c), ref["p_c"], rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(
            np.asarray(new.policy.Sigma), ref["var"] * ref["C"], rtol=RTOL, atol=1e-12
        )
        assert int(new.g) == ref["g"] and not bool(info.update_failed)


@pytest.mark.parametrize(("M", "N"), [(2, 21), (3, 9)])
def test_more_context_dims_and_odd_N_equal_the_transcription(M, N):
    """The cross terms of the baseline, log(M + 1) in d_σ and μ = ⌊N/2⌋ for odd N."""
    hyper = schema.make_hyper(ridge=1e-4)
    static, batch, state = _problem(jax.random.key(11), M=M, N=N)
    new, info = update(static, hyper, state, batch, None)
    ref, ref_h = _reference(static, batch, state, 1e-4)
    assert float(info.h_sigma) == ref_h
    for name in ("C", "var", "p_sigma", "p_c"):
        np.testing.assert_allclose(np.asarray(getattr(new, name)), ref[name], rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(np.asarray(new.policy.W), ref["W"], rtol=RTOL, atol=1e-12)


def test_constants_follow_the_spec():
    k = ccmaes.constants(n=3, M=2, N=50)
    w = k.weights
    assert np.isclose(w.sum(), 1.0) and np.all(w[:25] > 0) and np.all(w[25:] == 0)
    assert np.all(np.diff(w[:25]) < 0)
    assert np.isclose(k.mu_eff, 1 / np.sum(w**2))
    assert 0 < k.c_1 + k.c_mu <= 1 and 0 < k.c_sigma < 1 and 0 < k.c_c <= 1
    assert k.d_sigma > 1 + k.c_sigma + np.log(3) - 1e-12


def test_nonfinite_rewards_get_no_weight_and_all_nonfinite_keeps_the_state():
    hyper = schema.make_hyper()
    static, batch, state = _problem(jax.random.key(7))
    h = batch.history
    bad = batch._replace(history=h._replace(r=h.r.at[:3].set(jnp.nan)))
    new, info = update(static, hyper, state, bad, None)
    assert not bool(info.update_failed) and np.all(np.isfinite(np.asarray(new.policy.W)))
    allbad = batch._replace(history=h._replace(r=jnp.full_like(h.r, jnp.nan)))
    kept, info = update(static, hyper, state, allbad, None)
    assert bool(info.update_failed)
    np.testing.assert_array_equal(np.asarray(kept.C), np.asarray(state.C))


@pytest.mark.parametrize("method", ["ccmaes", "accmaes"])
def test_vmap_equals_the_loop(method):
    env = envs.make("rastrigin")
    static = schema.make_static(
        FeatureSpec("quadratic", 1), n_updates=3, update_every=50, method=method, svr_iters=10
    )
    run = runner.make_run(static, env)
    keys = jax.random.split(jax.random.key(2), 3)
    hyper = schema.make_hyper(sigma0=1.0)
    _, batched = jax.jit(jax.vmap(run, in_axes=(None, 0)))(hyper, keys)
    for i in range(3):
        _, single = jax.jit(run)(hyper, keys[i])
        np.testing.assert_allclose(
            np.asarray(batched.test_error[i]), np.asarray(single.test_error), rtol=1e-7
        )
        np.testing.assert_allclose(
            np.asarray(batched.method.sigma[i]), np.asarray(single.method.sigma), rtol=1e-7
        )


def test_learns_on_rastrigin():
    """From ~31 at the zero policy to a median below 0.1 within 3,000 episodes."""
    env = envs.make("rastrigin")
    static = schema.make_static(
        FeatureSpec("quadratic", 1), n_updates=30, update_every=100, method="ccmaes"
    )
    run = jax.jit(jax.vmap(runner.make_run(static, env), in_axes=(None, 0)))
    _, m = run(schema.make_hyper(sigma0=1.0, ridge=1e-10), jax.random.split(jax.random.key(0), 8))
    err = np.asarray(m.test_error)
    assert np.all(err[:, 0] > 20)
    assert np.median(err[:, -1]) < 0.1
    assert not np.any(np.asarray(m.method.update_failed))


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_accmaes_variants_reach_the_rastrigin_optimum_too():
    env = envs.make("rastrigin")
    for method in ("accmaes", "accmaes_draw"):
        static = schema.make_static(
            FeatureSpec("quadratic", 1),
            n_updates=30,
            update_every=100,
            method=method,
            svr_max_samples=500,
            svr_iters=30,
        )
        run = jax.jit(jax.vmap(runner.make_run(static, env), in_axes=(None, 0)))
        _, m = run(
            schema.make_hyper(sigma0=1.0, ridge=1e-10), jax.random.split(jax.random.key(0), 4)
        )
        assert np.median(np.asarray(m.test_error)[:, -1]) < 1.0, method
    assert static.needs_upper and {"pubsve", "svr", "ccmaes"} <= static.uses


def test_one_sample_per_update_is_refused():
    """μ = ⌊N/2⌋ = 0 would weigh nothing: N = update_every ≥ 2."""
    with pytest.raises(ValueError, match="update_every must be >= 2"):
        schema.make_static(
            FeatureSpec("quadratic", 1), n_updates=2, update_every=1, method="ccmaes"
        )
