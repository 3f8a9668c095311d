"""Continuous active context selection (issue 20) against a NumPy transcription, its
box, vmap against the loop, and coverage of the box when there is no progress."""

import jax
import jax.numpy as jnp
import numpy as np
import oracles
import pytest

from jcps import envs
from jcps.core import pubsve
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema
from jcps.selection import continuous


def _static(M=1, **kw):
    return schema.make_static(
        FeatureSpec("quadratic", M), n_updates=2, update_every=50,
        context_selection="continuous", **kw
    )  # fmt: skip


def _memory(key, L=40, M=1, filled=30):
    k = jax.random.split(key, 3)
    s = jax.random.uniform(k[0], (L, M))
    rho = jnp.maximum(jax.random.normal(k[1], (L,)), 0.0)
    w = jnp.where(jnp.arange(L) < filled, 0.99 ** jnp.arange(L, dtype=float), 0.0)
    return continuous.State(s, rho, w, jnp.asarray(filled, jnp.int32))


@pytest.mark.parametrize("M", [1, 2])
def test_the_bound_equals_the_numpy_transcription(M):
    hyper = schema.make_hyper(continuous_width=30.0, ducb_B=10.0, ducb_xi=1e-4)
    state = _memory(jax.random.key(M), M=M)
    cand = jax.random.uniform(jax.random.key(9), (64, M))
    got = np.asarray(continuous.ucb(hyper, state, cand))
    ref = oracles.continuous_ucb(
        np.asarray(cand), *(np.asarray(x) for x in state[:3]), 30.0, 10.0, 1e-4
    )
    np.testing.assert_allclose(got, ref, rtol=1e-10)


def test_the_choice_is_the_best_candidate_of_its_key():
    static, hyper = _static(continuous_candidates=128), schema.make_hyper()
    state = _memory(jax.random.key(3))
    for seed in range(5):
        key = jax.random.key(seed)
        arm, u = continuous.choose(static, hyper, state, key)
        cand = np.asarray(jax.random.uniform(key, (128, 1)))
        b = hyper.bandit
        ref = oracles.continuous_ucb(
            cand, *(np.asarray(x) for x in state[:3]), hyper.continuous.width, b.B, b.xi
        )
        np.testing.assert_array_equal(np.asarray(u), cand[np.argmax(ref)])
        assert int(arm) == -1 and np.all((np.asarray(u) >= 0) & (np.asarray(u) <= 1))


def test_observe_discounts_and_stores_the_progress_beyond_the_upper_boundary():
    static, hyper = _static(continuous_memory=8), schema.make_hyper(ducb_gamma=0.9)
    s = jnp.linspace(0, 1, 20)[:, None]
    upper, _ = pubsve.fit(s, jnp.sin(3 * s[:, 0]), jnp.ones(20, bool), 100.0, 10.0)
    state = continuous.init(static, jnp.float64)
    rhos = []
    for t in range(11):  # the ring wraps after 8
        u, r = jnp.array([t / 10]), jnp.asarray(1.5 - 0.1 * t)
        state, rho = continuous.observe(static, hyper, state, -1, u, r, upper)
        ref = max(0.0, float(r) - float(pubsve.predict(upper, u[None])[0]))
        np.testing.assert_allclose(float(rho), ref, rtol=1e-12, atol=1e-15)
        rhos.append(ref)
    w = np.zeros(8)
    for j in range(3, 11):
        w[j % 8] = 0.9 ** (10 - j)
    np.testing.assert_allclose(np.asarray(state.weight), w, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(state.rho)[[j % 8 for j in range(3, 11)]], rhos[3:])
    assert int(state.t) == 11
    # A non-finite reward stores ρ = 0 and still counts as an episode.
    state, rho = continuous.observe(static, hyper, state, -1, jnp.array([0.5]), jnp.nan, upper)
    assert float(rho) == 0.0 and int(state.t) == 12


@pytest.mark.parametrize("M", [1, 2])
def test_without_progress_the_choices_cover_the_box(M):
    """ρ ≡ 0 (no fitted V̂): the bound is the exploration bonus alone, which sends the
    contexts to where the soft counts are lowest: every cell of a grid gets its share,
    more evenly than independent uniform draws would (χ² over the cells: uniform draws
    stay below 4 on 10 cells in 9 % of cases and below 8 on 25 cells in under 0.1 %)."""
    static = _static(M=M, continuous_candidates=256)
    hyper = schema.make_hyper(continuous_width=50.0)
    empty = pubsve.empty(4, M)

    def step(state, key):
        _, u = continuous.choose(static, hyper, state, key)
        state, _ = continuous.observe(static, hyper, state, -1, u, jnp.asarray(1.0), empty)
        return state, u

    n = 500
    _, u = jax.lax.scan(
        step, continuous.init(static, jnp.float64), jax.random.split(jax.random.key(0), n)
    )
    u = np.asarray(u)
    bins = 10 if M == 1 else 5
    cells = np.floor(np.minimum(u, 1 - 1e-9) * bins).astype(int)
    counts = np.bincount(np.ravel_multi_index(cells.T, (bins,) * M), minlength=bins**M)
    expected = n / bins**M
    assert counts.min() >= 0.5 * expected, counts
    assert counts.max() <= 2.0 * expected, counts
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    assert chi2 < (4.0 if M == 1 else 8.0), (chi2, counts)


@pytest.mark.parametrize("s", [0.0, 0.03, 0.5, 0.97, 1.0])
def test_box_mass_is_the_kernels_integral_over_the_box(s):
    """m(s) = ∫_[0,1] k(s, x) dx / ∫_[0,1] k(½, x) dx, by quadrature (independent of the
    erf form the module and the oracle share)."""
    from scipy.integrate import quad

    w = 50.0

    def mass(c):
        return quad(lambda x: np.exp(-w * (c - x) ** 2), 0.0, 1.0, epsabs=1e-13)[0]

    got = float(continuous.box_mass(w, jnp.array([[s]]))[0])
    np.testing.assert_allclose(got, mass(s) / mass(0.5), rtol=1e-9)


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_a_run_stays_in_the_box_and_vmap_equals_the_loop():
    env = envs.make("catapult", n_test=11)
    static = schema.make_static(
        FeatureSpec("nystroem", 1, gamma=10.0),
        n_updates=3,
        update_every=40,
        context_selection="continuous",
        continuous_candidates=64,
    )
    run = runner.make_run(static, env)
    hyper = schema.make_hyper(epsilon=1.0)
    keys = jax.random.split(jax.random.key(1), 3)
    states, batched = jax.jit(jax.vmap(run, in_axes=(None, 0)))(hyper, keys)
    u = np.asarray(states.history.s[:, : static.n_episodes])
    assert np.all((u >= 0) & (u <= 1))
    for i in range(3):
        _, single = jax.jit(run)(hyper, keys[i])
        np.testing.assert_allclose(
            np.asarray(batched.test_error[i]), np.asarray(single.test_error), rtol=1e-7
        )
        np.testing.assert_allclose(
            np.asarray(batched.selection.rho_mean[i]), np.asarray(single.selection.rho_mean),
            rtol=1e-6, atol=1e-12,  # float32: the two programs fuse differently (~1 ulp)
        )  # fmt: skip


def test_other_intrinsic_rewards_are_refused():
    with pytest.raises(ValueError, match="monotonic_progress"):
        _static(intrinsic_reward="best_reward")
