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

Every constructor argument is checked before anything is allocated or compiled: a
wrong type, value or size raises ``ValueError`` naming the argument and the value,
and sizes whose arrays would not fit the machine's memory (``planned_memory``) are
refused with the estimate in bytes. Errors of use (a wrong shape, a non-finite
reward, a context outside the box, ``tell`` without ``ask``) raise ``ValueError``
before anything changes: the learner's state is as it was, so one bad reading does
not lose the run. ``save`` and ``Learner.load`` keep the whole state; a loaded
learner continues bit for bit, and ``load`` refuses, with a ``ValueError`` naming
the file and what is wrong, a file whose keys, arrays (shape, dtype, values) or
counters do not match its own configuration.
"""

from __future__ import annotations

import inspect
import io
import json
import math
import numbers
from collections.abc import Mapping
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jcps import methods, selection
from jcps.core import episodes, features, files, machine, policy, pubsve, svr
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema
from jcps.envs.base import check_contexts

FORMAT = "jcps-learner-2"  # 2: the grouped state of the runner's redesign (issue 17)
META_KEYS = ("format", "config", "i", "asked", "told")  # what ``save`` writes beside the arrays
# Counts and indices are int32 inside a run (``History.n``, the reservoir's rows).
INT32_MAX = 2**31 - 1
# Seeds: below 2**32, where JAX's keys are the same with and without x64 (in float32
# mode 2**32 gives seed 0's key and -1 seed 2**32 − 1's: two seeds, one run).
SEED_LIMIT = 2**32
# A polynomial map is traced term by term (F monomials of M factors): measured 0.5 ms a
# term to compile one function (quadratic on 40-D contexts, F·M = 34,440: 18 s), and
# the learner compiles six; above this, Nyström features are the only practical map.
MAX_FEATURE_TERMS = 100_000
FALLBACK_MEMORY = 64 * 2**30  # bytes, where the machine does not say what it has


def _bad(name: str, want: str, value) -> ValueError:
    return ValueError(f"{name} must be {want}, got {value!r:.100}")


def _integer(name: str, value, low: int = 1, high: int = INT32_MAX) -> int:
    """``value`` as an int in [low, high]: NumPy integers are integers; bools and floats
    (even 20.0) are not."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        if low <= int(value) <= high:
            return int(value)
    raise _bad(name, f"an integer in [{low}, {high}]", value)


def _real(name: str, value) -> float:
    """``value`` as a float: a real number (NumPy scalars and 0-d arrays included), not a
    string, a bool or None. Finiteness and ranges are the caller's."""
    try:
        a = np.asarray(value)
    except Exception:
        raise _bad(name, "a real number", value) from None
    if a.shape != () or a.dtype.kind not in "iuf":
        raise _bad(name, "a real number", value)
    return float(a)


def _choice(name: str, value, choices) -> str:
    if not isinstance(value, str) or value not in choices:
        raise _bad(name, f"one of {tuple(choices)}", value)
    return value


def _vector(name: str, value, n: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(value)
    except Exception:  # ragged lists
        raise _bad(name, "a vector of real numbers", value) from None
    if a.dtype.kind not in "iuf":  # strings, None, bools, objects
        raise _bad(name, "a vector of real numbers", value)
    a = a.astype(float)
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


def _lengths(update_every, max_episodes, seed) -> tuple[int, int, int]:
    ue = _integer("update_every", update_every)
    n = _integer("max_episodes", max_episodes)
    if n % ue:
        raise ValueError(
            f"max_episodes = {n} is not a multiple of update_every = {ue}: the learner "
            f"updates after every {ue} episodes"
        )
    return ue, n, _integer("seed", seed, 0, SEED_LIMIT - 1)


def _hyper(hyper) -> schema.Hyper:
    """``hyper`` (None, a dict of flat names or a ``schema.Hyper``) checked: known names,
    real values in their ranges."""
    if hyper is None:
        flat = {}
    elif isinstance(hyper, schema.Hyper):
        flat = schema.flat_hyper(hyper)
    elif isinstance(hyper, Mapping):
        flat = dict(hyper)
    else:
        raise _bad("hyper", "a dict of flat names (epsilon, sigma0, ...) or a schema.Hyper", hyper)
    names = schema.flat_hyper_names()
    unknown = [k for k in flat if k not in names]
    if unknown:
        raise ValueError(f"hyper: unknown hyperparameter(s) {unknown}; known: {sorted(names)}")
    out = schema.make_hyper(**{k: _real(f"hyper {k}", v) for k, v in flat.items()})
    schema.check_hyper(out)
    return out


def _algorithm(algorithm) -> dict:
    """``algorithm``'s flat settings with their types checked (as Python values, so the
    configuration is JSON); their ranges are the settings' own checks (``make_static``)."""
    if algorithm is None:
        return {}
    if not isinstance(algorithm, Mapping):
        raise _bad("algorithm", "a dict of flat settings (n_samples_per_update, ...)", algorithm)
    types = schema.settings_types()
    unknown = [k for k in algorithm if k not in types]
    if unknown:
        raise ValueError(f"algorithm: unknown setting(s) {unknown}; known: {sorted(types)}")
    out = {}
    for k, v in algorithm.items():
        name = f"algorithm {k}"
        if types[k] is int:  # the ranges differ (svr_landmarks = -1: automatic)
            if not isinstance(v, numbers.Integral) or isinstance(v, bool):
                raise _bad(name, "an integer", v)
            if abs(int(v)) > INT32_MAX:
                raise _bad(name, f"an integer of at most {INT32_MAX} (int32 in the run)", v)
            out[k] = int(v)
        elif types[k] is float:
            out[k] = _real(name, v)
        elif isinstance(v, str):
            out[k] = v
        else:
            raise _bad(name, "a string", v)
    return out


def _feature_spec(name: str, options, n_context_dims: int) -> tuple[FeatureSpec, dict]:
    """The feature map and its checked options (``n_components``, ``gamma``: Nyström's)."""
    name = _choice("features", name, features.FEATURE_NAMES)
    if options is None:
        options = {}
    if not isinstance(options, Mapping):
        raise _bad("feature_options", "a dict with n_components and gamma", options)
    unknown = [k for k in options if k not in ("n_components", "gamma")]
    if unknown:
        raise ValueError(
            f"feature_options: unknown option(s) {unknown}; known: ['n_components', 'gamma']"
        )
    if options and name != "nystroem":
        raise ValueError(
            f"feature_options {dict(options)} are the nystroem features' options; "
            f"features={name!r} takes none"
        )
    out = {}
    if "n_components" in options:
        out["n_components"] = _integer("feature_options n_components", options["n_components"])
    if "gamma" in options:
        gamma = _real("feature_options gamma", options["gamma"])
        if not 0 < gamma < math.inf:
            raise _bad("feature_options gamma", "a finite number > 0", options["gamma"])
        out["gamma"] = gamma
    return FeatureSpec(name, n_context_dims, **out), out


def n_features(spec: FeatureSpec) -> int:
    """F, counted without listing the monomials (comb(M + d, d) of degree ≤ d)."""
    if spec.name == "nystroem":
        return spec.n_components + 1
    degree = features._DEGREE[spec.name]
    return math.comb(spec.n_context_dims + degree, degree)


def _grid_points(n_points: int, n_dims: int) -> int:
    """The size of ``kernels.box_grid(n_points, n_dims)`` (at least 2 per axis)."""
    return max(2, round(n_points ** (1.0 / n_dims))) ** n_dims


def planned_memory(static, n_context_dims: int, n_param_dims: int, itemsize: int) -> dict:
    """A rough estimate of the largest arrays a learner of these sizes holds or builds
    in one update: {what, with its sizes: bytes}. A lower bound (XLA's temporaries come
    on top), computed from the sizes alone, so that what cannot fit is refused before
    anything is allocated or compiled.

    Args:
        static: the run's ``Static`` (``schema.make_static``).
        n_context_dims, n_param_dims: M and N, the boxes' dimensions.
        itemsize: bytes of the run's float (4 or 8).
    """
    M, N, F = n_context_dims, n_param_dims, n_features(static.features)
    cap, ue, n_set = static.history_capacity, static.update_every, static.n_samples_per_update
    floats = {
        f"history: {cap} episodes (max_episodes or n_samples_per_update) × (M + N + 1) = "
        f"{M + N + 1}": cap * (M + N + 1),
        f"policy: W and Σ, N = {N} × (F + N), F = {F}": N * (F + N),
        f"the weighted fit's F × F = {F}²": F * F,
        f"batch: update_every = {ue} × (M + N + F)": ue * (M + N + F),
        f"training set: n_samples_per_update = {n_set} × (F + N)": n_set * (F + N),
    }
    if static.features.name == "nystroem":
        C = static.features.n_components
        floats[f"Nyström features: n_components = {C}, C² + C × M"] = C * C + C * M
    if "svr" in static.uses:
        S, L = min(static.svr.max_samples, cap), static.svr.landmarks
        if L == 0:
            floats[f"SVR: the exact kernel, svr_max_samples² = {S}²"] = S * S
        else:
            L = _grid_points(L if L > 0 else svr.default_landmarks(M), M)
            floats[f"SVR: {S} samples × {L} landmarks, and L²"] = S * L + L * L + 1024 * L
    if static.needs_upper:
        P = static.pubsve.capacity + ue
        floats[f"PUBSVE: (pubsve_capacity + update_every)² = {P}²"] = P * P + P * M
    if "continuous" in static.uses:
        C, L = static.continuous.candidates, static.continuous.memory
        floats[f"continuous: candidates × memory = {C} × {L}"] = C * L + (C + L) * M
    elif "bandit" in static.uses:
        K = _grid_points(static.bandit.n_training_contexts, M)
        floats[f"bandit: {K} training contexts × (M + 4)"] = K * (M + 4)
    out = {k: v * itemsize for k, v in floats.items()}
    out[f"keys: {static.n_updates} updates × 8"] = static.n_updates * 8
    return out


def available_memory() -> tuple[int, str]:
    """The bytes a learner's arrays may take, and where that number comes from: the
    accelerator's free memory where JAX reports it; else the host's available memory
    (``jcps.core.machine.host_memory``: JCPS_MEMORY_BYTES, MemAvailable, free pages);
    else a generous fixed cap."""
    stats = jax.devices()[0].memory_stats()
    if stats and "bytes_limit" in stats:
        return stats["bytes_limit"] - stats.get("bytes_in_use", 0), "free accelerator memory"
    free, how = machine.host_memory()
    if free is None:
        return FALLBACK_MEMORY, "a fixed cap (the machine does not say)"
    return free, how


def _check_sizes(static, n_context_dims: int, n_param_dims: int) -> None:
    """Refuse sizes that cannot be traced or held, before anything is compiled."""
    spec, M = static.features, n_context_dims
    if spec.name != "nystroem" and n_features(spec) * M > MAX_FEATURE_TERMS:
        raise ValueError(
            f"features={spec.name!r} on {M}-D contexts has F = {n_features(spec)} monomials: "
            f"F × M = {n_features(spec) * M} terms to trace, above {MAX_FEATURE_TERMS}; "
            "use features='nystroem'"
        )
    plan = planned_memory(static, M, n_param_dims, np.dtype(jnp.result_type(float)).itemsize)
    total = sum(plan.values())
    available, source = available_memory()
    if total > available:
        largest = sorted(plan.items(), key=lambda kv: -kv[1])[:3]
        raise ValueError(
            f"the learner's arrays would need about {total:,} bytes, more than the "
            f"{available:,} bytes available ({source}); the largest: "
            + "; ".join(f"{what}: {n:,} bytes" for what, n in largest)
        )


def _arguments(a: dict) -> tuple:
    """The constructor's arguments checked (every misuse a ValueError naming the
    argument and its value), before anything is allocated or compiled: the boxes, the
    ``Static``, the ``Hyper`` and the configuration that ``save`` stores."""
    boxes = _boxes(*(a[k] for k in ("context_low", "context_high", "param_low")),
                   a["param_high"], a["initial_mean"])  # fmt: skip
    method = _choice("method", a["method"], methods.REGISTRY)
    context_selection = _choice("context_selection", a["context_selection"], selection.REGISTRY)
    update_every, max_episodes, seed = _lengths(a["update_every"], a["max_episodes"], a["seed"])
    hyper = _hyper(a["hyper"])
    spec, feature_options = _feature_spec(a["features"], a["feature_options"], len(boxes[0]))
    algorithm = _algorithm(a["algorithm"])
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
    _check_sizes(static, len(boxes[0]), len(boxes[2]))
    config = dict(
        zip(("context_low", "context_high", "param_low", "param_high", "initial_mean"),
            (b.tolist() for b in boxes), strict=True),
        method=method, context_selection=context_selection, features=spec.name,
        update_every=update_every, max_episodes=max_episodes, seed=seed,
        hyper=schema.flat_hyper(hyper), algorithm=algorithm, feature_options=feature_options,
    )  # fmt: skip
    return boxes, static, hyper, config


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
        update_every: episodes between two policy updates (an integer, NumPy's too).
        max_episodes: the run's length (sizes the history buffers); a multiple of
            ``update_every``.
        seed: the run's random seed (as ``runner.make_run``'s key), in [0, 2**32).
        hyper: a ``schema.Hyper`` or a dict of flat names (``epsilon``, ``sigma0``,
            ``tau``, ``H``, ``svr_C``, …, as in experiment files).
        algorithm: flat settings of ``schema.make_static`` (``n_samples_per_update``,
            ``dual_iters``, ``pubsve_capacity``, …).
        feature_options: ``n_components`` and ``gamma`` of the Nyström features.
        callback: called as ``callback(update, metrics)`` after every policy update
            (``update`` counts from 1; ``metrics`` is what ``tell`` returns: η, KL,
            the effective sample size, the trace of Σ, ...), once the update is
            done: a live view of learning (plot it, log it, stop the robot). Not
            saved with the learner; ``Learner.load(path, callback=...)`` sets it again.

    Raises:
        ValueError: naming the argument and its value, before anything is allocated
            or compiled; for sizes whose arrays would not fit (``planned_memory``
            against ``available_memory``), with the estimate in bytes.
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
        callback=None,
    ):
        if callback is not None and not callable(callback):
            raise ValueError(f"callback must be callable or None, got {callback!r}")
        self.callback = callback
        boxes, static, hyper, self.config = _arguments(
            dict(
                context_low=context_low,
                context_high=context_high,
                param_low=param_low,
                param_high=param_high,
                initial_mean=initial_mean,
                method=method,
                context_selection=context_selection,
                features=features,
                update_every=update_every,
                max_episodes=max_episodes,
                seed=seed,
                hyper=hyper,
                algorithm=algorithm,
                feature_options=feature_options,
            )
        )
        self.static, self.hyper = static, hyper
        self._batched = selection.get(static.context_selection).BATCHED  # uniform: a batch
        self._box = boxes[:2]
        dtype = jnp.result_type(float)
        self._task = episodes.Task(*(jnp.asarray(x, dtype) for x in boxes))
        self._sample_batch = jax.jit(partial(runner.sample_batch, static, self._task))
        self._choose = jax.jit(partial(runner.choose, static, self._task))
        self._observe = jax.jit(partial(runner.observe, static))
        self._learn = jax.jit(partial(runner.learn, static, self._task))
        self._sample_at = jax.jit(self._sample_for_context)
        # jitted: run op by op, mean() took ~1 ms a call on the CPU (0.06 ms jitted)
        self._mean_at = jax.jit(self._mean_for_context)
        key = jax.random.key(self.config["seed"])
        state, keys = jax.jit(partial(runner.init, static, self._task))(hyper, key)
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
        if self.callback is not None:  # after the update is done: it cannot undo it
            self.callback(self._i, dict(metrics))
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
    def load(cls, path: str | Path, callback=None) -> Learner:
        """A learner that continues exactly where the saved one stopped.

        The file must be exactly what ``save`` writes for its own configuration: the
        keys of its meta and configuration, the constructor's checks of every setting,
        the counters (integers, consistent with each other, ``update_every`` and
        ``max_episodes``), every array's presence, shape and dtype (as a learner of
        that configuration has them), and their values (a finite policy and batch,
        contexts in [0, 1], parameters in the box, ``i · update_every`` episodes in
        the history). Anything else raises ``ValueError`` naming the file and what is
        wrong; nothing is half loaded.
        """
        meta, arrays = _read(path)
        config = _config_of(path, meta, inspect.signature(cls.__init__))
        try:
            static = _arguments(config)[1]  # the checks alone: nothing compiled yet
        except ValueError as err:
            raise ValueError(f"{path}: its configuration is refused: {err}") from None
        batched = selection.get(static.context_selection).BATCHED
        i, asked, told = _counters(path, meta, static, batched)
        self = cls(**config, callback=callback)
        want = {k: (v.shape, v.dtype) for k, v in self._arrays().items()}
        if self._batched and i >= self.static.n_updates:  # no batch after the last update
            del want["drawn_u"], want["drawn_theta"]
        _check_arrays(path, arrays, want)
        _check_batch(path, arrays, asked, told, self._task)
        leaves, treedef = jax.tree.flatten(self._state)
        state = jax.tree.unflatten(
            treedef, [jnp.asarray(arrays[f"state_{j}"]) for j in range(len(leaves))]
        )
        if not all(np.all(np.isfinite(np.asarray(x))) for x in state.method.policy):
            raise ValueError(f"{path}: the policy (W, Σ) is not finite: the file was altered")
        stored = int(state.history.n)
        if stored != i * self.static.update_every:
            raise ValueError(
                f"{path}: the history holds {stored} episodes but the counters say "
                f"{i} updates of {self.static.update_every}: the file was altered"
            )
        self._state = state
        self._update_keys = jax.random.wrap_key_data(jnp.asarray(arrays["update_keys"]))
        self._i = i
        self._new_batch()  # the batch's keys; then the saved episodes of the batch
        if "drawn_u" in arrays:
            self._drawn = (arrays["drawn_u"], arrays["drawn_theta"])
        if not self._batched:
            b_leaves, b_def = jax.tree.flatten(self._selection)
            self._selection = jax.tree.unflatten(
                b_def, [jnp.asarray(arrays[f"selection_{j}"]) for j in range(len(b_leaves))]
            )
        self._u, self._theta = arrays["u"].copy(), arrays["theta"].copy()
        self._r, self._arms = arrays["r"].copy(), arrays["arms"].copy()
        self._asked, self._told = asked, told
        return self


def _read(path) -> tuple[dict, dict[str, np.ndarray]]:
    """The file's meta and arrays, or a ValueError for an unreadable or foreign file."""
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
    return meta, arrays


def _keys_differ(path, what: str, have, want) -> None:
    """A ValueError naming the missing and the unexpected keys of ``what``, if any."""
    missing = [k for k in want if k not in have]
    extra = sorted(str(k) for k in have if k not in want)
    if missing or extra:
        raise ValueError(
            f"{path}: {what} lacks {missing} and has unexpected {extra}; "
            f"Learner.save writes {sorted(want)}"
        )


def _config_of(path, meta: dict, signature: inspect.Signature) -> dict:
    """The file's configuration: the constructor's arguments, no more, no fewer."""
    _keys_differ(path, "the file's meta", meta, META_KEYS)
    config = meta["config"]
    if not isinstance(config, dict):
        raise ValueError(f"{path}: meta['config'] must be a dict, got {config!r:.80}")
    _keys_differ(
        path,
        "the configuration",
        config,
        [p for p in signature.parameters if p not in ("self", "callback")],
    )
    config = dict(config)
    ue, n = config["update_every"], config["max_episodes"]
    if all(isinstance(x, int) and not isinstance(x, bool) for x in (ue, n)) and ue >= 1:
        config["max_episodes"] = -(-n // ue) * ue  # files from before the multiple rule
    return config


def _counters(path, meta: dict, static, batched: bool) -> tuple[int, int, int]:
    """(updates done, episodes asked, episodes told), as ``save`` can have written them."""
    for k in ("i", "asked", "told"):
        if isinstance(meta[k], bool) or not isinstance(meta[k], int):
            raise ValueError(f"{path}: counter {k} = {meta[k]!r} is not an integer")
    i, asked, told = meta["i"], meta["asked"], meta["told"]
    ue, n = static.update_every, static.n_updates
    rules = [
        (0 <= i <= n, f"updates in [0, {n}] (max_episodes / update_every)"),
        (0 <= told <= asked <= ue, "0 <= told <= asked <= update_every"),
        (told < ue, "told < update_every (a full batch is learned at once)"),
        (i < n or asked == 0, "nothing asked after the last update"),
        (batched or asked <= told + 1, "the bandit asks one episode at a time"),
    ]
    broken = [text for ok, text in rules if not ok]
    if broken:
        raise ValueError(
            f"{path}: inconsistent counters (asked {asked}, told {told}, updates {i}, "
            f"update_every {ue}); need " + "; ".join(broken)
        )
    return i, asked, told


def _check_arrays(path, arrays: dict, want: dict) -> None:
    """Every array the configuration has, of its shape and dtype, and no other."""
    _keys_differ(path, "the file's arrays", arrays, want)
    for k, (shape, dtype) in want.items():
        a = arrays[k]
        if a.shape != shape or a.dtype != dtype:
            hint = ""
            if {a.dtype.name, np.dtype(dtype).name} == {"float32", "float64"}:
                hint = " (saved with and loaded without jax_enable_x64, or the reverse)"
            raise ValueError(
                f"{path}: array {k!r} is {a.dtype.name}{list(a.shape)} but this "
                f"configuration has {np.dtype(dtype).name}{list(shape)}{hint}"
            )


def _check_batch(path, arrays: dict, asked: int, told: int, task: episodes.Task) -> None:
    """The open batch as ``ask`` and ``tell`` leave it: finite, contexts in [0, 1],
    parameters in the box, and nothing beyond the counters."""
    bad = [k for k in ("u", "theta", "r", "drawn_u", "drawn_theta")
           if k in arrays and not np.all(np.isfinite(arrays[k]))]  # fmt: skip
    if bad:
        raise ValueError(f"{path}: non-finite values in {bad}: the file was altered")
    lo, hi = np.asarray(task.action_low), np.asarray(task.action_high)
    u, theta = arrays["u"], arrays["theta"]
    rules = [
        (np.all((u[:asked] >= 0) & (u[:asked] <= 1)), "contexts u in [0, 1]"),
        (np.all((theta[:asked] >= lo) & (theta[:asked] <= hi)), "parameters in the box"),
        (not np.any(u[asked:]) and not np.any(theta[asked:]), "u, θ 0 beyond asked"),
        (not np.any(arrays["arms"][asked:]), "arms 0 beyond asked"),
        (not np.any(arrays["r"][told:]), "rewards 0 beyond told"),
    ]
    if "drawn_u" in arrays:
        d = arrays["drawn_u"]
        rules.append((np.all((d >= 0) & (d <= 1)), "drawn contexts in [0, 1]"))
    broken = [text for ok, text in rules if not ok]
    if broken:
        raise ValueError(
            f"{path}: the open batch (asked {asked}, told {told}) breaks "
            + "; ".join(broken)
            + ": the file was altered"
        )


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
