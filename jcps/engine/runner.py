"""One learning run as one pure function: ``make_run(static, env) -> run(hyper, key)``.

The runner only composes. A run is a ``lax.scan`` over policy updates; between
two updates the policy is fixed, so the ``update_every`` episodes are sampled and
evaluated together with the policy's test grid (with uniform contexts in one call
of the reward, so a simulator is compiled once), or episode by episode where a
context selection module chooses each context. Then the batch is stored, PUBSVE's
V̂ refitted where the method or the selection reads it (``jcps.engine.upper``), and the
method updates the policy (``jcps.methods``). A last scan step only tests the
final policy. Sweeps vmap ``run`` over seeds and the traced hyperparameters
(purejaxrl's pattern); the ask/tell learner calls the same steps one by one.

Example:
    >>> import jax
    >>> from jcps import envs, runner, schema
    >>> from jcps.core.features import FeatureSpec
    >>> env = envs.make("rastrigin")
    >>> static = schema.make_static(FeatureSpec("quadratic", 1), n_updates=3, update_every=50)
    >>> run = jax.jit(runner.make_run(static, env))
    >>> state, metrics = run(schema.make_hyper(epsilon=1.0), jax.random.key(0))
    >>> metrics.test_error.shape
    (4,)
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jcps import methods, selection
from jcps.core import episodes, features, policy
from jcps.core.episodes import Batch, History, Task
from jcps.core.params import Hyper, Static
from jcps.engine import schema, upper
from jcps.envs.base import Env


class RunState(NamedTuple):
    method: Any  # the method's state (``jcps.methods``); ``.policy`` is the policy
    history: History
    feature_params: features.NystroemParams | None
    upper: Any  # PUBSVE's V̂ (``jcps.engine.upper``) where the run needs it, else None
    selection: Any  # the context selection's state; None for uniform contexts


class Metrics(NamedTuple):
    """Per-update records; ``test_error`` has the initial policy's error first."""

    test_error: Float[Array, " U+1"]  # mean V(s) − r(π(s), s) on the test grid
    mean_reward: Float[Array, " U"]  # mean reward of the episodes before each update
    n_nonfinite: Int[Array, " U"]  # non-finite rewards (dropped from training)
    final_context_errors: Float[Array, " T"]  # the final policy's error per test context
    method: Any  # the method's ``Info`` per update
    upper: Any  # ``upper.Info`` per update, or None
    selection: Any  # the selection's ``Info`` per update (sequential ones), or None


def flat_metrics(metrics: Metrics | dict) -> dict[str, Any]:
    """{name: array} with the components' records inlined (the results files' names);
    ``metrics`` may also be ``learn``'s dict of one update's records."""
    out = {}
    items = metrics.items() if isinstance(metrics, dict) else metrics._asdict().items()
    for name, value in items:
        if value is None:
            continue
        part = value._asdict() if hasattr(value, "_asdict") else {name: value}
        clash = set(part) & set(out)
        if clash:
            raise ValueError(f"metric name(s) {sorted(clash)} recorded twice: rename one")
        out |= part
    return out


def _dtype(static: Static):
    """The run's float type; float64 needs 64-bit JAX (``jax.enable_x64``), without
    which JAX would silently compute in float32."""
    if static.dtype == "float64" and jnp.result_type(float) != jnp.float64:
        raise ValueError(
            "Static.dtype = 'float64' needs 64-bit JAX: run inside "
            "`with jax.enable_x64(True):` (the sweep does), or set jax_enable_x64"
        )
    return jnp.dtype(static.dtype) if static.dtype else jnp.result_type(float)


def cast(static: Static, hyper: Hyper) -> Hyper:
    """Every traced value as the run's float type."""
    return jax.tree.map(lambda x: jnp.asarray(x, _dtype(static)), hyper)


def init(static: Static, task: Task, hyper: Hyper, key: jax.Array) -> tuple[RunState, jax.Array]:
    """The run's initial state and its per-update keys [n_updates]."""
    dtype, hyper = _dtype(static), cast(static, hyper)
    key_features, key_updates = jax.random.split(key)
    fparams = features.init(static.features, key_features, dtype)
    method_state = methods.get(static.method).init(static, hyper, task)
    M, N = task.context_low.shape[0], task.action_low.shape[0]
    history = episodes.empty_history(static.history_capacity, M, N, dtype)
    up = upper.init(static, dtype) if static.needs_upper else None
    sel = selection.get(static.context_selection)
    sel_state = None if sel.BATCHED else sel.init(static, dtype)
    state = RunState(method_state, history, fparams, up, sel_state)
    return state, jax.random.split(key_updates, static.n_updates)


def _phi(static: Static, state: RunState, u):
    return features.apply(static.features, state.feature_params, u)


def sample_batch(static: Static, task: Task, state: RunState, key_update):
    """A batched selection (uniform contexts): the update's batch (u, θ) and the key
    of its training set."""
    key_episodes, key_select = jax.random.split(key_update)
    key_contexts, key_theta = jax.random.split(key_episodes)
    sel = selection.get(static.context_selection)
    u = sel.contexts(static, key_contexts, state.history.r.dtype)
    pol = state.method.policy
    theta = jax.vmap(
        lambda k, s: policy.sample(
            k, pol, _phi(static, state, s), task.action_low, task.action_high
        )
    )(jax.random.split(key_theta, static.update_every), u)
    return u, theta, key_select


def choose(static: Static, task: Task, hyper: Hyper, state: RunState, sel_state, key_episode):
    """Sequential selection: one episode's arm, context u and parameters θ."""
    hyper = cast(static, hyper)
    # The selection's own key (candidate contexts) leaves θ's key as it was.
    key_choice = jax.random.fold_in(key_episode, 1)
    arm, u = selection.get(static.context_selection).choose(static, hyper, sel_state, key_choice)
    pol, lo, hi = state.method.policy, task.action_low, task.action_high
    return arm, u, policy.sample(key_episode, pol, _phi(static, state, u), lo, hi)


def observe(static: Static, hyper: Hyper, state: RunState, sel_state, arm, u, r):
    """Sequential selection: the selection's state after the episode's reward, and
    the episode's intrinsic reward ρ."""
    sel = selection.get(static.context_selection)
    return sel.observe(static, cast(static, hyper), sel_state, arm, u, r, state.upper)


def learn(
    static: Static, task: Task, hyper: Hyper, state: RunState, u, theta, r, sel_state, key_select
):
    """Store the batch, refit V̂ where needed, update the policy (the method)."""
    hyper = cast(static, hyper)
    h = episodes.append(state.history, u, theta, r)
    up, width, up_info = state.upper, None, None
    if static.needs_upper:
        up, width, up_info = upper.fit(static, hyper.pubsve, state.upper, h)
    batch = Batch(h, state.feature_params, up, width, task)
    method_state, info = methods.get(static.method).update(
        static, hyper, state.method, batch, key_select
    )
    finite = jnp.isfinite(r)
    stats = dict(
        mean_reward=jnp.sum(jnp.where(finite, r, 0.0))
        / jnp.maximum(jnp.sum(finite), 1).astype(r.dtype),
        n_nonfinite=jnp.sum(~finite).astype(jnp.int32),
        method=info,
        upper=up_info,
    )
    return RunState(method_state, h, state.feature_params, up, sel_state), stats


def _test(static: Static, task: Task, env: Env, state: RunState):
    """The test grid's raw contexts, the policy's mean actions there, and V(s)."""
    dtype = state.history.r.dtype
    test_s, test_v = jnp.asarray(env.test_contexts, dtype), jnp.asarray(env.test_optimum, dtype)
    phi = jax.vmap(lambda s: _phi(static, state, s))(episodes.normalise(task, test_s))
    pol = state.method.policy
    actions = jax.vmap(lambda p: policy.mean(pol, p, task.action_low, task.action_high))(phi)
    return test_s, actions, test_v


def _sequential_episodes(static, task, env, hyper, state: RunState, key):
    """Episode by episode: the selection picks each context (docs/algorithms.md §6)."""
    sel = selection.get(static.context_selection)

    def episode(sel_state, key_episode):
        arm, u, theta = choose(static, task, hyper, state, sel_state, key_episode)
        r = env.reward_fn(episodes.raw(task, u), theta)
        sel_state, rho = observe(static, hyper, state, sel_state, arm, u, r)
        return sel_state, (u, theta, r, arm, rho)

    keys = jax.random.split(key, static.update_every)
    sel_state, (u, theta, r, arms, rhos) = jax.lax.scan(episode, state.selection, keys)
    return u, theta, r, sel_state, sel.info(static, arms, rhos, u)


def _step(static, task, env, hyper, state: RunState, key_update, apply):
    """The episodes under the current policy, its test errors, and the update (kept
    only where ``apply``: the run's last step only evaluates)."""
    ue = static.update_every
    test_s, test_a, test_v = _test(static, task, env, state)
    if selection.get(static.context_selection).BATCHED:
        u, theta, key_select = sample_batch(static, task, state, key_update)
        s_all = jnp.concatenate([episodes.raw(task, u), test_s])
        r_all = jax.vmap(env.reward_fn)(s_all, jnp.concatenate([theta, test_a]))
        r, errors = r_all[:ue], test_v - r_all[ue:]
        sel_state, sel_info = state.selection, None
    else:
        key_episodes, key_select = jax.random.split(key_update)
        u, theta, r, sel_state, sel_info = _sequential_episodes(
            static, task, env, hyper, state, key_episodes
        )
        errors = test_v - jax.vmap(env.reward_fn)(test_s, test_a)
    learned, stats = learn(static, task, hyper, state, u, theta, r, sel_state, key_select)
    state = jax.tree.map(lambda a, b: jnp.where(apply, a, b), learned, state)
    return state, stats | dict(selection=sel_info), errors


def tapped(tap):
    """``f(step, test_error, mean_reward) -> test_error`` that also hands the values to
    the host function ``tap(step, test_error, mean_reward)`` (``jax.debug.callback``).
    Under ``vmap`` the host gets one call per step with the whole batch's values
    ([runs] arrays), not one per run; the returned value is its input, unchanged."""

    @jax.custom_batching.custom_vmap
    def f(step, err, reward):
        jax.debug.callback(tap, step, err, reward)
        return err

    @f.def_vmap
    def _batched(axis_size, in_batched, step, err, reward):
        def full(x, batched):
            return x if batched else jnp.broadcast_to(x, (axis_size, *jnp.shape(x)))

        step = step[0] if in_batched[0] else step  # the scan's step: the same for all runs
        err, reward = full(err, in_batched[1]), full(reward, in_batched[2])
        jax.debug.callback(tap, step, err, reward)
        return err, True

    return f


def make_run(static: Static, env: Env, tap=None):
    """Build ``run(hyper, key) -> (RunState, Metrics)`` for one run (pure, jittable).

    ``tap``: a host function ``tap(step, test_error, mean_reward)`` called after every
    scan step (step ``n_updates`` only tests the final policy) with the mean test error
    of the policy that step tested and the mean reward of its episodes: the sweep's
    live view (``jcps.experiment.live``). None (the default) adds nothing to the
    program; with a tap the arrays are the same."""
    if static.features.n_context_dims != env.n_context_dims:
        raise ValueError(
            f"features are for {static.features.n_context_dims}-D contexts but "
            f"{env.name} has {env.n_context_dims}-D contexts"
        )

    def run(hyper: Hyper, key: jax.Array) -> tuple[RunState, Metrics]:
        task = episodes.task_of(env, _dtype(static))
        state0, update_keys = init(static, task, hyper, key)

        # n_updates + 1 steps: step i tests policy i; the last step only tests (its
        # update is discarded), so the test grid needs no call site outside the scan.
        def body(carry, xs):
            state, _ = carry
            state, stats, errors = _step(static, task, env, hyper, state, *xs[:2])
            err = jnp.mean(errors)
            if tap is not None:
                err = tapped(tap)(xs[2], err, stats["mean_reward"])
            return (state, errors), (stats, err)

        n = static.n_updates
        keys = jnp.concatenate([update_keys, update_keys[-1:]])
        apply = jnp.arange(n + 1) < n
        errors0 = jnp.zeros(env.test_contexts.shape[0], _dtype(static))
        # The last step's records are dropped; its context errors are the run's final ones.
        xs = (keys, apply) if tap is None else (keys, apply, jnp.arange(n + 1))
        (state, errors), (stats, test_error) = jax.lax.scan(body, (state0, errors0), xs)
        stats = jax.tree.map(lambda v: v[:n], stats)
        return state, Metrics(test_error=test_error, final_context_errors=errors, **stats)

    return run


def numerics(static: Static) -> dict:
    """What a configuration's arrays depend on beyond its TOML (``schema.numerics``)."""
    return schema.numerics(static)


def episodes_at(static: Static) -> np.ndarray:
    """Episode count at each entry of ``Metrics.test_error`` (0 = initial policy)."""
    return np.arange(static.n_updates + 1) * static.update_every


def n_updates_for(n_episodes: int, update_every: int) -> int:
    """Updates that fit into ``n_episodes`` (rounded up)."""
    return math.ceil(n_episodes / update_every)
