"""The ask/tell learner against the batched runner, save/load, and bad input."""

import jax
import numpy as np
import pytest

from jcps import Learner, envs
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema

ENV = envs.make("catapult")
UE, U = 50, 3
ALGO = dict(svr_max_samples=200, svr_iters=30, n_samples_per_update=100)
HYPER = dict(epsilon=1.0, ridge=1e-4, H=100.0)
REWARDS = jax.jit(jax.vmap(ENV.reward_fn))


def make_learner(method="acreps", selection="uniform", seed=3, episodes=UE * U):
    return Learner(
        ENV.context_low,
        ENV.context_high,
        ENV.action_low,
        ENV.action_high,
        ENV.initial_mean,
        method=method,
        context_selection=selection,
        features="nystroem",
        feature_options=dict(n_components=10, gamma=10.0),
        update_every=UE,
        max_episodes=episodes,
        seed=seed,
        hyper=HYPER,
        algorithm=ALGO,
    )


def drive(learner, n_updates):
    """The user's loop: ask a batch, run it, tell the rewards (or one by one)."""
    metrics = []
    for _ in range(n_updates):
        if learner.static.context_selection == "uniform":
            asked = [learner.ask() for _ in range(UE)]
            s = np.array([a[0] for a in asked])
            theta = np.array([a[1] for a in asked])
            r = np.asarray(REWARDS(s, theta))
            out = [learner.tell(ri) for ri in r]
        else:
            out = []
            for _ in range(UE):
                s, theta = learner.ask()
                out.append(learner.tell(REWARDS(s[None], theta[None])[0]))
        assert all(o is None for o in out[:-1]) and out[-1] is not None
        metrics.append(out[-1])
    return metrics


@pytest.mark.parametrize(
    "method,selection",
    [
        ("creps", "uniform"),
        ("acreps", "uniform"),
        pytest.param("creps", "active", marks=pytest.mark.slow),  # compile-heavy: CI's slow tier
        ("ccmaes", "uniform"),
        pytest.param("accmaes", "uniform", marks=pytest.mark.slow),
        pytest.param("creps", "continuous", marks=pytest.mark.slow),
    ],
)
def test_ask_tell_equals_the_batched_runner(method, selection):
    static = schema.make_static(
        FeatureSpec("nystroem", 1, n_components=10, gamma=10.0),
        n_updates=U,
        update_every=UE,
        method=method,
        context_selection=selection,
        **ALGO,
    )
    state, m = jax.jit(runner.make_run(static, ENV))(schema.make_hyper(**HYPER), jax.random.key(3))
    learner = make_learner(method, selection)
    metrics = drive(learner, U)
    # The update's records, whichever the method (η and KL for REPS, σ for CMA-ES);
    # the solver's step counts and residuals are rounding-level and not compared.
    compared = [k for k in ("eta", "kl", "sigma", "p_sigma_norm") if k in m.method._fields]
    assert compared
    for name in compared:
        np.testing.assert_allclose(
            [x[name] for x in metrics], np.asarray(getattr(m.method, name)), rtol=1e-7, atol=1e-9
        )
    # Two compilations of the same float64 maths: rounding-level differences only
    # (PUBSVE's active sweeps left 6e-13 on one entry of W, relative 1.3e-9).
    np.testing.assert_allclose(
        learner.policy.W, np.asarray(state.method.policy.W), rtol=1e-9, atol=1e-11
    )
    np.testing.assert_allclose(
        learner.policy.Sigma, np.asarray(state.method.policy.Sigma), rtol=1e-9, atol=1e-11
    )
    assert learner.n_updates_done == U and learner.episodes_done == U * UE


@pytest.mark.parametrize("selection", ["uniform", "active"])
def test_save_load_continue_equals_an_uninterrupted_run(tmp_path, selection):
    a = make_learner("acreps", selection)
    drive(a, 1)
    for _ in range(7):  # mid-batch
        s, theta = a.ask()
        a.tell(REWARDS(s[None], theta[None])[0])
    a.save(tmp_path / "learner.npz")
    b = Learner.load(tmp_path / "learner.npz")
    assert b.episodes_done == a.episodes_done == UE + 7
    for learner in (a, b):
        for _ in range(UE - 7 + UE):
            s, theta = learner.ask()
            learner.tell(REWARDS(s[None], theta[None])[0])
    np.testing.assert_array_equal(a.policy.W, b.policy.W)
    np.testing.assert_array_equal(a.policy.Sigma, b.policy.Sigma)
    # mean() (jitted) reads the current state: W φ(s) computed op by op, after updates
    # and after a load
    for learner in (a, b):
        for s in (ENV.context_low, 0.5 * (ENV.context_low + ENV.context_high)):
            np.testing.assert_allclose(learner.mean(s), _eager_mean(learner, s), rtol=1e-5)
    assert not np.allclose(a.mean(ENV.context_low), ENV.initial_mean)  # it has learned


def _eager_mean(learner, s):
    from jcps.core import features, policy

    lo, hi = (np.asarray(x, float) for x in (ENV.context_low, ENV.context_high))
    u = jax.numpy.asarray((np.asarray(s, float) - lo) / (hi - lo), jax.numpy.result_type(float))
    state = learner._state
    phi = features.apply(learner.static.features, state.feature_params, u)
    return np.asarray(
        policy.mean(state.method.policy, phi, learner._task.action_low, learner._task.action_high)
    )


def test_bad_input_is_refused_and_the_state_is_unchanged(tmp_path):
    learner = make_learner("acreps")
    drive(learner, 1)
    s, _ = learner.ask()
    before = learner._arrays()
    for bad, match in [
        (np.nan, "not finite"),
        (np.inf, "not finite"),
        ([1.0, 2.0], "one number"),
    ]:
        with pytest.raises(ValueError, match=match):
            learner.tell(bad)
    with pytest.raises(ValueError, match="was asked for"):
        learner.tell(-1.0, context=[9.5] if s[0] < 9 else [2.5])
    with pytest.raises(ValueError, match="outside the box"):
        learner.ask(context=[11.0])
    with pytest.raises(ValueError, match="dimension"):
        learner.ask(context=[[3.0, 4.0]])
    after = learner._arrays()
    assert before.keys() == after.keys()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])
    learner.tell(-1.0, context=s)  # the right answer still goes through
    with pytest.raises(ValueError, match="without a matching ask"):
        learner.tell(-1.0)
    bandit = make_learner("creps", "active")
    bandit.ask()
    with pytest.raises(ValueError, match="tell\\(\\) first"):
        bandit.ask()
    with pytest.raises(ValueError, match="chooses the contexts"):
        make_learner("creps", "round_robin").ask(context=[3.0])


def test_user_given_contexts_and_configuration_errors():
    learner = make_learner("creps", episodes=UE)
    for i in range(UE):
        s = 2.0 + 8.0 * i / (UE - 1)
        s_out, theta = learner.ask(context=[s])
        assert s_out[0] == pytest.approx(s)
        learner.tell(REWARDS(s_out[None], theta[None])[0])
    assert learner.n_updates_done == 1
    with pytest.raises(ValueError, match="max_episodes"):
        learner.ask()
    with pytest.raises(ValueError, match="initial_mean"):
        Learner([0.0], [1.0], [0.0], [1.0], [2.0])
    with pytest.raises(ValueError, match="context_high must exceed"):
        Learner([1.0], [1.0], [0.0], [1.0], [0.5])
    with pytest.raises(ValueError, match="epsilon"):
        Learner([0.0], [1.0], [0.0], [1.0], [0.5], hyper=dict(epsilon=-1.0))
    with pytest.raises(ValueError, match="unknown hyperparameter"):
        Learner([0.0], [1.0], [0.0], [1.0], [0.5], hyper=dict(eps=1.0))
    with pytest.raises(ValueError, match="method"):
        Learner([0.0], [1.0], [0.0], [1.0], [0.5], method="reps")


@pytest.mark.parametrize("backend, impl", [("gpu", "pallas"), ("cpu", "xla")])
def test_learner_and_benchmarks_run_pubsve_as_the_sweeps_do(monkeypatch, tmp_path, backend, impl):
    """PUBSVE's implementation follows the backend (the Pallas kernel on GPUs) unless
    named, in the benchmarks and the Learner; the Learner does not save the default, so a
    learner saved on one backend loads with the other's."""
    import argparse

    from benchmarks import run, scaling

    monkeypatch.setattr(jax, "default_backend", lambda: backend)
    monkeypatch.setattr(run, "PUBSVE_IMPL", None)
    spec = FeatureSpec("quadratic", 1)
    assert run.bench_static(spec, n_updates=2, update_every=10, method="acreps").pubsve.impl == impl
    assert scaling._static(2000).pubsve.impl == impl
    run.set_pubsve_impl(argparse.Namespace(pubsve_impl="pallas"))  # the flag wins
    assert run.bench_static(spec, n_updates=2, update_every=10).pubsve.impl == "pallas"
    run.set_pubsve_impl(argparse.Namespace(pubsve_impl=None))

    learner = Learner([0.0], [1.0], [0.0], [1.0], [0.5], method="acreps", update_every=10)
    assert learner.static.pubsve.impl == impl
    assert "pubsve_impl" not in learner.config["algorithm"]
    learner.save(tmp_path / "learner.npz")
    other = "cpu" if backend == "gpu" else "gpu"
    monkeypatch.setattr(jax, "default_backend", lambda: other)
    loaded = Learner.load(tmp_path / "learner.npz")
    assert loaded.static.pubsve.impl == {"gpu": "pallas", "cpu": "xla"}[other]
    named = Learner(
        [0.0], [1.0], [0.0], [1.0], [0.5], update_every=10, algorithm=dict(pubsve_impl="pallas")
    )
    assert named.static.pubsve.impl == "pallas"


def test_the_callback_sees_every_update_after_it_is_done(tmp_path):
    """``callback(update, metrics)`` runs once per update, with tell's metrics, after
    the learner has moved on; ``load`` takes a callback again."""
    from jcps import Learner

    seen = []

    def record(update, metrics):
        seen.append((update, metrics["kl"], learner.n_updates_done))

    learner = Learner([0.0], [1.0], [-1.0], [1.0], [0.0], method="creps", update_every=10,
                      max_episodes=40, callback=record)  # fmt: skip
    returned = []
    for _ in range(30):
        s, theta = learner.ask()
        out = learner.tell(-float((theta[0] - s[0]) ** 2))
        if out is not None:
            returned.append(out["kl"])
    assert [u for u, _, _ in seen] == [1, 2, 3] and [k for _, k, _ in seen] == returned
    assert [n for _, _, n in seen] == [1, 2, 3]  # called once the update is in
    path = tmp_path / "l.npz"
    learner.save(path)
    again = Learner.load(path, callback=record)
    for _ in range(10):
        s, theta = again.ask()
        again.tell(-float((theta[0] - s[0]) ** 2))
    assert seen[-1][0] == 4
    with pytest.raises(ValueError, match="callback must be callable"):
        Learner([0.0], [1.0], [-1.0], [1.0], [0.0], callback=3)
