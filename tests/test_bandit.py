"""Discounted UCB against a NumPy reference that sums the whole history (docs/algorithms.md §6)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcps.core import bandit


def reference_choices(rewards_of, n_arms, n_rounds, gamma, B, xi):
    """D-UCB from the definition: sums over all past rounds, recomputed every round."""
    arms, rhos = [], []
    for t in range(n_rounds):
        if t < n_arms:
            arm = t
        else:
            w = gamma ** (t - 1 - np.arange(t))
            I, rho = np.array(arms), np.array(rhos)
            N = np.array([w[I == i].sum() for i in range(n_arms)])
            X = np.array([(w * rho)[I == i].sum() for i in range(n_arms)]) / N
            arm = int(np.argmax(X + 2 * B * np.sqrt(xi * np.log(N.sum()) / N)))
        arms.append(arm)
        rhos.append(rewards_of(t, arm))
    return arms


@pytest.mark.parametrize(
    ("gamma", "B", "xi"), [(0.99, 10.0, 1e-4), (0.9, 1.0, 0.5), (1.0, 0.5, 1e-2)]
)
def test_choices_match_reference(gamma, B, xi):
    rng = np.random.default_rng(0)
    K, T = 6, 300
    table = rng.exponential(size=(T, K)) * np.linspace(0.2, 1.0, K)
    rewards_of = lambda t, arm: float(table[t, arm])  # noqa: E731
    expected = reference_choices(rewards_of, K, T, gamma, B, xi)
    hyper = bandit.DUCB(gamma, B, xi)
    state, got = bandit.init(K), []
    for t in range(T):
        arm = int(bandit.select(state, hyper))
        got.append(arm)
        state = bandit.update(state, arm, table[t, arm], hyper)
    assert got == expected


def test_discounted_counts_sum_to_the_geometric_series():
    hyper = bandit.DUCB(gamma=0.95)
    state = bandit.init(4)
    step = jax.jit(lambda s, a: bandit.update(s, a, 1.0, hyper))
    for t in range(50):
        state = step(state, t % 3)
    assert float(jnp.sum(state.N)) == pytest.approx((1 - 0.95**50) / (1 - 0.95), rel=1e-12)


def test_exploration_extremes():
    K = 5
    rewards = np.array([1.0, 0.0, 0.0, 0.0, 0.0])

    def play(xi, n=200):
        hyper = bandit.DUCB(gamma=0.99, B=10.0, xi=xi)
        state, arms = bandit.init(K), []
        for _ in range(n):
            arm = int(bandit.select(state, hyper))
            arms.append(arm)
            state = bandit.update(state, arm, rewards[arm], hyper)
        return np.array(arms)

    greedy = play(0.0)
    assert np.all(greedy[K:] == 0)  # ξ = 0: always the best empirical mean
    curious = play(10.0)
    assert set(curious[K:].tolist()) == set(range(K))  # ξ large: every arm again


def test_round_robin_and_bad_strategy():
    state, hyper = bandit.init(4), bandit.DUCB()
    arms = []
    for _ in range(10):
        arm = int(bandit.select(state, hyper, "round_robin"))
        arms.append(arm)
        state = bandit.update(state, arm, 5.0 * arm, hyper)
    assert arms == [0, 1, 2, 3, 0, 1, 2, 3, 0, 1]
    with pytest.raises(ValueError, match="unknown context selection 'random'"):
        bandit.select(state, hyper, "random")


def test_intrinsic_rewards():
    assert float(bandit.monotonic_progress(jnp.array(2.0), jnp.array(3.0))) == 0.0
    assert float(bandit.monotonic_progress(jnp.array(4.0), jnp.array(3.0))) == 1.0
    assert float(bandit.one_step_progress(jnp.array(1.0), jnp.array(3.0))) == -2.0
    assert float(bandit.best_reward(jnp.array(3.5), jnp.array(3.0))) == 0.5


def test_progress_heuristics_use_per_arm_memory():
    hyper = bandit.DUCB()
    state = bandit.init(2)
    # No memory yet: ρ = 0 for the memory-based heuristics.
    assert float(bandit.intrinsic_reward("best_reward", jnp.array(1.0), 0, state, None)) == 0.0
    state = bandit.update(state, 0, 0.0, hyper, extrinsic=jnp.array(1.0))
    state = bandit.update(state, 0, 0.0, hyper, extrinsic=jnp.array(0.5))
    assert float(state.best[0]) == 1.0 and float(state.last[0]) == 0.5
    assert np.isnan(float(state.best[1]))
    r = jnp.array(1.5)
    assert float(bandit.intrinsic_reward("best_reward", r, 0, state, None)) == 0.5
    assert float(bandit.intrinsic_reward("one_step_progress", r, 0, state, None)) == 1.0
    assert float(bandit.intrinsic_reward("monotonic_progress", r, 0, state, 1.2)) == pytest.approx(
        0.3
    )
    with pytest.raises(ValueError, match="unknown intrinsic reward"):
        bandit.intrinsic_reward("surprise", r, 0, state, None)
