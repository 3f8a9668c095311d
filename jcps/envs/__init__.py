"""Benchmarks: pure single-instance reward functions behind the ``Env`` contract."""

from jcps.envs.base import Env

ENV_NAMES = ("rastrigin", "catapult")


def make(name: str, **kwargs) -> Env:
    """Build a benchmark by name (``rastrigin``, ``catapult``)."""
    if name == "rastrigin":
        from jcps.envs import rastrigin

        return rastrigin.make(**kwargs)
    if name == "catapult":
        from jcps.envs import catapult

        return catapult.make(**kwargs)
    raise ValueError(f"unknown environment {name!r}; choose one of {ENV_NAMES}")


__all__ = ["ENV_NAMES", "Env", "make"]
