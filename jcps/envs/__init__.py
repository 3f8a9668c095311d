"""Benchmarks: pure single-instance reward functions behind the ``Env`` contract.

An environment is one module with ``make(**kwargs) -> Env`` and
``dims(**kwargs) -> (context dims, action dims)`` (known without building it: no
simulator loads to validate an experiment file), and optionally
``switches(backend, **kwargs) -> dict``: the numerical choices it leaves to the
backend, resolved (the arm's simulator), which sweeps record and hash. A new
benchmark of jcps is one module plus one line in ``ENVS``.

A user's own task needs no registry: name its factory in the experiment file,
``env = "mypackage.tasks:make_task"`` (a module path, a colon and a function of that
module), with its keyword arguments in ``[env]``. The function returns an ``Env``
(``jcps.envs.base``); it is checked against the contract (``check_env``) with an
error that names what is wrong.

Example:
    >>> context_dims("jcps.envs.catapult:make")
    1
"""

import importlib
import inspect

import numpy as np

from jcps.envs.base import Env

ENVS = {
    "rastrigin": "jcps.envs.rastrigin",
    "catapult": "jcps.envs.catapult",
    "arm": "jcps.envs.arm",
}
ENV_NAMES = tuple(ENVS)


def is_factory_name(name: str) -> bool:
    """Whether ``name`` is a user's ``module.path:function`` rather than a benchmark."""
    return isinstance(name, str) and ":" in name


def factory(name: str):
    """The function that builds environment ``name``: a benchmark's ``make``, or the
    ``module:function`` a user named. Raises ValueError naming what is missing."""
    if not is_factory_name(name):
        return module(name).make
    path, _, attr = name.partition(":")
    if not path or not attr:
        raise ValueError(f"environment {name!r}: write it as 'package.module:function'")
    try:
        mod = importlib.import_module(path)
    except ImportError as err:
        raise ValueError(
            f"environment {name!r}: module {path!r} cannot be imported ({err}); "
            "is its package installed or on PYTHONPATH?"
        ) from None
    fn = getattr(mod, attr, None)
    if not callable(fn):
        raise ValueError(f"environment {name!r}: {path} has no function {attr!r}")
    return fn


def parameters(name: str) -> dict:
    """{keyword: default} of the environment's factory (its [env] table's schema);
    a factory that takes ``**kwargs`` accepts any key (``...`` as the default)."""
    out = {}
    for key, p in inspect.signature(factory(name)).parameters.items():
        if p.kind is p.VAR_KEYWORD:
            out["**"] = ...
        elif p.kind not in (p.VAR_POSITIONAL,):
            out[key] = p.default
    return out


def module(name: str):
    """The benchmark's module (imported on first use: the arm loads MuJoCo)."""
    if name not in ENVS:
        raise ValueError(
            f"unknown environment {name!r}; choose one of {ENV_NAMES}, or name your own "
            "as 'package.module:function'"
        )
    return importlib.import_module(ENVS[name])


def make(name: str, **kwargs) -> Env:
    """Build a benchmark by name (``rastrigin``, ``catapult``, ``arm``), or a user's
    environment by ``module:function``."""
    env = factory(name)(**kwargs)
    if is_factory_name(name):
        check_env(name, env)
    return env


# The Env fields that are arrays (checked, and hashed by ``digest``)
ARRAY_FIELDS = (
    "context_low",
    "context_high",
    "action_low",
    "action_high",
    "initial_mean",
    "test_contexts",
    "test_optimum",
)


def check_env(name: str, env) -> Env:
    """Raise ValueError unless ``env`` keeps the ``Env`` contract: an ``Env`` with
    1-D boxes of matching lengths (low < high), an initial mean of N values, test
    contexts [T, M] inside the box and their optimum [T], and a callable reward."""
    if not isinstance(env, Env):
        raise ValueError(
            f"environment {name!r} returned a {type(env).__name__}, not a jcps.envs.base.Env"
        )
    arrays = {}
    for field in ARRAY_FIELDS:
        value = np.asarray(getattr(env, field), dtype=float)
        if not np.all(np.isfinite(value)):
            raise ValueError(f"environment {name!r}: {field} has non-finite values")
        arrays[field] = value
    M, N = arrays["context_low"].shape, arrays["action_low"].shape
    for low, high in (("context_low", "context_high"), ("action_low", "action_high")):
        a, b = arrays[low], arrays[high]
        if a.ndim != 1 or a.shape != b.shape or a.size == 0:
            raise ValueError(
                f"environment {name!r}: {low} and {high} must be 1-D of one length, "
                f"got shapes {a.shape} and {b.shape}"
            )
        if np.any(a >= b):
            raise ValueError(f"environment {name!r}: {low} must lie below {high}")
    if arrays["initial_mean"].shape != N:
        raise ValueError(
            f"environment {name!r}: initial_mean has shape {arrays['initial_mean'].shape}, "
            f"the action box {N}"
        )
    test = arrays["test_contexts"]
    if test.ndim != 2 or test.shape[1:] != M or test.shape[0] == 0:
        raise ValueError(
            f"environment {name!r}: test_contexts must be [T, {M[0]}], got {test.shape}"
        )
    if arrays["test_optimum"].shape != test.shape[:1]:
        raise ValueError(
            f"environment {name!r}: test_optimum must have one value per test context "
            f"({test.shape[0]}), got shape {arrays['test_optimum'].shape}"
        )
    if not callable(env.reward_fn):
        raise ValueError(f"environment {name!r}: reward_fn is not callable")
    _check_reward(name, env.reward_fn, M[0], N[0])
    return env


def _check_reward(name: str, reward_fn, M: int, N: int) -> None:
    """``reward_fn(s [M], θ [N])`` must trace to one float, checked on abstract arrays
    (``jax.eval_shape``: nothing is computed)."""
    import jax
    import jax.numpy as jnp

    dtype = jnp.result_type(float)
    args = (jax.ShapeDtypeStruct((M,), dtype), jax.ShapeDtypeStruct((N,), dtype))
    try:
        out = jax.eval_shape(reward_fn, *args)
    except Exception as e:  # the user's code: any error it raises
        raise ValueError(
            f"environment {name!r}: reward_fn(s, theta) must be a JAX function of one "
            f"context [{M}] and one parameter vector [{N}] (it is traced and vmapped); "
            f"calling it on abstract arrays raised {type(e).__name__}: {e}"
        ) from e
    shape, kind = getattr(out, "shape", None), getattr(out, "dtype", None)
    if shape != () or kind is None or not jnp.issubdtype(kind, jnp.floating):
        got = f"{kind}{list(shape)}" if shape is not None else type(out).__name__
        raise ValueError(
            f"environment {name!r}: reward_fn(s [{M}], theta [{N}]) must return one "
            f"float (a scalar), got {got}"
        )


def digest(name: str, **kwargs) -> str:
    """What a user's environment computes, as a SHA-256 (16 hex digits): its arrays and
    its reward's traced program (``jax.make_jaxpr`` at JAX's default float: the equations
    and the constants it closes over). Part of the configuration hash of a sweep of a
    ``module:function`` environment, so that ``--resume`` recomputes a configuration
    after the task's code or data changed (a new JAX version may trace the same code
    otherwise and so recompute too)."""
    import hashlib

    import jax
    import jax.numpy as jnp

    env = make(name, **kwargs)
    h = hashlib.sha256()
    for field in ARRAY_FIELDS:
        value = np.ascontiguousarray(np.asarray(getattr(env, field), dtype=np.float64))
        h.update(f"{field}{value.shape}".encode() + value.tobytes())
    dtype = jnp.result_type(float)  # as the contract check traces it
    zeros = (jnp.zeros(env.n_context_dims, dtype), jnp.zeros(env.n_action_dims, dtype))
    closed = jax.make_jaxpr(env.reward_fn)(*zeros)
    h.update(str(closed.jaxpr).encode())
    for const in closed.consts:
        value = np.asarray(const)
        h.update(f"{value.dtype}{value.shape}".encode() + np.ascontiguousarray(value).tobytes())
    return h.hexdigest()[:16]


def dims(name: str, **kwargs) -> tuple[int, int]:
    """(M, N) of the environment: a benchmark's ``dims`` without building it; a
    user's environment is built once (and checked) to read them."""
    if is_factory_name(name):
        env = make(name, **kwargs)
        return env.n_context_dims, env.n_action_dims
    return tuple(int(d) for d in module(name).dims(**kwargs))


def context_dims(name: str, **kwargs) -> int:
    """The environment's context dimension M."""
    return int(dims(name, **kwargs)[0])


def switches(name: str, backend: str, **kwargs) -> dict:
    """The benchmark's backend-dependent choices for these arguments, resolved."""
    if is_factory_name(name):
        return {}
    resolve = getattr(module(name), "switches", None)
    return resolve(backend, **kwargs) if resolve else {}


__all__ = [
    "ENVS",
    "ENV_NAMES",
    "Env",
    "check_env",
    "context_dims",
    "digest",
    "dims",
    "factory",
    "is_factory_name",
    "make",
    "module",
    "parameters",
    "switches",
]
