"""Benchmarks: pure single-instance reward functions behind the ``Env`` contract.

An environment is one module with ``make(**kwargs) -> Env`` and
``dims(**kwargs) -> (context dims, action dims)`` (known without building it: no
simulator loads to validate an experiment file), and optionally
``switches(backend, **kwargs) -> dict``: the numerical choices it leaves to the
backend, resolved (the arm's simulator), which sweeps record and hash. A new
environment is one module plus one line here.
"""

import importlib

from jcps.envs.base import Env

ENVS = {
    "rastrigin": "jcps.envs.rastrigin",
    "catapult": "jcps.envs.catapult",
    "arm": "jcps.envs.arm",
}
ENV_NAMES = tuple(ENVS)


def module(name: str):
    """The environment's module (imported on first use: the arm loads MuJoCo)."""
    if name not in ENVS:
        raise ValueError(f"unknown environment {name!r}; choose one of {ENV_NAMES}")
    return importlib.import_module(ENVS[name])


def make(name: str, **kwargs) -> Env:
    """Build a benchmark by name (``rastrigin``, ``catapult``, ``arm``)."""
    return module(name).make(**kwargs)


def context_dims(name: str, **kwargs) -> int:
    """The benchmark's context dimension M, without building it."""
    return int(module(name).dims(**kwargs)[0])


def switches(name: str, backend: str, **kwargs) -> dict:
    """The benchmark's backend-dependent choices for these arguments, resolved."""
    resolve = getattr(module(name), "switches", None)
    return resolve(backend, **kwargs) if resolve else {}


__all__ = ["ENVS", "ENV_NAMES", "Env", "context_dims", "make", "module", "switches"]
