"""The ask/tell Learner refuses misuse with a ValueError naming it (issue 38): every
constructor misuse before anything is compiled, sizes that cannot fit before anything
is allocated, and a saved file that is not exactly what ``save`` writes for its own
configuration."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcps import Learner, envs
from jcps.core.features import FeatureSpec
from jcps.engine import learner as learner_module
from jcps.engine import schema

CATAPULT = envs.make("catapult")
REWARDS = jax.jit(jax.vmap(CATAPULT.reward_fn))
BOX = dict(
    context_low=CATAPULT.context_low,
    context_high=CATAPULT.context_high,
    param_low=CATAPULT.action_low,
    param_high=CATAPULT.action_high,
    initial_mean=CATAPULT.initial_mean,
)
TINY = dict(
    method="creps",
    features="nystroem",
    feature_options=dict(n_components=5, gamma=10.0),
    update_every=20,
    max_episodes=60,
    seed=0,
    hyper=dict(sigma0=2.0),
    algorithm=dict(n_samples_per_update=40),
)
GIB = 2**30


def make(**kwargs):
    return Learner(**(BOX | TINY | kwargs))


@pytest.fixture
def nothing_compiles(monkeypatch):
    """A misuse must be refused before the learner compiles anything (the components'
    modules imported first: their kernels are ``jax.jit`` at import)."""
    schema.components()

    def refuse(*args, **kwargs):
        raise AssertionError("jax.jit called before the arguments were checked")

    monkeypatch.setattr(jax, "jit", refuse)


@pytest.fixture
def one_gib(monkeypatch):
    """A fixed memory budget, so that the size checks do not depend on the machine."""
    monkeypatch.setattr(learner_module, "available_memory", lambda: (GIB, "a test's 1 GiB"))


def tell_some(L, n_asked, n_told):
    asked = [L.ask() for _ in range(n_asked)]
    r = REWARDS(np.array([a[0] for a in asked]), np.array([a[1] for a in asked]))
    for x in np.asarray(r)[:n_told]:
        L.tell(float(x))


# --- the constructor: every misuse a ValueError naming the argument and the value -----


NAN, INF = math.nan, math.inf
MISUSES = [
    # the boxes
    (dict(context_low="a"), "context_low.*'a'"),
    (dict(context_low=None), "context_low.*None"),
    (dict(context_low=[NAN]), "context_low.*nan"),
    (dict(context_low=[-INF]), "context_low.*inf"),
    (dict(context_low=[[2.0]]), "context_low.*shape"),
    (dict(context_low=[True]), "context_low.*True"),
    (dict(context_low=[[2.0], [3.0, 4.0]]), "context_low"),  # ragged
    (dict(context_high=[1.0]), "context_high must exceed context_low"),
    (dict(context_high=[10.0, 11.0]), r"context_high must have shape \[1\]"),
    (dict(param_low="x"), "param_low.*'x'"),
    (dict(param_low=None), "param_low.*None"),
    (dict(param_high=[2.0]), r"param_high must have shape \[2\]"),
    (dict(param_high=[-1.0, 10.0]), "param_high must not be below param_low"),
    (dict(context_low=[], context_high=[]), "context_low is empty"),
    (dict(initial_mean=[0.7]), r"initial_mean must have shape \[2\]"),
    (dict(initial_mean=[5.0, 7.5]), r"initial_mean \[5.0, 7.5\] lies outside"),
    (dict(initial_mean=None), "initial_mean.*None"),
    (dict(initial_mean=["a", "b"]), "initial_mean.*'a'"),
    # the names
    (dict(method="reps"), "method.*'reps'"),
    (dict(method=None), "method.*None"),
    (dict(method=3), "method.*3"),
    (dict(context_selection="bogus"), "context_selection.*'bogus'"),
    (dict(context_selection=None), "context_selection.*None"),
    (dict(features="poly"), "features.*'poly'"),
    (dict(features=2), "features.*2"),
    # the lengths and the seed
    (dict(update_every=0), "update_every.*0"),
    (dict(update_every=-20), "update_every.*-20"),
    (dict(update_every=20.0), "update_every.*20.0"),
    (dict(update_every=True), "update_every.*True"),
    (dict(update_every="20"), "update_every.*'20'"),
    (dict(update_every=None), "update_every.*None"),
    (dict(update_every=NAN), "update_every.*nan"),
    (dict(update_every=2**40, max_episodes=2**40), "update_every.*1099511627776"),
    (dict(max_episodes=0), "max_episodes.*0"),
    (dict(max_episodes=60.0), "max_episodes.*60.0"),
    (dict(max_episodes=INF), "max_episodes.*inf"),
    (dict(max_episodes=50), "max_episodes = 50 is not a multiple of update_every = 20"),
    (dict(seed=1.5), "seed.*1.5"),
    (dict(seed="a"), "seed.*'a'"),
    (dict(seed=None), "seed.*None"),
    (dict(seed=-1), "seed.*-1"),
    (dict(seed=True), "seed.*True"),
    (dict(seed=2**32), "seed.*4294967296"),
    # hyper
    (dict(hyper="eps"), "hyper.*'eps'"),
    (dict(hyper=[1]), r"hyper.*\[1\]"),
    (dict(hyper=dict(epsilon="a")), "hyper epsilon.*'a'"),
    (dict(hyper=dict(epsilon="1.5")), "hyper epsilon.*'1.5'"),
    (dict(hyper=dict(epsilon=None)), "hyper epsilon.*None"),
    (dict(hyper=dict(epsilon=True)), "hyper epsilon.*True"),
    (dict(hyper=dict(epsilon=NAN)), "epsilon.*nan"),
    (dict(hyper=dict(epsilon=-1)), "epsilon.*-1"),
    (dict(hyper=dict(sigma0=INF)), "sigma0.*inf"),
    (dict(hyper=dict(foo=1)), r"hyper: unknown hyperparameter\(s\) \['foo'\]"),
    (dict(hyper={1: 2.0}), r"hyper: unknown hyperparameter\(s\) \[1\]"),
    # algorithm
    (dict(algorithm="x"), "algorithm.*'x'"),
    (dict(algorithm=dict(foo=1)), r"algorithm: unknown setting\(s\) \['foo'\]"),
    (dict(algorithm=dict(n_samples_per_update=0)), "n_samples_per_update.*0"),
    (dict(algorithm=dict(n_samples_per_update=40.5)), "algorithm n_samples_per_update.*40.5"),
    (dict(algorithm=dict(n_samples_per_update=True)), "algorithm n_samples_per_update.*True"),
    (dict(algorithm=dict(dual_iters="a")), "algorithm dual_iters.*'a'"),
    (dict(algorithm=dict(pubsve_capacity=None)), "algorithm pubsve_capacity.*None"),
    (dict(algorithm=dict(pubsve_capacity=2**40)), "algorithm pubsve_capacity.*1099511627776"),
    (dict(algorithm=dict(pubsve_impl="cuda")), "pubsve_impl.*'cuda'"),
    (dict(algorithm=dict(pubsve_impl=1)), "algorithm pubsve_impl.*1"),
    (dict(algorithm=dict(pubsve_tol="1e-4")), "algorithm pubsve_tol.*'1e-4'"),
    (dict(algorithm=dict(pubsve_tol=NAN)), "pubsve_tol.*nan"),
    (dict(algorithm=dict(svr_landmarks=-2)), "svr_landmarks.*-2"),
    (dict(algorithm=dict(continuous_candidates=0)), "continuous_candidates.*0"),
    # feature_options
    (dict(feature_options=dict(n_components=0)), "feature_options n_components.*0"),
    (dict(feature_options=dict(n_components=2.5)), "feature_options n_components.*2.5"),
    (dict(feature_options=dict(n_components="5")), "feature_options n_components.*'5'"),
    (dict(feature_options=dict(gamma=-1)), "feature_options gamma.*-1"),
    (dict(feature_options=dict(gamma=NAN)), "feature_options gamma.*nan"),
    (dict(feature_options=dict(gamma=INF)), "feature_options gamma.*inf"),
    (dict(feature_options=dict(gamma="a")), "feature_options gamma.*'a'"),
    (dict(feature_options=dict(foo=1)), r"feature_options: unknown option\(s\) \['foo'\]"),
    (dict(feature_options=dict(n_context_dims=3)), r"feature_options: unknown.*n_context_dims"),
    (dict(feature_options="x"), "feature_options.*'x'"),
    (dict(features="quadratic", feature_options=dict(n_components=5)), "features='quadratic'"),
]


@pytest.mark.parametrize(
    "kwargs, words", MISUSES, ids=[f"{i}-{next(iter(k))}" for i, (k, _) in enumerate(MISUSES)]
)
def test_a_constructor_misuse_is_a_value_error_naming_it(nothing_compiles, kwargs, words):
    with pytest.raises(ValueError, match=words):
        make(**kwargs)


def test_numpy_numbers_are_numbers(tmp_path):
    """NumPy integers and floats are accepted where ints and floats are, and stored as
    Python numbers (the configuration is JSON: the learner saves and loads)."""
    L = make(
        update_every=np.int64(20),
        max_episodes=np.int32(60),
        seed=np.uint8(3),
        hyper=dict(sigma0=np.float32(2.0), epsilon=np.array(0.5)),
        feature_options=dict(n_components=np.int64(5), gamma=np.float64(10.0)),
        algorithm=dict(n_samples_per_update=np.int16(40), pubsve_tol=np.float32(1e-3)),
    )
    assert L.static.update_every == 20 and L.static.n_updates == 3
    assert type(L.config["update_every"]) is int and type(L.config["seed"]) is int
    assert L.config["algorithm"] == dict(
        n_samples_per_update=40, pubsve_tol=float(np.float32(1e-3))
    )
    same = make(seed=3, hyper=dict(sigma0=2.0, epsilon=0.5))  # the same run
    for a, b in zip(L.ask(), same.ask(), strict=True):
        np.testing.assert_array_equal(a, b)
    L.tell(-1.0)
    tell_some(L, 2, 2)
    loaded = Learner.load(L.save(tmp_path / "l.npz"))
    assert loaded.config == L.config and loaded.episodes_done == 3
    hyper = schema.make_hyper(sigma0=2.0)  # a Hyper is accepted as it is
    assert make(hyper=hyper).hyper.policy.sigma0 == 2.0


# --- sizes: bounded or estimated before anything is allocated or compiled -------------


SIZES = [
    (dict(max_episodes=2_000_000_000), "history: 2000000000 episodes"),
    (dict(algorithm=dict(n_samples_per_update=500_000_000)), "n_samples_per_update"),
    (dict(update_every=50_000_000, max_episodes=50_000_000), "batch: update_every = 50000000"),
    (dict(feature_options=dict(n_components=100_000)), "n_components = 100000"),
    (dict(method="acreps", algorithm=dict(pubsve_capacity=100_000)), "pubsve_capacity"),
    (
        dict(
            method="acreps",
            max_episodes=200_000,
            algorithm=dict(svr_max_samples=200_000, svr_landmarks=0),
        ),
        "svr_max_samples² = 200000²",
    ),
    (
        dict(
            context_selection="continuous",
            algorithm=dict(continuous_candidates=10**5, continuous_memory=10**5),
        ),
        "candidates × memory = 100000 × 100000",
    ),
    (
        dict(
            param_low=np.zeros(20_000),
            param_high=np.ones(20_000),
            initial_mean=np.full(20_000, 0.5),
        ),
        "policy: W and Σ, N = 20000",
    ),
    (
        dict(context_low=np.zeros(40), context_high=np.ones(40), context_selection="active"),
        "bandit: 1099511627776 training contexts",  # the grid's 2 points per axis: 2^40
    ),
]


@pytest.mark.parametrize("kwargs, words", SIZES, ids=[w.split(":")[0] for _, w in SIZES])
def test_sizes_that_cannot_fit_are_refused_with_the_estimate(
    nothing_compiles, one_gib, kwargs, words
):
    with pytest.raises(ValueError, match=r"would need about [\d,]+ bytes") as err:
        make(**kwargs)
    assert "1,073,741,824 bytes available (a test's 1 GiB)" in str(err.value)
    assert words in str(err.value)


def test_polynomial_features_on_many_context_dims_are_bounded(nothing_compiles):
    """Quadratic features on 100-D contexts: 5151 monomials of 100 factors to trace."""
    with pytest.raises(ValueError, match=r"F = 5151 monomials: F × M = 515100 terms"):
        make(context_low=np.zeros(100), context_high=np.ones(100), features="quadratic",
             feature_options=None)  # fmt: skip


def test_planned_memory_counts_the_largest_arrays():
    spec = FeatureSpec("nystroem", 1, n_components=5)
    static = schema.make_static(spec, 3, 20, "creps", n_samples_per_update=40)
    plan = learner_module.planned_memory(static, 1, 2, 8)
    F = spec.n_features
    assert F == learner_module.n_features(spec) == 6
    history = next(v for k, v in plan.items() if k.startswith("history"))
    assert history == 60 * (1 + 2 + 1) * 8
    policy = next(v for k, v in plan.items() if k.startswith("policy"))
    assert policy == 2 * (F + 2) * 8
    assert sum(plan.values()) < 20_000  # the tiny learner: a few kB
    acreps = schema.make_static(
        spec, 3, 20, "acreps", n_samples_per_update=40, svr_max_samples=50, pubsve_capacity=8
    )
    plan = learner_module.planned_memory(acreps, 1, 2, 4)
    assert plan["PUBSVE: (pubsve_capacity + update_every)² = 28²"] == (28 * 28 + 28) * 4
    assert plan["SVR: 50 samples × 16 landmarks, and L²"] == (50 * 16 + 256 + 1024 * 16) * 4
    for name, M in (("cubic", 7), ("linear", 3), ("constant", 2), ("quadratic", 4)):
        s = FeatureSpec(name, M)
        assert learner_module.n_features(s) == s.n_features  # counted, not listed


def test_available_memory_is_a_positive_number_with_its_source():
    n, source = learner_module.available_memory()
    assert isinstance(n, int) and n > 0 and isinstance(source, str)


# --- load: a file is exactly what save writes for its own configuration, or refused ---


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A file mid-batch: one update done, 5 episodes asked, 3 told."""
    L = make()
    tell_some(L, 20, 20)
    tell_some(L, 5, 3)
    path = L.save(tmp_path_factory.mktemp("learner") / "l.npz")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files if k != "meta"}
        meta = json.loads(str(f["meta"]))
    return meta, arrays, L


def _history_n(L) -> str:
    """The file's name of the history's episode count (a leaf of the run state)."""
    paths = jax.tree_util.tree_flatten_with_path(L._state)[0]
    keys = [jax.tree_util.keystr(p) for p, _ in paths]
    return f"state_{keys.index('.history.n')}"


def _with(arrays, key, index, value):
    x = arrays[key].copy()
    x[index] = value
    arrays[key] = x


# (case, its edit of the file's meta m and arrays a, the words of its error)
LOAD_CASES = [
    ("W shape", lambda m, a, L: a.update(state_0=np.zeros((2, 7))),
     r"array 'state_0' is float64\[2, 7\] but this configuration has float64\[2, 6\]"),
    ("dtype", lambda m, a, L: a.update(u=a["u"].astype(np.float32)),
     r"array 'u' is float32\[20, 1\] .*float64\[20, 1\] \(saved with and loaded"),
    ("missing array", lambda m, a, L: a.pop("update_keys"),
     r"the file's arrays lacks \['update_keys'\] and has unexpected \[\]"),
    ("extra array", lambda m, a, L: a.update(junk=np.zeros(3)),
     r"the file's arrays lacks \[\] and has unexpected \['junk'\]"),
    ("missing meta", lambda m, a, L: m.pop("told"), r"the file's meta lacks \['told'\]"),
    ("extra meta", lambda m, a, L: m.update(note="hi"),
     r"the file's meta lacks \[\] and has unexpected \['note'\]"),
    ("config not a dict", lambda m, a, L: m.update(config=[1, 2]),
     r"meta\['config'\] must be a dict"),
    ("missing config", lambda m, a, L: m["config"].pop("seed"),
     r"the configuration lacks \['seed'\]"),
    ("extra config", lambda m, a, L: m["config"].update(foo=1),
     r"the configuration lacks \[\] and has unexpected \['foo'\]"),
    ("bad config value", lambda m, a, L: m["config"].update(seed=1.5),
     r"its configuration is refused: seed must be .*1.5"),
    ("update_every changed", lambda m, a, L: m["config"].update(update_every=10),
     r"array 'update_keys' is uint32\[3, 2\] but this configuration has uint32\[6, 2\]"),
    ("max_episodes changed", lambda m, a, L: m["config"].update(max_episodes=120),
     r"array 'state_2' is float64\[60, 1\] but this configuration has float64\[120, 1\]"),
    ("features changed",
     lambda m, a, L: m["config"].update(feature_options=dict(n_components=6, gamma=10.0)),
     r"array 'state_0' is float64\[2, 6\] but this configuration has float64\[2, 7\]"),
    ("told float", lambda m, a, L: m.update(told=1.5), r"counter told = 1.5 is not an integer"),
    ("i string", lambda m, a, L: m.update(i="1"), r"counter i = '1' is not an integer"),
    ("asked bool", lambda m, a, L: m.update(asked=True),
     r"counter asked = True is not an integer"),
    ("told > asked", lambda m, a, L: m.update(told=9),
     r"inconsistent counters \(asked 5, told 9.*0 <= told <= asked"),
    ("i beyond", lambda m, a, L: m.update(i=4),
     r"inconsistent counters .*updates in \[0, 3\]"),
    ("asked after the end", lambda m, a, L: m.update(i=3),
     r"inconsistent counters .*nothing asked after the last update"),
    ("history count", lambda m, a, L: a.update({_history_n(L): np.int32(7)}),
     r"the history holds 7 episodes but the counters say 1 updates of 20"),
    ("non-finite W", lambda m, a, L: _with(a, "state_0", 0, np.nan),
     r"the policy \(W, Σ\) is not finite"),
    ("non-finite r", lambda m, a, L: _with(a, "r", 0, np.inf), r"non-finite values in \['r'\]"),
    ("u outside", lambda m, a, L: _with(a, "u", 0, 1.5), r"breaks contexts u in \[0, 1\]"),
    ("theta outside", lambda m, a, L: _with(a, "theta", 1, 100.0),
     r"breaks parameters in the box"),
    ("reward beyond told", lambda m, a, L: _with(a, "r", 4, 1.0), r"breaks rewards 0 beyond told"),
    ("context beyond asked", lambda m, a, L: _with(a, "u", 7, 0.5), r"breaks u, θ 0 beyond asked"),
]  # fmt: skip


@pytest.mark.parametrize("case, edit, words", LOAD_CASES, ids=[c[0] for c in LOAD_CASES])
def test_a_learner_file_that_does_not_match_its_configuration_is_refused(
    tmp_path, saved, case, edit, words
):
    meta, arrays, L = saved
    meta, arrays = json.loads(json.dumps(meta)), dict(arrays)
    edit(meta, arrays, L)
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.asarray(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match=words) as err:
        Learner.load(bad)
    assert str(err.value).startswith(str(bad))  # names the file


def test_the_untouched_file_loads_and_continues_as_the_original(tmp_path, saved):
    meta, arrays, _ = saved
    np.savez(tmp_path / "same.npz", meta=np.asarray(json.dumps(meta)), **arrays)
    loaded = Learner.load(tmp_path / "same.npz")
    assert (loaded._i, loaded._asked, loaded._told) == (1, 5, 3)
    for k, v in loaded._arrays().items():
        np.testing.assert_array_equal(v, arrays[k])


def test_a_bandit_file_with_two_open_asks_is_refused(tmp_path):
    """The bandit asks one episode at a time: asked = told + 2 cannot be saved."""
    L = make(context_selection="active", algorithm=dict(n_samples_per_update=40))
    tell_some(L, 1, 1)
    L.ask()
    path = L.save(tmp_path / "bandit.npz")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files if k != "meta"}
        meta = json.loads(str(f["meta"]))
    Learner.load(path)  # as saved: accepted
    meta["asked"] = 3
    np.savez(tmp_path / "two.npz", meta=np.asarray(json.dumps(meta)), **arrays)
    with pytest.raises(ValueError, match="the bandit asks one episode at a time"):
        Learner.load(tmp_path / "two.npz")


def test_a_float32_file_is_refused_in_float64(tmp_path, saved):
    """Tests run in float64; a file written in float32 has other dtypes throughout."""
    meta, arrays, _ = saved
    arrays = {k: v.astype(np.float32) if v.dtype == np.float64 else v for k, v in arrays.items()}
    np.savez(tmp_path / "f32.npz", meta=np.asarray(json.dumps(meta)), **arrays)
    assert jnp.result_type(float) == jnp.float64
    with pytest.raises(ValueError, match=r"is float32\[2, 6\] .* has float64\[2, 6\] \(saved"):
        Learner.load(tmp_path / "f32.npz")
