"""Contract tests over the registries (evosax's pattern): every method, context
selection and environment that is registered keeps its module's contract."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jcps import envs, methods, selection
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema
from jcps.experiment import names

METHOD_PARTS = ("init", "update", "USES", "State", "Info")


@pytest.mark.parametrize("name", methods.NAMES)
def test_method_contract(name):
    """Each method runs inside the runner, keeps its policy valid, reports a flat,
    uniquely named Info and declares its numerics (part of the sweep hash)."""
    module = methods.get(name)
    for part in METHOD_PARTS:
        assert hasattr(module, part), f"{name} lacks {part}"
    assert "policy" in module.State._fields
    assert names.label(name) == methods.REGISTRY[name][1]
    env = envs.make("rastrigin")
    static = schema.make_static(
        FeatureSpec("quadratic", 1), n_updates=2, update_every=40, method=name, svr_iters=5
    )
    assert set(static.uses) <= set(schema.components()), "every group it uses is declared"
    assert schema.numerics(static), "every method runs a versioned solver (hashed)"
    state, m = jax.jit(runner.make_run(static, env))(schema.make_hyper(), jax.random.key(0))
    flat = runner.flat_metrics(m)
    fields = [n for part in m if hasattr(part, "_fields") for n in part._fields]
    assert len(fields) == len(set(fields)), "metric names must be unique when flattened"
    assert set(module.Info._fields) <= set(flat)
    assert all(np.all(np.isfinite(np.asarray(v))) for v in flat.values())
    if "kl" in flat:  # the REPS methods: the update's KL meets its bound ε = 1
        np.testing.assert_array_less(np.asarray(flat["kl"]), 1.0 + 1e-3)
    assert not np.any(np.asarray(flat["update_failed"]))
    assert np.all(np.linalg.eigvalsh(np.asarray(state.method.policy.Sigma)) > 0)
    assert (state.upper is not None) == static.needs_upper


@pytest.mark.parametrize("name", selection.NAMES)
def test_selection_contract(name):
    """Each selection chooses contexts in [0, 1]^M, and sequential ones record one
    Info per update."""
    module = selection.get(name)
    assert hasattr(module, "BATCHED") and (hasattr(module, "USES") or hasattr(module, "uses"))
    parts = ("contexts",) if module.BATCHED else ("init", "choose", "observe", "info")
    for part in parts:
        assert hasattr(module, part), f"{name} lacks {part}"
    env = envs.make("catapult", n_test=5)
    static = schema.make_static(
        FeatureSpec("quadratic", 1),
        n_updates=2,
        update_every=20,
        context_selection=name,
        n_training_contexts=5,
    )
    state, m = jax.jit(runner.make_run(static, env))(schema.make_hyper(), jax.random.key(1))
    u = np.asarray(state.history.s[: static.n_episodes])
    assert np.all((u >= 0) & (u <= 1))
    if module.BATCHED:
        assert m.selection is None
    elif hasattr(m.selection, "arm_counts"):  # the selections over training contexts
        assert np.asarray(m.selection.arm_counts).sum(axis=-1).tolist() == [20, 20]
    else:
        assert all(np.asarray(v).shape == (2,) for v in m.selection)


@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_environment_contract(name):
    """``dims`` agrees with the built environment without building it; the boxes,
    the test grid and one reward are well formed."""
    if name == "arm":
        pytest.importorskip("mujoco.mjx")
    module = envs.module(name)
    env = envs.make(name)
    assert module.dims() == (env.n_context_dims, env.n_action_dims)
    assert envs.context_dims(name) == env.n_context_dims
    assert np.all(env.context_high > env.context_low)
    assert np.all(env.action_high >= env.action_low)
    T = env.test_contexts.shape[0]
    assert env.test_contexts.shape == (T, env.n_context_dims) and env.test_optimum.shape == (T,)
    assert isinstance(envs.switches(name, "cpu"), dict)
    s = jnp.asarray(env.test_contexts[0])
    r = env.reward_fn(s, jnp.asarray(env.initial_mean, s.dtype))
    assert r.shape == () and np.isfinite(float(r))
    assert float(r) <= float(env.test_optimum[0]) + 1e-6
