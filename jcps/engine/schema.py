"""A run's parameters, composed from the components that declare them.

Each solver (``SOLVERS``), method (``jcps.methods.REGISTRY``) and context selection
(``jcps.selection.REGISTRY``) module declares its own ``PARAMS``
(``jcps.core.params.Params``): its traced values, static settings, range rules,
flat-name prefixes and solver version. This module only composes them:

- ``make_hyper(**flat) -> Hyper``: the traced values of every group, by flat name
  (``epsilon``, ``svr_C``, ``ducb_gamma``), the others at their defaults;
- ``make_static(features, n_updates, update_every, method, context_selection,
  **flat) -> Static``: the static settings of every group, with the groups the run
  reads (``Static.uses``: the method's ``USES`` and the selection's), and every
  check the method, the selection and the groups it uses declare;
- ``numerics(static)``: the versions and settings of the solvers a run uses, which
  every stored configuration's hash carries.

A new component is its module and one registry line; nothing here changes.

Example:
    >>> from jcps.core.features import FeatureSpec
    >>> hyper = make_hyper(epsilon=0.5, svr_C=2.0)
    >>> hyper.creps.epsilon, hyper.svr.C
    (0.5, 2.0)
    >>> static = make_static(FeatureSpec("quadratic", 1), n_updates=3, update_every=50,
    ...                      method="acreps", pubsve_capacity=32)
    >>> static.pubsve.capacity, static.needs_upper
    (32, True)
    >>> sorted(numerics(make_static(FeatureSpec("quadratic", 1), 3, 50)))
    ['creps']
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import fields
from typing import Any

import numpy as np

from jcps import methods, selection
from jcps.core.params import Hyper, Params, Static

__all__ = [
    "SOLVERS",
    "Hyper",
    "Static",
    "check_hyper",
    "components",
    "flat_hyper",
    "flat_hyper_names",
    "flat_setting_names",
    "make_hyper",
    "make_static",
    "numerics",
    "settings_types",
]

# The solvers' modules, whose groups any method or selection may use.
SOLVERS = (
    "jcps.core.policy",
    "jcps.core.reps_dual",
    "jcps.core.pubsve",
    "jcps.core.svr",
    "jcps.core.bandit",
)
_TOP_SETTINGS = ("n_samples_per_update",)  # a Static field set from [algorithm]
_FLAT_TYPES = {"int": int, "float": float, "str": str}


def components() -> dict[str, Params]:
    """{group: its Params}: the solvers', then every registered method's and selection's
    (read anew each time: a registry may grow, a declaration be replaced)."""
    return {group: params for group, (params, _) in _declared().items()}


def _declared() -> dict[str, tuple[Params, object]]:
    """{group: (its Params, the module that declares it)}, flat names checked unique."""
    modules = [importlib.import_module(name) for name in SOLVERS]
    modules += [methods.get(name) for name in methods.REGISTRY]
    modules += [selection.get(name) for name in selection.REGISTRY]
    out: dict[str, tuple[Params, object]] = {}
    for module in modules:
        params = getattr(module, "PARAMS", None)
        if params is None or (params.group in out and out[params.group][0] is params):
            continue
        if params.group in out:
            raise ValueError(f"{module.__name__}: parameter group {params.group!r} is taken")
        out[params.group] = (params, module)
    groups = {g: p for g, (p, _) in out.items()}
    for kind, names in (("traced value", _flat(groups, "hyper")), ("setting", _flat(groups, "s"))):
        seen: dict[str, str] = {}
        for group, flat in names:
            if flat in seen:
                raise ValueError(
                    f"the {kind} {flat!r} of group {group!r} is also {seen[flat]!r}'s: "
                    "give one of them a prefix"
                )
            seen[flat] = group
    return out


def _flat(groups: dict[str, Params], kind: str) -> list[tuple[str, str]]:
    return [
        (group, flat)
        for group, p in groups.items()
        for flat in (p.flat_hyper() if kind == "hyper" else p.flat_settings())
    ]


def flat_hyper_names() -> dict[str, tuple[str, str]]:
    """{flat name of a traced value: (group, field)}: the [hyper] and [grid] schema."""
    return {
        flat: (group, name)
        for group, p in components().items()
        for flat, name in p.flat_hyper().items()
    }


def flat_setting_names() -> dict[str, tuple[str, str]]:
    """{flat name of a static setting: (group, field)}: the [algorithm] schema."""
    return {
        flat: (group, name)
        for group, p in components().items()
        for flat, name in p.flat_settings().items()
    }


def settings_types() -> dict[str, type]:
    """{flat [algorithm] key: its type}: the experiment file's schema."""
    out = {"n_samples_per_update": int}
    groups = components()
    for flat, (group, name) in flat_setting_names().items():
        kind = next(f.type for f in fields(groups[group].settings) if f.name == name)
        out[flat] = _FLAT_TYPES[kind]
    return out


def labels() -> dict[str, str]:
    """{flat name: its label in tables}, from the components' declarations."""
    return {
        flat: p.labels.get(flat, flat)
        for p in components().values()
        for flat in [*p.flat_hyper(), *p.flat_settings()]
    }


def make_hyper(**flat) -> Hyper:
    """``Hyper`` from flat names (``epsilon``, ``svr_C``, ``ducb_gamma``, …); the
    others keep their defaults. Raises ValueError naming an unknown name."""
    names = flat_hyper_names()
    unknown = sorted(set(flat) - set(names))
    if unknown:
        raise ValueError(f"unknown hyperparameter(s) {unknown}; known: {sorted(names)}")
    groups = {g: {} for g, p in components().items() if p.hyper is not None}
    for name, value in flat.items():
        group, key = names[name]
        groups[group][key] = value
    comps = components()
    return Hyper({g: comps[g].hyper(**values) for g, values in groups.items()})


def flat_hyper(hyper: Hyper) -> dict[str, Any]:
    """The inverse of ``make_hyper``: {flat name: value}."""
    return {
        flat: getattr(getattr(hyper, g), k)
        for flat, (g, k) in flat_hyper_names().items()
        if g in hyper.groups
    }


def check_hyper(hyper: Hyper) -> None:
    """Eager validation: raise ValueError naming the first bad value (before compiling)."""
    comps, names = components(), flat_hyper_names()
    for flat, value in flat_hyper(hyper).items():
        group, key = names[flat]
        rule, text = comps[group].rules[key]
        arr = np.asarray(value, dtype=float)
        bad = ~(np.isfinite(arr) & rule(arr))
        if np.any(bad):
            raise ValueError(f"hyperparameter {flat} must be finite and {text}, got {arr[bad][0]}")


def _uses(module, static: Static) -> tuple[str, ...]:
    """The groups a method or selection module reads: ``uses(static)`` or ``USES``,
    and its own group."""
    uses = module.uses(static) if hasattr(module, "uses") else getattr(module, "USES", ())
    own = getattr(module, "PARAMS", None)
    return (*uses, own.group) if own is not None else tuple(uses)


def make_static(
    features,
    n_updates: int,
    update_every: int,
    method: str = "creps",
    context_selection: str = "uniform",
    dtype: str | None = None,
    **flat,
) -> Static:
    """``Static`` from flat [algorithm] names (``dual_iters``, ``pubsve_capacity``,
    ``svr_landmarks``, ``n_training_contexts``, …). Raises ValueError naming a bad one."""
    names = flat_setting_names()
    unknown = sorted(set(flat) - set(names) - set(_TOP_SETTINGS))
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown}; known: {[*sorted(names), *_TOP_SETTINGS]}")
    method_module = methods.get(method)
    selection_module = selection.get(context_selection)
    comps = components()
    groups = {g: {} for g, p in comps.items() if p.settings is not None}
    top = {k: v for k, v in flat.items() if k in _TOP_SETTINGS}
    for name, value in flat.items():
        if name not in _TOP_SETTINGS:
            group, key = names[name]
            groups[group][key] = value
    settings = tuple((g, comps[g].settings(**values)) for g, values in groups.items())
    static = Static(
        features,
        n_updates,
        update_every,
        method=method,
        context_selection=context_selection,
        dtype=dtype,
        settings=settings,
        **top,
    )
    uses = (*_uses(method_module, static), *_uses(selection_module, static))
    unknown_groups = sorted(set(uses) - set(comps))
    if unknown_groups:
        raise ValueError(f"{method}/{context_selection} use undeclared group(s) {unknown_groups}")
    static = dataclasses.replace(static, uses=frozenset(uses))
    for module in (method_module, selection_module):
        check = getattr(module, "check", None)  # settings the module cannot use
        if check is not None:
            check(static)
    for group in sorted(static.uses):
        if comps[group].check is not None:
            comps[group].check(static)
    return static


def numerics(static: Static) -> dict:
    """What a configuration's arrays depend on beyond its experiment file: the version
    and the budget settings of every solver its run uses (its module's ``VERSION`` and
    ``Params.numerics``), e.g. ``{"creps": 4, "svr": 2, "svr_iters": 50, ...}``."""
    declared, out = _declared(), {}
    for group in sorted(static.uses):
        p, module = declared[group]
        settings = getattr(static, group) if p.settings is not None else None
        out |= p.numerics_of(getattr(module, "VERSION", None), settings)
    return out
