"""aC-REPS, C-REPS and active context selection for tasks outside JAX: ask / tell.

The learner runs the batched engine's own steps (``runner.init``, ``sample_batch``,
``choose``, ``observe``, ``learn``): the same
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
    ...     metrics = learner.tell(catapult.shoot(s, theta))  # a dict after each update
    >>> learner.n_updates_done
    2

Errors (a wrong shape, a non-finite reward, a context outside the box, ``tell``
without ``ask``) raise ``ValueError`` before anything changes: the learner's
state is as it was, so one bad reading does not lose the run. ``save`` and
``Learner.load`` keep the whole state; a loaded learner continues bit for bit.
"""

from __future__ import annotations

import io
import json
import math
import numbers
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jcps import selection
from jcps.core import episodes, features, files, policy, pubsve
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema
from jcps.envs.base import check_contexts

FORMAT = "jcps-learner-2"  # 2: the grouped state of the runner's redesign (issue 17)


def _vector(name: str, value, n: int | None = None) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = a[None]
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        want = f"[{n}]" if n is not None else "a 1-D array"
        raise ValueError(f"{name} must have shape {want}, got {np.shape(value)}")
    if a.shape[0] == 0:
        raise ValueError(f"{name} is empty: the box needs at least one dimension")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def _one_context(low: np.ndarray, high: np.ndarray, context) -> np.ndarray:
    """One raw context [M], checked against the box; more rows are an error."""
    s = check_contexts("user task", low, high, context)
    if s.shape[0] != 1:
        raise ValueError(f"one context at a time: got {s.shape[0]} rows {s.tolist()}")
    return s[0]


def _boxes(context_low, context_high, param_low, param_high, initial_mean):
    """The boxes and the initial mean as checked float vectors."""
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
    return c_lo, c_hi, a_lo, a_hi, mean0


def _check_length(update_every, max_episodes) -> None:
    for name, v in (("update_every", update_every), ("max_episodes", max_episodes)):
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if max_episodes % update_every:
        raise ValueError(
            f"max_episodes = {max_episodes} is not a multiple of update_every = "
            f"{update_every}: the learner updates after every {update_every} episodes"
        )


class Learner:
    """An ask/tell learner over a context box and a parameter box.

    Args:
        context_low, context_high: the context box [M]; contexts outside it are
            refused.
        param_low, param_high: the parameter box [N]; sampled parameters are
            clipped to it.
        initial_mean: the initial policy mean [N] (e.g. a demonstration's DMP
            weights).
        method: a name of ``jcps.methods.REGISTRY``: "creps", "acreps", "ccmaes",
            "accmaes" or "accmaes_draw".
        context_selection: "uniform" (contexts drawn from the box, or given by the
            user in ``ask``), "active" (the discounted-UCB bandit over
            ``n_training_contexts`` grid contexts), "round_robin" or "continuous"
            (anywhere in the box, by a discounted kernel model of the progress).
        features: "constant", "linear", "affine", "quadratic", "cubic" or "nystroem".
        update_every: episodes between two policy updates.
        max_episodes: the run's length (sizes the history buffers).
        seed: the run's random seed (as ``runner.make_run``'s key).
        hyper: a ``schema.Hyper`` or a dict of flat names (``epsilon``, ``sigma0``,
            ``tau``, ``H``, ``svr_C``, …, as in experiment files).
        algorithm: flat settings of ``schema.make_static`` (``n_samples_per_update``,
            ``dual_iters``, ``pubsve_capacity``, …).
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
        hyper: schema.Hyper | dict | None = None,
        algorithm: dict | None = None,
        feature_options: dict | None = None,
    ):
        c_lo, c_hi, a_lo, a_hi, mean0 = _boxes(
            context_low, context_high, param_low, param_high, initial_mean
        )
        _check_length(update_every, max_episodes)
        hyper = hyper or {}
        flat = schema.flat_hyper(hyper) if isinstance(hyper, schema.Hyper) else dict(hyper)
        hyper = schema.make_hyper(**{k: float(v) for k, v in flat.items()})
        schema.check_hyper(hyper)
        feature_options = dict(feature_options or {})
        spec = FeatureSpec(features, len(c_lo), **feature_options)
        algorithm = dict(algorithm or {})
        static = schema.make_static(
            spec,
            n_updates=runner.n_updates_for(max_episodes, update_every),
            update_every=update_every,
            method=method,
            context_selection=context_selection,
            # PUBSVE as the sweeps run it (the Pallas kernel on GPUs) unless the user names
            # one; not stored in ``config``, so a learner saved on a GPU loads on a CPU.
            **({"pubsve_impl": pubsve.default_impl(jax.default_backend())} | algorithm),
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
            hyper=schema.flat_hyper(hyper),
            algorithm=algorithm,
            feature_options=feature_options,
        )
        self.static, self.hyper = static, hyper
        self._batched = selection.get(context_selection).BATCHED  # uniform: a batch at once
        self._box = (c_lo, c_hi)
        dtype = jnp.result_type(float)
        self._task = episodes.Task(
            *(jnp.asarray(x, dtype) for x in (c_lo, c_hi, a_lo, a_hi, mean0))
        )
        self._sample_batch = jax.jit(partial(runner.sample_batch, static, self._task))
        self._choose = jax.jit(partial(runner.choose, static, self._task))
        self._observe = jax.jit(partial(runner.observe, static))
        self._learn = jax.jit(partial(runner.learn, static, self._task))
        self._sample_at = jax.jit(self._sample_for_context)
        # jitted: run op by op, mean() took ~1 ms a call on the CPU (0.06 ms jitted)
        self._mean_at = jax.jit(self._mean_for_context)
        state, keys = jax.jit(partial(runner.init, static, self._task))(hyper, jax.random.key(seed))
        self._state = state
        self._update_keys = keys
        self._i = 0  # updates done
        self._new_batch()

    # ----------------------------------------------------------------- internals
    def _mean_for_context(self, state, u):
        phi = features.apply(self.static.features, state.feature_params, u)
        lo, hi = self._task.action_low, self._task.action_high
        return policy.mean(state.method.policy, phi, lo, hi)

    def _sample_for_context(self, state, u, key):
        phi = features.apply(self.static.features, state.feature_params, u)
        task = self._task
        return policy.sample(key, state.method.policy, phi, task.action_low, task.action_high)

    def _new_batch(self):
        self.__dict__.update(self._next_batch(self._state, self._i))

    def _next_batch(self, state, i) -> dict:
        """The attributes of a fresh batch after ``i`` updates (assigned at once by the
        caller, so that an interrupt leaves either the old batch or the new one)."""
        ue = self.static.update_every
        M, N = self._task.context_low.shape[0], self._task.action_low.shape[0]
        dtype = np.dtype(jnp.result_type(float))
        new = dict(
            _u=np.zeros((ue, M), dtype),
            _theta=np.zeros((ue, N), dtype),
            _r=np.zeros(ue, dtype),
            _arms=np.zeros(ue, np.int32),
            _asked=0,
            _told=0,
            _selection=state.selection,
            _drawn=None,
        )
        if i < self.static.n_updates:
            key = self._update_keys[i]
            if self._batched:
                u, theta, new["_key_select"] = self._sample_batch(state, key)
                new["_drawn"] = (np.asarray(u), np.asarray(theta))
            else:
                key_episodes, new["_key_select"] = jax.random.split(key)
                new["_episode_keys"] = jax.random.split(key_episodes, ue)
        return new

    def _raw(self, u):
        lo, hi = self._box
        return lo + u * (hi - lo)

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
        return policy.PolicyState(*(np.asarray(a) for a in self._state.method.policy))

    def mean(self, context) -> np.ndarray:
        """The deterministic policy's parameters W φ(s) for one raw context."""
        s = _one_context(*self._box, context)
        u = jnp.asarray((s - self._box[0]) / (self._box[1] - self._box[0]), jnp.result_type(float))
        return np.asarray(self._mean_at(self._state, u))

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
        if not self._batched:
            if context is not None:
                raise ValueError(
                    f"context_selection={self.static.context_selection!r} chooses the "
                    "contexts; pass no context to ask()"
                )
            if self._asked > self._told:
                raise ValueError("the bandit needs the last episode's reward: tell() first")
            arm, u, theta = self._choose(
                self.hyper, self._state, self._selection, self._episode_keys[j]
            )
            self._arms[j] = int(arm)
            u, theta = np.asarray(u), np.asarray(theta)
        elif context is None:
            u, theta = self._drawn[0][j], self._drawn[1][j]
        else:
            s = _one_context(*self._box, context)
            dtype = jnp.result_type(float)
            u = np.asarray((s - self._box[0]) / (self._box[1] - self._box[0]), dtype)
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
        r = _reward_value(reward, self._r.dtype)
        j = self._told
        if context is not None:
            s = _one_context(*self._box, context)
            if not np.allclose(s, self._raw(self._u[j].astype(float)), rtol=1e-6, atol=1e-9):
                raise ValueError(
                    f"tell() got context {s.tolist()} but the episode was asked for "
                    f"{self._raw(self._u[j].astype(float)).tolist()}"
                )
        # A transaction: everything is computed first and assigned at the end, so an
        # exception (Ctrl-C, out of memory) in the update leaves the learner as it was.
        bandit = self._selection
        if not self._batched:
            bandit, _ = self._observe(
                self.hyper,
                self._state,
                bandit,
                jnp.int32(self._arms[j]),
                jnp.asarray(self._u[j]),
                jnp.asarray(r, self._r.dtype),
            )
        r_batch = self._r.copy()
        r_batch[j] = r
        if j + 1 < self.static.update_every:
            self.__dict__.update(_r=r_batch, _told=j + 1, _selection=bandit)
            return None
        state, metrics = self._learn(
            self.hyper,
            self._state,
            jnp.asarray(self._u),
            jnp.asarray(self._theta),
            jnp.asarray(r_batch),
            bandit,
            self._key_select,
        )
        metrics = {
            k: np.asarray(v).item() for k, v in runner.flat_metrics(metrics).items()
        }  # waits for it
        jax.block_until_ready(state)
        nxt = self._next_batch(state, self._i + 1)
        self.__dict__.update(_state=state, _i=self._i + 1, **nxt)
        return metrics

    # -------------------------------------------------------------- save / load
    def _arrays(self) -> dict[str, np.ndarray]:
        leaves = jax.tree.leaves(self._state)
        out = {f"state_{i}": np.asarray(x) for i, x in enumerate(leaves)}
        out["update_keys"] = np.asarray(jax.random.key_data(self._update_keys))
        if self._batched and self._drawn is not None:
            out["drawn_u"], out["drawn_theta"] = self._drawn
        if not self._batched:
            for i, x in enumerate(jax.tree.leaves(self._selection)):
                out[f"selection_{i}"] = np.asarray(x)
        out |= dict(u=self._u, theta=self._theta, r=self._r, arms=self._arms)
        return out

    def save(self, path: str | Path) -> Path:
        """Write the whole state to ``path`` (.npz), atomically."""
        path = Path(path)
        arrays = self._arrays()
        meta = dict(
            format=FORMAT, config=self.config, i=self._i, asked=self._asked, told=self._told
        )
        buf = io.BytesIO()
        np.savez(buf, meta=np.asarray(json.dumps(meta)), **arrays)
        files.atomic_write_bytes(path, buf.getvalue())  # a kill leaves no *.npz behind
        return path

    @classmethod
    def load(cls, path: str | Path) -> Learner:
        """A learner that continues exactly where the saved one stopped."""
        try:
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as f:
                meta = json.loads(str(f["meta"]))
                arrays = {k: f[k] for k in f.files if k != "meta"}
        except FileNotFoundError:
            raise
        except Exception as err:  # truncated, not a zip, no meta: one clear error
            raise ValueError(f"{path} is not a readable jcps learner file: {err!r}") from None
        if isinstance(meta, dict) and meta.get("format") == "jcps-learner-1":
            raise ValueError(
                f"{path} was saved by jcps before the runner's redesign (format "
                "jcps-learner-1), whose state this version cannot continue bit for bit; "
                "start a new Learner with the file's meta['config'] settings"
            )
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError(f"{path}: not a jcps learner file ({meta!r:.80})")
        # The policy and the batch must be finite (the bandit's "no reward yet" is NaN).
        bad = [k for k in ("u", "theta", "r") if not np.all(np.isfinite(arrays.get(k, 0.0)))]
        if bad:
            raise ValueError(f"{path}: non-finite values in {bad}: the file was altered")
        try:
            ue = meta["config"]["update_every"]
            # files saved before max_episodes had to be a multiple were rounded up
            meta["config"]["max_episodes"] = -(-meta["config"]["max_episodes"] // ue) * ue
            counters_ok = 0 <= meta["told"] <= meta["asked"] <= ue and meta["i"] >= 0
        except (KeyError, TypeError) as err:
            raise ValueError(f"{path}: the file's settings are incomplete ({err!r})") from None
        if not counters_ok:
            raise ValueError(
                f"{path}: inconsistent counters (asked {meta['asked']}, told {meta['told']}, "
                f"updates {meta['i']}, update_every {ue})"
            )
        self = cls(**meta["config"])
        leaves, treedef = jax.tree.flatten(self._state)
        self._state = jax.tree.unflatten(
            treedef, [jnp.asarray(arrays[f"state_{i}"]) for i in range(len(leaves))]
        )
        if not all(np.all(np.isfinite(np.asarray(x))) for x in self._state.method.policy):
            raise ValueError(f"{path}: the policy (W, Σ) is not finite: the file was altered")
        self._update_keys = jax.random.wrap_key_data(jnp.asarray(arrays["update_keys"]))
        self._i = meta["i"]
        self._new_batch()  # the batch's keys; then the saved episodes of the batch
        if self._batched and "drawn_u" in arrays:
            self._drawn = (arrays["drawn_u"], arrays["drawn_theta"])
        if not self._batched:
            b_leaves, b_def = jax.tree.flatten(self._selection)
            self._selection = jax.tree.unflatten(
                b_def, [jnp.asarray(arrays[f"selection_{i}"]) for i in range(len(b_leaves))]
            )
        self._u, self._theta = arrays["u"].copy(), arrays["theta"].copy()
        self._r, self._arms = arrays["r"].copy(), arrays["arms"].copy()
        self._asked, self._told = meta["asked"], meta["told"]
        return self


def _reward_value(reward, dtype) -> float:
    """One finite real number that ``dtype`` can hold, or a ValueError naming it."""
    if isinstance(reward, numbers.Real) and not isinstance(reward, bool):
        reward = float(reward)  # Fraction, Decimal-free reals, NumPy scalars
    try:
        r = np.asarray(reward)
    except Exception:
        raise ValueError(f"a reward must be a real number, got {reward!r}") from None
    if r.dtype.kind not in "iuf":  # "1.5", True, None, complex: not a reward
        raise ValueError(
            f"a reward must be a real number, got {reward!r} ({type(reward).__name__})"
        )
    if r.shape not in ((), (1,)):
        raise ValueError(f"a reward must be one number, got shape {r.shape}")
    r = float(r.reshape(()))
    if not math.isfinite(r):
        raise ValueError(f"reward {r} is not finite; the learner's state is unchanged")
    # The solvers scale by a power of two near max |r| and need head room above it
    # (measured: float32 rewards of 1e38 solve, 2e38 gives NaN weights).
    limit = float(np.finfo(dtype).max) / 32
    if abs(r) > limit:
        raise ValueError(
            f"reward {r:g} is beyond the learner's {np.dtype(dtype).name} range (|r| ≤ "
            f"{limit:.3g}); rescale the rewards or enable float64"
        )
    return r
