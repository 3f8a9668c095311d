"""A configuration's name: its method and its context selection, the two axes of a
sweep. A results file and a manifest entry name the pair ``<method>+<selection>``
(``creps+active``), or just ``<method>`` for uniform contexts (the paper's default),
so that files written before the two were separate axes still load. Labels come
from the registries (no JAX is imported).

Example:
    >>> split("creps+active"), join("acreps", "uniform")
    (('creps', 'active'), 'acreps')
    >>> label("acreps"), label("creps+active")
    ('aC-REPS', 'C-REPS + active context selection')
"""

from __future__ import annotations

from jcps import methods, selection

UNIFORM = "uniform"


def split(name: str) -> tuple[str, str]:
    """``<method>[+<selection>]`` -> (method, selection)."""
    method, _, chosen = name.partition("+")
    return method, chosen or UNIFORM


def join(method: str, chosen: str = UNIFORM) -> str:
    """(method, selection) -> the configuration's name (``creps``, ``creps+active``)."""
    return method if chosen == UNIFORM else f"{method}+{chosen}"


def label(name: str) -> str:
    """A configuration's label in figures and tables: the method's, and the
    selection's where it is not uniform."""
    method, chosen = split(name)
    base = methods.REGISTRY[method][1] if method in methods.REGISTRY else method
    if chosen != UNIFORM:
        return f"{base} + {selection.REGISTRY.get(chosen, (None, chosen))[1]}"
    return base
