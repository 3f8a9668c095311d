"""One learning run as one pure function: ``make_run(static, env) -> run(hyper, key)``.

A run is a ``lax.scan`` over policy updates. Between two updates the policy is
fixed, so the ``update_every`` episodes are sampled and evaluated as one batch;
then the training set is chosen (C-REPS: the last N_upd samples, SPEC §2), the
dual is solved and the policy refitted. Sweeps vmap ``run`` over seeds and over
the traced hyperparameters (purejaxrl's pattern).

Example:
    >>> import jax
    >>> from jcps import envs, runner
    >>> from jcps.features import FeatureSpec
    >>> env = envs.make("rastrigin")
    >>> static = runner.Static(FeatureSpec("quadratic", 1), n_updates=3, update_every=50)
    >>> run = jax.jit(runner.make_run(static, env))
    >>> state, metrics = run(runner.Hyper(epsilon=1.0), jax.random.key(0))
    >>> metrics.test_error.shape
    (4,)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jcps import creps, features, policy
from jcps.envs.base import Env
from jcps.features import FeatureSpec

METHODS = ("creps",)


@dataclass(frozen=True)
class Static:
    """Shapes, counts and names, closed over at trace time.

    Args:
        features: the context feature map.
        n_updates: policy updates per run.
        update_every: episodes between two updates (the first after this many).
        n_samples_per_update: N_upd, the training-set size.
        method: ``creps``.
        covariance_mean: ``old`` or ``new`` (SPEC §1).
        dual_iters: Newton iterations of the C-REPS dual.
    """

    features: FeatureSpec
    n_updates: int
    update_every: int
    n_samples_per_update: int = 200
    method: str = "creps"
    covariance_mean: str = "old"
    dual_iters: int = 20

    def __post_init__(self):
        for name in ("n_updates", "update_every", "n_samples_per_update", "dual_iters"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; choose one of {METHODS}")
        if self.covariance_mean not in ("old", "new"):
            raise ValueError(
                f"covariance_mean must be 'old' or 'new', got {self.covariance_mean!r}"
            )

    @property
    def n_episodes(self) -> int:
        return self.n_updates * self.update_every

    @property
    def history_capacity(self) -> int:
        return max(self.n_episodes, self.n_samples_per_update)


class Hyper(NamedTuple):
    """Traced, vmappable hyperparameters (scalars, or arrays under vmap)."""

    epsilon: Float[Array, ""] | float = 1.0  # KL bound ε
    ridge: Float[Array, ""] | float = 1e-4  # λ of the weighted fit
    sigma0: Float[Array, ""] | float = 1.0  # initial exploration σ0
    eta_min: Float[Array, ""] | float = 1e-8


_HYPER_RULES = {
    "epsilon": (lambda v: v > 0, "> 0"),
    "ridge": (lambda v: v >= 0, ">= 0"),
    "sigma0": (lambda v: v > 0, "> 0"),
    "eta_min": (lambda v: v > 0, "> 0"),
}


def check_hyper(hyper: Hyper) -> None:
    """Eager validation: raise ValueError naming the first bad value (before compiling)."""
    for name, value in hyper._asdict().items():
        arr = np.asarray(value, dtype=float)
        rule, text = _HYPER_RULES[name]
        bad = ~(np.isfinite(arr) & rule(arr))
        if np.any(bad):
            raise ValueError(f"hyperparameter {name} must be finite and {text}, got {arr[bad][0]}")


class History(NamedTuple):
    s: Float[Array, "cap M"]  # normalised contexts
    theta: Float[Array, "cap N"]  # clipped parameters
    r: Float[Array, " cap"]  # rewards
    n: Int[Array, ""]  # episodes stored


class RunState(NamedTuple):
    policy: policy.PolicyState
    history: History
    feature_params: features.NystroemParams | None


class Metrics(NamedTuple):
    """Per-update records; ``test_error`` has the initial policy's error first."""

    test_error: Float[Array, " U+1"]  # mean V(s) − r(π(s), s) on the test grid
    mean_reward: Float[Array, " U"]  # mean reward of the episodes before each update
    eta: Float[Array, " U"]
    kl: Float[Array, " U"]
    dual_residual: Float[Array, " U"]
    dual_iters: Float[Array, " U"]
    n_nonfinite: Int[Array, " U"]  # non-finite rewards (dropped from training)


def make_run(static: Static, env: Env):
    """Build ``run(hyper, key) -> (RunState, Metrics)`` for one run (pure, jittable)."""
    if static.features.n_context_dims != env.n_context_dims:
        raise ValueError(
            f"features are for {static.features.n_context_dims}-D contexts but "
            f"{env.name} has {env.n_context_dims}-D contexts"
        )
    spec = static.features
    ue, n_upd, cap = static.update_every, static.n_samples_per_update, static.history_capacity
    M, N = env.n_context_dims, env.n_action_dims

    def consts(dtype):
        c = lambda x: jnp.asarray(x, dtype)  # noqa: E731
        return dict(
            c_lo=c(env.context_low),
            c_hi=c(env.context_high),
            a_lo=c(env.action_low),
            a_hi=c(env.action_high),
            test_s=c(env.test_contexts),
            test_v=c(env.test_optimum),
            mean0=c(env.initial_mean),
        )

    def test_error(pol, fparams, k):
        s_norm = (k["test_s"] - k["c_lo"]) / (k["c_hi"] - k["c_lo"])
        phi = jax.vmap(lambda s: features.apply(spec, fparams, s))(s_norm)
        a = jax.vmap(lambda p: policy.mean(pol, p, k["a_lo"], k["a_hi"]))(phi)
        r = jax.vmap(env.reward_fn)(k["test_s"], a)
        return jnp.mean(k["test_v"] - r)

    def run(hyper: Hyper, key: jax.Array) -> tuple[RunState, Metrics]:
        dtype = jnp.result_type(float)
        k = consts(dtype)
        hyper = Hyper(*(jnp.asarray(h, dtype) for h in hyper))
        key_features, key_updates = jax.random.split(key)
        fparams = features.init(spec, key_features, dtype)
        pol = policy.init(k["mean0"], spec.n_features, hyper.sigma0)
        history = History(
            jnp.zeros((cap, M), dtype),
            jnp.zeros((cap, N), dtype),
            jnp.zeros((cap,), dtype),
            jnp.zeros((), jnp.int32),
        )
        phi_of = jax.vmap(lambda s: features.apply(spec, fparams, s))

        def update(state: RunState, key_update):
            key_contexts, key_theta = jax.random.split(key_update)
            # The batch of episodes under the fixed policy.
            u = jax.random.uniform(key_contexts, (ue, M), dtype)
            s_raw = k["c_lo"] + u * (k["c_hi"] - k["c_lo"])
            phi = phi_of(u)
            theta = jax.vmap(
                lambda kk, p: policy.sample(kk, state.policy, p, k["a_lo"], k["a_hi"])
            )(jax.random.split(key_theta, ue), phi)
            r = jax.vmap(env.reward_fn)(s_raw, theta)
            h = state.history
            h = History(
                jax.lax.dynamic_update_slice(h.s, u, (h.n, jnp.int32(0))),
                jax.lax.dynamic_update_slice(h.theta, theta, (h.n, jnp.int32(0))),
                jax.lax.dynamic_update_slice(h.r, r, (h.n,)),
                h.n + ue,
            )
            # C-REPS training set: the last N_upd samples (a sliding window).
            start = jnp.maximum(h.n - n_upd, 0)
            idx = start + jnp.arange(n_upd, dtype=jnp.int32)
            s_t, theta_t, r_t = h.s[idx], h.theta[idx], h.r[idx]
            mask = (idx < h.n) & jnp.isfinite(r_t)
            r_t = jnp.where(mask, r_t, 0.0)
            phi_t = phi_of(s_t)
            sol, info = creps.solve_dual(
                r_t, phi_t, mask, hyper.epsilon, hyper.eta_min, static.dual_iters
            )
            new_policy = policy.fit(
                phi_t, theta_t, sol.d, state.policy, hyper.ridge, static.covariance_mean
            )
            metrics = dict(
                test_error=test_error(new_policy, fparams, k),
                mean_reward=jnp.sum(jnp.where(jnp.isfinite(r), r, 0.0))
                / jnp.maximum(jnp.sum(jnp.isfinite(r)), 1).astype(dtype),
                eta=sol.eta,
                kl=info.kl,
                dual_residual=info.residual,
                dual_iters=info.n_iter,
                n_nonfinite=jnp.sum(~jnp.isfinite(r)).astype(jnp.int32),
            )
            return RunState(new_policy, h, state.feature_params), metrics

        state0 = RunState(pol, history, fparams)
        err0 = test_error(pol, fparams, k)
        state, m = jax.lax.scan(update, state0, jax.random.split(key_updates, static.n_updates))
        m["test_error"] = jnp.concatenate([err0[None], m["test_error"]])
        return state, Metrics(**m)

    return run


def episodes(static: Static) -> np.ndarray:
    """Episode count at each entry of ``Metrics.test_error`` (0 = initial policy)."""
    return np.arange(static.n_updates + 1) * static.update_every


def n_updates_for(n_episodes: int, update_every: int) -> int:
    """Updates that fit into ``n_episodes`` (rounded up)."""
    return math.ceil(n_episodes / update_every)
