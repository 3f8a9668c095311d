"""Benchmarks: pure single-instance reward functions behind the ``Env`` contract."""

from jcps.envs.base import Env

ENV_NAMES = ("rastrigin",)


def make(name: str, **kwargs) -> Env:
    """Build a benchmark by name (``rastrigin``)."""
    if name == "rastrigin":
        from jcps.envs import rastrigin

        return rastrigin.make(**kwargs)
    raise ValueError(f"unknown environment {name!r}; choose one of {ENV_NAMES}")


__all__ = ["ENV_NAMES", "Env", "make"]
