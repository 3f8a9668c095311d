"""How a component declares its parameters, and the two containers that carry them.

Every component module (a solver in ``jcps.core``, a method, a context selection)
owns its parameters, in the style of evosax's per-strategy ``Params``: it declares

- ``PARAMS = Params(group, hyper=..., settings=..., ...)``: its traced values (a
  NamedTuple with defaults: vmappable, one grid axis each), its static settings (a
  frozen dataclass with defaults that checks itself in ``__post_init__``), the range
  rule of every traced value, the prefixes of their flat names in experiment files,
  and, for a solver, its version and the settings its arrays depend on (both part
  of every stored configuration's hash);
- a method or selection also says which groups its runs read: ``USES`` (a tuple of
  group names, or a function of the ``Static``).

``jcps.engine.schema`` composes the declarations it finds in the registries into
``Hyper`` and ``Static`` below; nothing else lists a component's parameters.

Example:
    >>> from typing import NamedTuple
    >>> class MyHyper(NamedTuple):
    ...     beta: float = 0.5
    >>> p = Params("mine", hyper=MyHyper, hyper_prefix="mine_",
    ...            rules={"beta": (lambda v: v > 0, "> 0")})
    >>> p.flat_hyper()
    {'mine_beta': 'beta'}
    >>> h = Hyper({"mine": MyHyper()})
    >>> h.mine.beta
    0.5
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import jax
import numpy as np

Rule = tuple[Callable[[Any], Any], str]  # (a vectorised test of the value, its text)


@dataclass(frozen=True)
class Params:
    """One component's parameters.

    Args:
        group: its name on ``Hyper`` and ``Static`` (``hyper.pubsve``, ``static.pubsve``).
        hyper: a NamedTuple of traced scalars with defaults, or None.
        hyper_prefix: flat name of a traced value = prefix + field (``svr_C``).
        rules: {field of ``hyper``: (test, text)}: the range of each traced value,
            checked eagerly before anything compiles; every field needs one.
        settings: a frozen dataclass of static settings with defaults, or None.
        settings_prefix: flat name of a setting = prefix + field (``pubsve_capacity``).
        versioned: whether the declaring module's ``VERSION`` (a solver's version,
            bumped when a change alters its results) enters the hashes of the runs
            that use it, as ``{group: VERSION}``; read when a hash is computed.
        first_hashed_version: versions below it hash as nothing (the hashes from
            before the solver was versioned, which stored results still carry).
        numerics: the settings its arrays depend on beyond the experiment file's
            values (hashed as ``settings_prefix + name`` beside the version).
        check: ``check(static)`` raises ValueError for a run that uses this group
            with settings it cannot afford or use.
        labels: {flat name: label in tables and figures}, where not the name itself.
    """

    group: str
    hyper: type | None = None
    hyper_prefix: str = ""
    rules: Mapping[str, Rule] = field(default_factory=dict)
    settings: type | None = None
    settings_prefix: str = ""
    versioned: bool = False
    first_hashed_version: int = 1
    numerics: tuple[str, ...] = ()
    check: Callable[[Any], None] | None = None
    labels: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self):
        names = self.hyper._fields if self.hyper is not None else ()
        if set(self.rules) != set(names):
            raise ValueError(
                f"{self.group}: every traced value needs exactly one range rule; "
                f"values {sorted(names)}, rules {sorted(self.rules)}"
            )

    def flat_hyper(self) -> dict[str, str]:
        """{flat name: field} of the traced values."""
        names = self.hyper._fields if self.hyper is not None else ()
        return {self.hyper_prefix + n: n for n in names}

    def flat_settings(self) -> dict[str, str]:
        """{flat name: field} of the static settings."""
        names = [f.name for f in fields(self.settings)] if self.settings is not None else []
        return {self.settings_prefix + n: n for n in names}

    def numerics_of(self, version: int | None, settings) -> dict[str, Any]:
        """What a run's arrays depend on here: {group: version, prefixed setting: value}."""
        if not self.versioned or version is None or version < self.first_hashed_version:
            return {}
        return {self.group: version} | {
            self.settings_prefix + n: getattr(settings, n) for n in self.numerics
        }


@jax.tree_util.register_pytree_node_class
class Hyper:
    """Traced, vmappable hyperparameters: one NamedTuple per component group, read as
    attributes (``hyper.creps.epsilon``). A pytree whose leaves are the values, so
    ``jax.vmap`` maps over any of them (``jcps.engine.schema.make_hyper`` builds it)."""

    __slots__ = ("_groups",)

    def __init__(self, groups: Mapping[str, Any]):
        object.__setattr__(self, "_groups", dict(groups))

    def __getattr__(self, name):
        groups = object.__getattribute__(self, "_groups")
        if name in groups:
            return groups[name]
        raise AttributeError(f"Hyper has no group {name!r}; groups: {list(groups)}")

    def __setattr__(self, name, value):
        raise AttributeError("Hyper is immutable: use _replace")

    def __reduce__(self):  # pickled by its groups (a compile worker's inputs)
        return Hyper, (self._groups,)

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(self._groups)

    def _asdict(self) -> dict[str, Any]:
        return dict(self._groups)

    def _replace(self, **groups) -> Hyper:
        unknown = set(groups) - set(self._groups)
        if unknown:
            raise ValueError(f"Hyper has no group(s) {sorted(unknown)}")
        return Hyper(self._groups | groups)

    def tree_flatten(self):
        return tuple(self._groups.values()), tuple(self._groups)

    @classmethod
    def tree_unflatten(cls, names, children):
        return cls(dict(zip(names, children, strict=True)))

    def __repr__(self) -> str:
        return "Hyper(" + ", ".join(f"{k}={v!r}" for k, v in self._groups.items()) + ")"


@dataclass(frozen=True)
class Static:
    """Shapes, counts, names and numerical switches, closed over at trace time.

    ``jcps.engine.schema.make_static`` builds it from flat names, with every
    component's settings and checks.

    Args:
        features: the context feature map (``jcps.core.features.FeatureSpec``).
        n_updates: policy updates per run.
        update_every: episodes between two updates (the first after this many).
        method: a name of ``jcps.methods.REGISTRY`` (``creps``, ``acreps``, ...).
        context_selection: a name of ``jcps.selection.REGISTRY`` (``uniform``, ...).
        n_samples_per_update: N_upd, the training-set size.
        dtype: the run's float type; None: JAX's default float.
        settings: ((group, its settings), ...): every component's static settings,
            read as attributes (``static.pubsve.capacity``).
        uses: the component groups this run reads (its method's and its selection's).
    """

    features: Any
    n_updates: int
    update_every: int
    method: str = "creps"
    context_selection: str = "uniform"
    n_samples_per_update: int = 200
    dtype: str | None = None
    settings: tuple[tuple[str, Any], ...] = ()
    uses: frozenset[str] = frozenset()

    def __post_init__(self):
        for name in ("n_updates", "update_every", "n_samples_per_update"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.dtype not in (None, "float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        for group, value in self.__dict__.get("settings", ()):
            if group == name:
                return value
        raise AttributeError(f"Static has no field or settings group {name!r}")

    @property
    def n_episodes(self) -> int:
        return self.n_updates * self.update_every

    @property
    def history_capacity(self) -> int:
        return max(self.n_episodes, self.n_samples_per_update)

    @property
    def needs_upper(self) -> bool:
        """Whether a run fits PUBSVE's V̂: its method or its selection reads it."""
        return "pubsve" in self.uses


def positive_ints(obj, prefix: str, names: tuple[str, ...], low: int = 1) -> None:
    """Raise ValueError naming the first of ``obj``'s ``names`` that is not an int >= low."""
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
            raise ValueError(f"{prefix}{name} must be an integer >= {low}, got {value!r}")
