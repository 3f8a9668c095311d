"""Benchmarks: pure single-instance reward functions behind the ``Env`` contract."""

from jcps.envs.base import Env

ENV_NAMES = ("rastrigin", "catapult", "arm")


def make(name: str, **kwargs) -> Env:
    """Build a benchmark by name (``rastrigin``, ``catapult``, ``arm``)."""
    if name == "rastrigin":
        from jcps.envs import rastrigin

        return rastrigin.make(**kwargs)
    if name == "catapult":
        from jcps.envs import catapult

        return catapult.make(**kwargs)
    if name == "arm":
        from jcps.envs import arm

        return arm.make(**kwargs)
    raise ValueError(f"unknown environment {name!r}; choose one of {ENV_NAMES}")


__all__ = ["ENV_NAMES", "Env", "make"]
