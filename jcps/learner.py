"""aC-REPS, C-REPS and active context selection for tasks outside JAX: ask / tell.

The learner runs the batched engine's own steps (``runner.make_core``): the same
sampling, training-set choice, PUBSVE, SVR, dual and fit, jitted, one episode at
a time. NumPy in, NumPy out; the policy update runs inside the ``tell`` that
completes an update's batch of ``update_every`` episodes.

Example (the catapult's reward stands in for a robot):
    >>> import numpy as np
    >>> from jcps import Learner
    >>> from jcps.envs import catapult
    >>> learner = Learner(context_low=[2.0], context_high=[10.0],
    ...                   param_low=[0.0, 5.0], param_high=[np.pi / 2, 10.0],
    ...                   initial_mean=[np.pi / 4, 7.5], method="creps",
    ...                   features="nystroem", update_every=50, max_episodes=100)
    >>> for _ in range(100):
    ...     s, theta = learner.ask()
    ...     learner.tell(catapult.shoot(s, theta))
    >>> learner.n_updates_done
    2

Errors (a wrong shape, a non-finite reward, a context outside the box, ``tell``
without ``ask``) raise ``ValueError`` before anything changes: the learner's
state is as it was, so one bad reading does not lose the run. ``save`` and
``Learner.load`` keep the whole state; a loaded learner continues bit for bit.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jcps import features, policy, runner
from jcps.envs.base import Env
from jcps.features import FeatureSpec

FORMAT = "jcps-learner-1"


def _vector(name: str, value, n: int | None = None) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = a[None]
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        want = f"[{n}]" if n is not None else "a 1-D array"
        raise ValueError(f"{name} must have shape {want}, got {np.shape(value)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


class Learner:
    """An ask/tell learner over a context box and a parameter box.

    Args:
        context_low, context_high: the context box [M]; contexts outside it are
            refused.
        param_low, param_high: the parameter box [N]; sampled parameters are
            clipped to it.
        initial_mean: the initial policy mean [N] (e.g. a demonstration's DMP
            weights).
        method: "creps" or "acreps".
        context_selection: "uniform" (contexts drawn from the box, or given by the
            user in ``ask``), "active" (the discounted-UCB bandit over
            ``n_training_contexts`` grid contexts) or "round_robin".
        features: "constant", "linear", "affine", "quadratic", "cubic" or "nystroem".
        update_every: episodes between two policy updates.
        max_episodes: the run's length (sizes the history buffers).
        seed: the run's random seed (as ``runner.make_run``'s key).
        hyper: a ``runner.Hyper`` or a dict of its fields (ε, σ0, τ, H, …).
        algorithm: further ``runner.Static`` fields (``n_samples_per_update``, …).
        feature_options: ``n_components`` and ``gamma`` of the Nyström features.
    """

    def __init__(
        self,
        context_low,
        context_high,
        param_low,
        param_high,
        initial_mean,
        *,
        method: str = "acreps",
        context_selection: str = "uniform",
        features: str = "quadratic",
        update_every: int = 100,
        max_episodes: int = 10000,
        seed: int = 0,
        hyper: runner.Hyper | dict | None = None,
        algorithm: dict | None = None,
        feature_options: dict | None = None,
    ):
        c_lo = _vector("context_low", context_low)
        c_hi = _vector("context_high", context_high, len(c_lo))
        if np.any(c_hi <= c_lo):
            raise ValueError(f"context_high must exceed context_low: {c_lo} vs {c_hi}")
        a_lo = _vector("param_low", param_low)
        a_hi = _vector("param_high", param_high, len(a_lo))
        if np.any(a_hi < a_lo):
            raise ValueError(f"param_high must not be below param_low: {a_lo} vs {a_hi}")
        mean0 = _vector("initial_mean", initial_mean, len(a_lo))
        if np.any((mean0 < a_lo) | (mean0 > a_hi)):
            raise ValueError(f"initial_mean {mean0.tolist()} lies outside the parameter box")
        for name, v in (("update_every", update_every), ("max_episodes", max_episodes)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        hyper = hyper or {}
        hyper_dict = hyper._asdict() if isinstance(hyper, runner.Hyper) else dict(hyper)
        unknown = set(hyper_dict) - set(runner.Hyper._fields)
        if unknown:
            raise ValueError(f"unknown hyperparameter(s) {sorted(unknown)}")
        hyper = runner.Hyper(**{k: float(v) for k, v in hyper_dict.items()})
        runner.check_hyper(hyper)
        feature_options = dict(feature_options or {})
        spec = FeatureSpec(features, len(c_lo), **feature_options)
        algorithm = dict(algorithm or {})
        static = runner.Static(
            spec,
            n_updates=runner.n_updates_for(max_episodes, update_every),
            update_every=update_every,
            method=method,
            context_selection=context_selection,
            **algorithm,
        )
        self.config = dict(
            context_low=c_lo.tolist(),
            context_high=c_hi.tolist(),
            param_low=a_lo.tolist(),
            param_high=a_hi.tolist(),
            initial_mean=mean0.tolist(),
            method=method,
            context_selection=context_selection,
            features=features,
            update_every=update_every,
            max_episodes=max_episodes,
            seed=seed,
            hyper=hyper._asdict(),
            algorithm=algorithm,
            feature_options=feature_options,
        )
        self.static, self.hyper = static, hyper
        self._env = Env(
            name="user task",
            context_low=c_lo,
            context_high=c_hi,
            action_low=a_lo,
            action_high=a_hi,
            initial_mean=mean0,
            test_contexts=c_lo[None],
            test_optimum=np.zeros(1),
            reward_fn=None,
        )
        core = runner.make_core(static, self._env)
        self._sample_batch = jax.jit(core.sample_batch)
        self._choose = jax.jit(core.choose)
        self._observe = jax.jit(core.observe)
        self._learn = jax.jit(core.learn)
        self._sample_at = jax.jit(self._sample_for_context)
        state, keys = jax.jit(core.init)(hyper, jax.random.key(seed))
        self._state = state
        self._update_keys = keys
        self._i = 0  # updates done
        self._new_batch()

    # ----------------------------------------------------------------- internals
    def _sample_for_context(self, state, u, key):
        dtype = jnp.result_type(float)
        phi = features.apply(self.static.features, state.feature_params, u)
        lo = jnp.asarray(self._env.action_low, dtype)
        hi = jnp.asarray(self._env.action_high, dtype)
        return policy.sample(key, state.policy, phi, lo, hi)

    def _new_batch(self):
        ue = self.static.update_every
        M, N = self._env.n_context_dims, self._env.n_action_dims
        dtype = np.dtype(jnp.result_type(float))
        self._u = np.zeros((ue, M), dtype)
        self._theta = np.zeros((ue, N), dtype)
        self._r = np.zeros(ue, dtype)
        self._arms = np.zeros(ue, np.int32)
        self._asked = self._told = 0
        self._bandit = self._state.bandit
        self._drawn = None
        if self._i < self.static.n_updates:
            key = self._update_keys[self._i]
            if self.static.context_selection == "uniform":
                u, theta, self._key_select = self._sample_batch(self.hyper, self._state, key)
                self._drawn = (np.asarray(u), np.asarray(theta))
            else:
                key_episodes, self._key_select = jax.random.split(key)
                self._episode_keys = jax.random.split(key_episodes, ue)

    def _raw(self, u):
        return self._env.context_low + u * (self._env.context_high - self._env.context_low)

    # --------------------------------------------------------------------- API
    @property
    def n_updates_done(self) -> int:
        return self._i

    @property
    def episodes_done(self) -> int:
        return self._i * self.static.update_every + self._told

    @property
    def policy(self) -> policy.PolicyState:
        """The current upper-level policy (W, Σ) as NumPy arrays."""
        return policy.PolicyState(*(np.asarray(a) for a in self._state.policy))

    def mean(self, context) -> np.ndarray:
        """The deterministic policy's parameters W φ(s) for one raw context."""
        s = self._env.check_contexts(context)[0]
        u = jnp.asarray(self._env.normalise(s), jnp.result_type(float))
        phi = features.apply(self.static.features, self._state.feature_params, u)
        lo, hi = self._env.action_low, self._env.action_high
        return np.asarray(policy.mean(self._state.policy, phi, lo, hi))

    def ask(self, context=None) -> tuple[np.ndarray, np.ndarray]:
        """The next episode: (raw context [M], parameters [N]) to run.

        With ``context_selection="uniform"`` the context is drawn from the box
        unless ``context`` gives it; with a bandit it is the bandit's choice, and
        every ask must be answered by a ``tell`` before the next.
        """
        if self._i >= self.static.n_updates:
            raise ValueError(
                f"the learner has run its max_episodes = {self.config['max_episodes']}"
            )
        j = self._asked
        if j >= self.static.update_every:
            raise ValueError(
                f"{self._asked - self._told} episodes await tell(); the update after "
                f"{self.static.update_every} episodes needs their rewards first"
            )
        if self.static.context_selection != "uniform":
            if context is not None:
                raise ValueError(
                    f"context_selection={self.static.context_selection!r} chooses the "
                    "contexts; pass no context to ask()"
                )
            if self._asked > self._told:
                raise ValueError("the bandit needs the last episode's reward: tell() first")
            arm, u, theta = self._choose(
                self.hyper, self._state, self._bandit, self._episode_keys[j]
            )
            self._arms[j] = int(arm)
            u, theta = np.asarray(u), np.asarray(theta)
        elif context is None:
            u, theta = self._drawn[0][j], self._drawn[1][j]
        else:
            s = self._env.check_contexts(context)[0]
            dtype = jnp.result_type(float)
            u = np.asarray(self._env.normalise(s), dtype)
            key = jax.random.fold_in(self._key_select, 1 + j)
            theta = np.asarray(self._sample_at(self._state, jnp.asarray(u), key))
        self._u[j], self._theta[j] = u, theta
        self._asked += 1
        return self._raw(self._u[j].astype(float)), self._theta[j].astype(float).copy()

    def tell(self, reward, context=None) -> dict | None:
        """The reward of the oldest episode asked for and not yet told.

        ``context``, if given, must be that episode's raw context (a check for
        loops that run several episodes at once). Returns the update's metrics
        (η, KL, …) when this reward completed a batch and the policy was updated.
        """
        if self._told >= self._asked:
            raise ValueError("tell() without a matching ask(): every reward needs its ask()")
        r = np.asarray(reward, dtype=float)
        if r.shape not in ((), (1,)):
            raise ValueError(f"a reward must be one number, got shape {r.shape}")
        r = float(r.reshape(()))
        if not math.isfinite(r):
            raise ValueError(f"reward {r} is not finite; the learner's state is unchanged")
        j = self._told
        if context is not None:
            s = self._env.check_contexts(context)[0]
            if not np.allclose(s, self._raw(self._u[j].astype(float)), rtol=1e-6, atol=1e-9):
                raise ValueError(
                    f"tell() got context {s.tolist()} but the episode was asked for "
                    f"{self._raw(self._u[j].astype(float)).tolist()}"
                )
        if self.static.context_selection != "uniform":
            self._bandit = self._observe(
                self.hyper,
                self._state,
                self._bandit,
                jnp.int32(self._arms[j]),
                jnp.asarray(self._u[j]),
                jnp.asarray(r, self._r.dtype),
            )
        self._r[j] = r
        self._told += 1
        if self._told < self.static.update_every:
            return None
        self._state, metrics = self._learn(
            self.hyper,
            self._state,
            jnp.asarray(self._u),
            jnp.asarray(self._theta),
            jnp.asarray(self._r),
            self._bandit,
            self._key_select,
        )
        self._i += 1
        self._new_batch()
        return {k: np.asarray(v).item() for k, v in metrics.items()}

    # -------------------------------------------------------------- save / load
    def _arrays(self) -> dict[str, np.ndarray]:
        leaves = jax.tree.leaves(self._state)
        out = {f"state_{i}": np.asarray(x) for i, x in enumerate(leaves)}
        out["update_keys"] = np.asarray(jax.random.key_data(self._update_keys))
        if self.static.context_selection == "uniform" and self._drawn is not None:
            out["drawn_u"], out["drawn_theta"] = self._drawn
        if self.static.context_selection != "uniform":
            for i, x in enumerate(jax.tree.leaves(self._bandit)):
                out[f"bandit_{i}"] = np.asarray(x)
        out |= dict(u=self._u, theta=self._theta, r=self._r, arms=self._arms)
        return out

    def save(self, path: str | Path) -> Path:
        """Write the whole state to ``path`` (.npz), atomically."""
        path = Path(path)
        arrays = self._arrays()
        meta = dict(
            format=FORMAT, config=self.config, i=self._i, asked=self._asked, told=self._told
        )
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp.npz")
        os.close(fd)
        try:
            np.savez(tmp, meta=np.asarray(json.dumps(meta)), **arrays)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Learner:
        """A learner that continues exactly where the saved one stopped."""
        with np.load(path) as f:
            meta = json.loads(str(f["meta"]))
            if meta.get("format") != FORMAT:
                raise ValueError(f"{path}: not a jcps learner file ({meta.get('format')!r})")
            arrays = {k: f[k] for k in f.files if k != "meta"}
        self = cls(**meta["config"])
        leaves, treedef = jax.tree.flatten(self._state)
        self._state = jax.tree.unflatten(
            treedef, [jnp.asarray(arrays[f"state_{i}"]) for i in range(len(leaves))]
        )
        self._update_keys = jax.random.wrap_key_data(jnp.asarray(arrays["update_keys"]))
        self._i = meta["i"]
        self._new_batch()  # the batch's keys; then the saved episodes of the batch
        if self.static.context_selection == "uniform" and "drawn_u" in arrays:
            self._drawn = (arrays["drawn_u"], arrays["drawn_theta"])
        if self.static.context_selection != "uniform":
            b_leaves, b_def = jax.tree.flatten(self._bandit)
            self._bandit = jax.tree.unflatten(
                b_def, [jnp.asarray(arrays[f"bandit_{i}"]) for i in range(len(b_leaves))]
            )
        self._u, self._theta = arrays["u"].copy(), arrays["theta"].copy()
        self._r, self._arms = arrays["r"].copy(), arrays["arms"].copy()
        self._asked, self._told = meta["asked"], meta["told"]
        return self
