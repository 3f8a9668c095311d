"""Experiment files: TOML in, a validated, resolved ``Experiment`` out.

The TOML file is the single source of truth of a sweep. Every key is checked
(name, type, range) before anything is allocated or compiled, and the error (a
``ConfigError``) names the file and the key, with the closest known key for a typo.
Every count is bounded (int32, the seed's 32 bits, iteration budgets, grid points,
test contexts, context dimensions) and the planned memory of each configuration
(``planned_memory``) is checked against this machine's (``check_memory``), so that a
size off by orders of magnitude is an error naming it, not an out-of-memory abort or
a sweep that never ends. ``[experiment] name`` is a folder name (``check_name``).
Any key can be set from the command line (``parse_assignment``, ``apply_sets``:
``--set section.key=value``).

Sections:
    [experiment]  name, env, methods, context_selection, n_runs, n_episodes, chosen_at,
                  seed, dtype (methods × context_selection: the configurations)
    [env]         keyword arguments of the benchmark (``jcps.envs.make``)
    [features]    name, n_components, gamma
    [algorithm]   the static settings' flat names (``schema.flat_setting_names``:
                  n_samples_per_update, covariance_mean, dual_iters, pubsve_*, svr_*,
                  n_training_contexts, intrinsic_reward)
    [hyper]       defaults of the traced hyperparameters (``schema.flat_hyper_names``)
    [grid]        update_every = [...] (static: one compilation each) and lists of
                  traced hyperparameters (vmapped; their Cartesian product)
    [profile.X]   overrides of [experiment] keys for ``--profile X``, with optional
                  [profile.X.algorithm] and [profile.X.grid] tables
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import itertools
import math
import os
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jcps import envs, methods, selection
from jcps.core import machine
from jcps.core.features import FEATURE_NAMES, FeatureSpec
from jcps.engine import runner, schema
from jcps.experiment import names
from jcps.experiment.sweep_cli import SET_SECTIONS


class ConfigError(ValueError):
    """A malformed experiment file; the message names the key."""


_EXPERIMENT_KEYS = {
    "name": str,
    "env": str,
    "methods": list,
    "context_selection": list,
    "n_runs": int,
    "n_episodes": int,
    "chosen_at": int,
    "seed": int,
    "dtype": str,
    "description": str,
    "max_batch": int,
}
_FEATURE_KEYS = {"name": str, "n_components": int, "gamma": float}


def _algorithm_keys() -> dict[str, type]:
    """The [algorithm] schema: every registered component's settings (``schema``)."""
    return schema.settings_types()


def _hyper_keys() -> dict[str, type]:
    """The [hyper] and [grid] schema: every registered component's traced values."""
    return {name: float for name in schema.flat_hyper_names()}


_SECTIONS = ("experiment", "env", "features", "algorithm", "hyper", "grid", "profile")

# Bounds on the counts of an experiment file, checked before anything multiplies them;
# the combinations (runs × episodes × ...) are the planned memory's (``check_memory``).
INT_LIMIT = 2**31 - 1  # XLA's shapes and the runs' counters (History.n) are int32
ENV_INT_LIMIT = 2**63 - 1  # an [env] integer: NumPy's and JAX's widest
SEED_LIMIT = 2**32 - 1  # jax.random.key keeps 32 bits without x64 (checked: 2**32 -> key 0)
MAX_ITERATIONS = 100_000  # a solver's loop, every update (the defaults: 5 to 50)
ITERATION_SETTINGS = ("dual_iters", "svr_iters", "pubsve_max_sweeps", "pubsve_active_sweeps")
MAX_GRID_POINTS = 100_000  # the committed studies have at most 36
MAX_CONTEXT_DIMS = 64  # cubic features on 64-D contexts: 47,905 monomials
MAX_TEST_CONTEXTS = 100_000  # every update evaluates them all, in every run


@dataclass(frozen=True)
class Experiment:
    """A resolved experiment: everything the sweep needs, nothing implicit."""

    name: str
    env: str
    env_kwargs: dict[str, Any]
    methods: tuple[str, ...]
    n_runs: int
    n_episodes: int
    chosen_at: int
    seed: int
    dtype: str
    features: FeatureSpec
    algorithm: dict[str, Any]
    hyper: dict[str, float]
    update_every: tuple[int, ...]
    grid: dict[str, tuple[float, ...]]  # traced hyperparameters, vmapped
    profile: str
    max_batch: int  # runs per device call (0: all at once); bounds memory, not results
    raw: dict[str, Any] = field(repr=False)
    # (M, N, T): context and action dimensions and test contexts (T = 0: not known
    # without building the benchmark); the planned memory's sizes, in no hash
    env_shape: tuple[int, int, int] = field(default=(1, 1, 0), repr=False, compare=False)

    @property
    def grid_points(self) -> list[dict[str, float]]:
        """The Cartesian product of the traced grid, in a fixed order."""
        keys = list(self.grid)
        return [
            dict(zip(keys, vals, strict=True)) for vals in itertools.product(*self.grid.values())
        ]

    @property
    def configurations(self) -> list[tuple[str, str]]:
        """(method, context selection) of every configuration name in ``methods``."""
        return [names.split(m) for m in self.methods]

    def static(self, method: str, update_every: int, switches: dict | None = None) -> schema.Static:
        """The runner's static configuration of a configuration name
        (``<method>[+<selection>]``, e.g. ``creps+active``: ``names.split``).
        ``switches`` are the numerical switches resolved for a backend
        (``sweep.switches``: ``pubsve_impl``; the environment's own go to ``make``)."""
        name, chosen = names.split(method)
        algorithm = dict(self.algorithm)
        if switches and "pubsve_impl" in switches:
            algorithm["pubsve_impl"] = switches["pubsve_impl"]
        return schema.make_static(
            self.features,
            n_updates=runner.n_updates_for(self.n_episodes, update_every),
            update_every=update_every,
            method=name,
            context_selection=chosen,
            dtype=self.dtype,
            **algorithm,
        )

    def with_algorithm(self, **settings) -> Experiment:
        """The experiment with some [algorithm] settings replaced (checked)."""
        out = dataclasses.replace(self, algorithm=self.algorithm | settings)
        for name in out.methods:
            try:
                out.static(name, out.update_every[0])
            except ValueError as err:
                raise ConfigError(f"[algorithm] {err}") from None
        return out

    def resolved(self) -> dict[str, Any]:
        """The resolved configuration as plain data (for the manifest)."""
        return {
            "name": self.name,
            "env": self.env,
            "env_kwargs": self.env_kwargs,
            "methods": list(self.methods),
            "n_runs": self.n_runs,
            "n_episodes": self.n_episodes,
            "chosen_at": self.chosen_at,
            "seed": self.seed,
            "dtype": self.dtype,
            "features": {
                "name": self.features.name,
                "n_components": self.features.n_components,
                "gamma": self.features.gamma,
            },
            "algorithm": self.algorithm,
            "hyper": self.hyper,
            "grid": {"update_every": list(self.update_every)}
            | {k: list(v) for k, v in self.grid.items()},
            "profile": self.profile,
            "paper_scale": self.paper_scale,
        }

    @property
    def paper_scale(self) -> bool:
        """Whether runs and episodes match the file's [profile.paper] (or, without one, the
        [experiment] table itself)."""
        paper = self.raw.get("profile", {}).get("paper", self.raw.get("experiment", {}))
        return paper.get("n_runs") == self.n_runs and paper.get("n_episodes") == self.n_episodes


def _check_type(where: str, key: str, value: Any, kind: type) -> Any:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if (kind is int and isinstance(value, bool)) or not isinstance(value, kind):
        raise ConfigError(
            f"[{where}] {key} must be of type {kind.__name__}, got {value!r} "
            f"({type(value).__name__})"
        )
    return value


def _section(data: dict, where: str, schema: dict[str, type] | None) -> dict:
    table = data.get(where, {})
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table, got {table!r}")
    if schema is None:
        return dict(table)
    out = {}
    for key, value in table.items():
        if key not in schema:
            raise ConfigError(
                f"unknown key [{where}] {key}{_closest(key, schema)}; known keys: {sorted(schema)}"
            )
        out[key] = _check_type(where, key, value, schema[key])
    return out


def _closest(word: str, known, prefix: str = "") -> str:
    """' (did you mean X?)' with the known name closest to a typo (difflib), or ''."""
    match = difflib.get_close_matches(str(word), [str(k) for k in known], n=1, cutoff=0.6)
    return f" (did you mean {prefix}{match[0]}?)" if match else ""


def _env_parameters(name: str) -> dict[str, Any]:
    """Keyword arguments the environment's factory accepts, with their defaults."""
    try:
        return envs.parameters(name)
    except ValueError as err:
        raise ConfigError(f"[experiment] env: {err}") from None


def load(
    path: str | Path,
    profile: str | None = None,
    sets: dict[str, Any] | None = None,
    **overrides,
) -> Experiment:
    """Read, validate and resolve an experiment file.

    Args:
        path: the TOML file.
        profile: a ``[profile.<name>]`` table whose keys override [experiment].
        sets: ``{"section.key": value}`` overrides of any table's key (a bare key is an
            [experiment] key), e.g. from ``--set``; they win over the profile's
            (``apply_sets``).
        overrides: final overrides of [experiment] keys (``n_runs``, ``n_episodes``,
            ``chosen_at``, ``seed``), e.g. from the command line; None values are ignored.

    Raises:
        ConfigError: naming the file and the offending key, before anything is
            allocated or compiled; the planned memory of the selected profile is
            checked against this machine's (``check_memory``).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
        _importable_from(data, path)
    except FileNotFoundError:
        raise ConfigError(f"experiment file {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"experiment file {path} is a directory, not a TOML file") from None
    except OSError as err:
        raise ConfigError(f"experiment file {path} cannot be read: {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path} is not text (UTF-8): {err.reason}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path} is not valid TOML: {err}") from None
    if sets:
        data, set_overrides = apply_sets(data, profile, sets, source=str(path))
        overrides = set_overrides | {k: v for k, v in overrides.items() if v is not None}
    experiment = parse(data, profile=profile, source=str(path), **overrides)
    # Every other profile of the file is checked too: a bad [profile.paper] value
    # should not wait for the day someone runs it (its sizes are bounded; its memory
    # is checked on the machine that runs it).
    for other in data.get("profile", {}) if isinstance(data.get("profile"), dict) else ():
        if other != profile:
            try:
                parse(data, profile=other, source=str(path), memory_check=False)
            except ConfigError as err:
                text = str(err).removeprefix(f"{path}: ")
                raise ConfigError(f"{path}: [profile.{other}]: {text}") from None
    return experiment


def _importable_from(data: dict, path: Path) -> None:
    """A user's ``env = "package.module:function"`` is imported from the installed
    packages, or else from the current folder or the nearest folder above the
    experiment file that holds ``package/module.py`` (so an experiment file may sit
    beside the task it names, inside its package)."""
    table = data.get("experiment")
    env = table.get("env") if isinstance(table, dict) else None
    if not envs.is_factory_name(env):
        return
    import importlib.util
    import sys

    module = env.partition(":")[0]
    try:
        if importlib.util.find_spec(module) is not None:
            return
    except (ImportError, ValueError):
        pass
    relative = Path(*module.split("."))
    top = Path(module.split(".")[0])
    folders = (Path.cwd(), *path.resolve().parents)
    # the module itself, else its top-level package (so that a misspelt module's error
    # names the module, "No module named 'tasks.tsk'", not its existing package)
    for found in dict.fromkeys((relative, top)):
        for folder in folders:
            if (folder / found).with_suffix(".py").exists() or (folder / found).is_dir():
                if str(folder) not in sys.path:
                    sys.path.append(str(folder))
                return


def parse(
    data: dict,
    profile: str | None = None,
    source: str = "<toml>",
    memory_check: bool = True,
    **overrides,
) -> Experiment:
    """Validate and resolve already-parsed TOML data (see ``load``); every error names
    ``source`` (the file). ``memory_check``: compare the planned memory with this
    machine's (``check_memory``); the sizes are bounded either way."""
    try:
        experiment = _parse(data, profile, source, overrides)
        if memory_check:
            check_memory(experiment)
    except ConfigError as err:
        text = str(err)
        raise ConfigError(text if text.startswith(f"{source}") else f"{source}: {text}") from None
    return experiment


def _parse(data: dict, profile: str | None, source: str, overrides: dict) -> Experiment:
    for key in data:
        if key not in _SECTIONS:
            raise ConfigError(
                f"{source}: unknown section [{key}]{_closest(key, _SECTIONS)}; "
                f"known: {list(_SECTIONS)}"
            )
    exp, profile_algorithm, profile_grid = _experiment_table(data, profile, source, overrides)
    configs = _configuration_names(exp.get("methods", ["creps"]), exp.get("context_selection"))
    env_kwargs, spec, env_shape = _env_and_features(data, exp["env"], source)
    algorithm = _section(data, "algorithm", _algorithm_keys())
    algorithm |= _section({"algorithm": profile_algorithm}, "algorithm", _algorithm_keys())
    _check_counts("algorithm", algorithm)
    hyper = _section(data, "hyper", _hyper_keys())
    grid_raw = _section(data, "grid", None)
    grid_raw |= _section({"grid": profile_grid}, "grid", None)
    update_every, grid = _grid(grid_raw, exp["n_episodes"], hyper)
    experiment = Experiment(
        name=exp["name"],
        env=exp["env"],
        env_kwargs=env_kwargs,
        methods=configs,
        n_runs=exp["n_runs"],
        n_episodes=exp["n_episodes"],
        chosen_at=exp.get("chosen_at", exp["n_episodes"]),
        seed=exp.get("seed", 0),
        dtype=exp.get("dtype", "float32"),
        features=spec,
        algorithm=algorithm,
        hyper=hyper,
        update_every=update_every,
        grid=grid,
        profile=profile or "default",
        max_batch=exp.get("max_batch", 0),
        raw=data,
        env_shape=env_shape,
    )
    for name in configs:  # Static's own checks (counts, names)
        for ue in update_every:
            try:
                experiment.static(name, ue)
            except ValueError as err:
                raise ConfigError(f"[algorithm] {err}") from None
    return experiment


def _experiment_table(data: dict, profile: str | None, source: str, overrides: dict):
    """[experiment] with the profile's and the command line's overrides, checked;
    and the profile's own [algorithm] and [grid] tables."""
    exp = _section(data, "experiment", _EXPERIMENT_KEYS)
    profiles = _section(data, "profile", None)
    profile_algorithm, profile_grid = {}, {}
    if profile is not None:
        if profile not in profiles:
            raise ConfigError(
                f"{source}: no [profile.{profile}] table{_closest(profile, profiles)}; "
                f"profiles: {sorted(profiles)}"
            )
        table = dict(_section(profiles, profile, None))
        profile_algorithm = table.pop("algorithm", {})
        profile_grid = table.pop("grid", {})
        exp |= _section({profile: table}, profile, _EXPERIMENT_KEYS)
    for key, value in overrides.items():
        if key not in _EXPERIMENT_KEYS:
            raise ConfigError(
                f"unknown [experiment] key {key}{_closest(key, _EXPERIMENT_KEYS)}; "
                f"known keys: {sorted(_EXPERIMENT_KEYS)}"
            )
        if value is not None:
            exp[key] = _check_type("command line", key, value, _EXPERIMENT_KEYS[key])
    for key in ("name", "env", "n_runs", "n_episodes"):
        if key not in exp:
            raise ConfigError(f"{source}: [experiment] {key} is required")
    check_name(exp["name"])
    _check_counts("experiment", exp)
    seed = exp.get("seed", 0)
    if not 0 <= seed <= SEED_LIMIT:
        raise ConfigError(
            f"[experiment] seed must be an integer in [0, 2**32 - 1], got {seed}: "
            "jax.random.key keeps 32 bits of it without x64 (a larger seed would repeat "
            "a smaller one's runs, and a float64 experiment's would differ)"
        )
    if exp["env"] not in envs.ENVS and not envs.is_factory_name(exp["env"]):
        raise ConfigError(
            f"[experiment] env: unknown environment {exp['env']!r}; {list(envs.ENVS)}, "
            "or your own as 'package.module:function'"
        )
    for key in ("n_runs", "n_episodes"):
        if exp[key] < 1:
            raise ConfigError(f"[experiment] {key} must be >= 1, got {exp[key]}")
    if exp.get("max_batch", 0) < 0:
        raise ConfigError(
            f"[experiment] max_batch must be >= 0 (0: all runs at once), got {exp['max_batch']}"
        )
    chosen_at = exp.get("chosen_at", exp["n_episodes"])
    if not 0 < chosen_at <= exp["n_episodes"]:
        raise ConfigError(
            f"[experiment] chosen_at must lie in (0, n_episodes={exp['n_episodes']}], "
            f"got {chosen_at}"
        )
    dtype = exp.get("dtype", "float32")
    if dtype not in ("float32", "float64"):
        raise ConfigError(f"[experiment] dtype must be 'float32' or 'float64', got {dtype!r}")
    return exp, profile_algorithm, profile_grid


def _configuration_names(listed: list, selections: list | None) -> tuple[str, ...]:
    """[experiment] methods × context_selection: the configurations' names.

    Two spellings, one result: ``methods = ["creps", "acreps"]`` with
    ``context_selection = ["active", "round_robin"]`` (two axes, their product), or
    names that carry their selection, ``methods = ["creps+active", ...]`` (the older
    form, still read). Either way a configuration is named ``<method>+<selection>``
    (``<method>`` for uniform contexts): the names in results files and hashes.
    """
    if not listed:
        raise ConfigError("[experiment] methods is empty")
    for m in listed:
        if not isinstance(m, str):
            raise ConfigError(f"[experiment] methods: {m!r} is not a method name (a string)")
    if selections is not None:
        listed = _crossed(listed, selections)
    out = tuple(listed)
    known = tuple(selection.REGISTRY)
    for m in out:
        if out.count(m) > 1:
            raise ConfigError(f"[experiment] methods: {m!r} is listed twice in {list(out)}")
        method, plus, chosen = m.partition("+")
        if plus and not chosen:
            raise ConfigError(
                f"[experiment] methods: {m!r} names no context selection after '+'; one of {known}"
            )
        if method not in methods.REGISTRY:
            raise ConfigError(
                f"[experiment] methods: unknown method {m!r}; {tuple(methods.REGISTRY)}"
            )
        if chosen and chosen not in selection.REGISTRY:
            raise ConfigError(
                f"[experiment] methods: unknown context selection in {m!r}; "
                f"write <method>+<selection> with a selection of {known}"
            )
    return out


def _crossed(listed: list, selections: list) -> list[str]:
    """Plain method names × the [experiment] context_selection list."""
    if not selections:
        raise ConfigError("[experiment] context_selection is empty")
    joined = [m for m in listed if "+" in m]
    if joined:
        raise ConfigError(
            f"[experiment] methods: {joined[0]!r} names a selection, and "
            "context_selection names them too: write plain method names"
        )
    for s in selections:
        if not isinstance(s, str) or s not in selection.REGISTRY:
            raise ConfigError(
                f"[experiment] context_selection: unknown selection {s!r}; "
                f"one of {tuple(selection.REGISTRY)}"
            )
    return [names.join(m, s) for m in listed for s in selections]


def _env_and_features(data: dict, env: str, source: str) -> tuple[dict, FeatureSpec, tuple]:
    """[env] checked against the benchmark's ``make`` (the types its annotations or
    defaults name), its sizes (``_env_shape``: M, N, T), and [features] for its contexts."""
    feats = _section(data, "features", _FEATURE_KEYS)
    if "name" not in feats:
        raise ConfigError(f"{source}: [features] name is required; one of {FEATURE_NAMES}")
    env_kwargs = _section(data, "env", None)
    known_env = _env_parameters(env)
    kinds = _env_types(env, known_env)
    for key, value in env_kwargs.items():
        if key not in known_env and "**" not in known_env:
            raise ConfigError(
                f"unknown key [env] {key} for {env}{_closest(key, known_env)}; "
                f"known keys: {sorted(known_env)}"
            )
        if key in kinds:
            env_kwargs[key] = _check_kinds("env", key, value, kinds[key])
    _check_counts("env", env_kwargs, ENV_INT_LIMIT)
    try:
        shape = _env_shape(env, env_kwargs)
    except ConfigError:
        raise
    except ValueError as err:  # a user's environment that breaks its contract
        raise ConfigError(f"[experiment] env: {err}") from None
    except TypeError as err:  # its factory refused the [env] arguments
        raise ConfigError(f"[env] {env}: {err}") from None
    _check_counts("features", feats)
    try:
        spec = FeatureSpec(n_context_dims=shape[0], **feats)
    except ValueError as err:
        raise ConfigError(f"[features] {err}") from None
    return env_kwargs, spec, shape


def _grid(grid_raw: dict, n_episodes: int, hyper: dict):
    """[grid]: update_every (static) and traced lists, every grid point validated."""
    update_every = grid_raw.pop("update_every", [200])
    if not isinstance(update_every, list):
        update_every = [update_every]
    grid: dict[str, tuple[float, ...]] = {}
    for key, values in grid_raw.items():
        if key not in _hyper_keys():
            raise ConfigError(
                f"unknown key [grid] {key}{_closest(key, [*_hyper_keys(), 'update_every'])}; "
                f"grid keys: update_every and {list(_hyper_keys())}"
            )
        if not isinstance(values, list):
            values = [values]
        grid[key] = tuple(_check_type("grid", key, v, float) for v in values)
    for key, values in {"update_every": update_every, **grid}.items():
        if len(values) == 0:
            raise ConfigError(f"[grid] {key} is empty: nothing to run")
    for ue in update_every:
        _check_type("grid", "update_every", ue, int)
        if update_every.count(ue) > 1:  # two configurations, one results file
            raise ConfigError(f"[grid] update_every: {ue} is listed twice in {update_every}")
        if ue < 1:
            raise ConfigError(f"[grid] update_every must be >= 1, got {ue}")
        if n_episodes % ue:
            raise ConfigError(
                f"[experiment] n_episodes = {n_episodes} is not a multiple of "
                f"[grid] update_every = {ue}: a run updates after every {ue} episodes"
            )
    n_points = math.prod(len(v) for v in grid.values())
    if n_points > MAX_GRID_POINTS:
        axes = " x ".join(f"{k} {len(v)}" for k, v in grid.items())
        raise ConfigError(
            f"[grid] has {n_points:,} points ({axes}); at most {MAX_GRID_POINTS:,}: "
            "every point holds [experiment] n_runs runs"
        )
    # Traced values: validate every grid value now (the error names the key). The range
    # rules test one value at a time (``schema.check_hyper``), so an axis's values are
    # tested together, as an array, not once per point of the product.
    for point in [{}] + [{k: np.asarray(v)} for k, v in grid.items()]:
        try:
            schema.check_hyper(schema.make_hyper(**(hyper | point)))
        except ValueError as err:
            raise ConfigError(f"[hyper]/[grid] {err}") from None
    return tuple(update_every), grid


# --- names, counts, types and sizes: checked before anything is allocated ----------


def check_name(name: str) -> None:
    """[experiment] name names the results folder (``results/<name>``): one plain path
    component. Raises ConfigError naming it where it is empty, '.' or '..', holds a
    path separator or is absolute (each writes outside results/, or into it)."""
    separators = {"/", "\\", os.sep, os.altsep} - {None}
    if (
        not name.strip()
        or name in (".", "..")
        or any(sep in name for sep in separators)
        or os.path.isabs(name)
        or "\0" in name
    ):
        raise ConfigError(
            "[experiment] name must be a folder name (the sweep writes results/<name>): "
            f"not empty, not '.' or '..', without '/' or '\\', got {name!r}"
        )


def _check_counts(where: str, table: dict, limit: int = INT_LIMIT) -> None:
    """Every integer of ``table`` within ``limit`` in magnitude (int32 by default: XLA's
    shapes and the runs' counters; beyond, NumPy raised OverflowError deep inside a
    sweep), and every iteration budget within ``MAX_ITERATIONS``."""
    for key, value in table.items():
        if isinstance(value, bool) or not isinstance(value, int):
            continue
        if where == "experiment" and key == "seed":  # its own range (SEED_LIMIT)
            continue
        if abs(value) > limit:
            why = "XLA's int32 shapes and counters" if limit == INT_LIMIT else "int64"
            raise ConfigError(
                f"[{where}] {key} = {value} is out of range: at most {limit:,} ({why})"
            )
        if key in ITERATION_SETTINGS and value > MAX_ITERATIONS:
            raise ConfigError(
                f"[{where}] {key} = {value:,} iterations: at most {MAX_ITERATIONS:,} "
                "(a loop in every update of every run)"
            )


_PLAIN_TYPES = (bool, int, float, str)


def _env_types(env: str, known: dict) -> dict[str, tuple[type, ...]]:
    """{[env] key: the plain types its factory takes}: its annotation's (``int``,
    ``int | None``, ``float``, ``str``, ``bool``), else its default's type (a float
    default takes an int as a float, as before); keys with neither are passed as given."""
    try:
        hints = typing.get_type_hints(envs.factory(env))
    except (NameError, TypeError, ValueError, AttributeError):  # annotations that don't resolve
        hints = {}
    out = {}
    for key, default in known.items():
        kinds = _plain_types(hints.get(key))
        if not kinds and isinstance(default, int | float | str) and not isinstance(default, bool):
            kinds = (float,) if isinstance(default, float) else (type(default),)
        if kinds:
            out[key] = kinds
    return out


def _plain_types(hint) -> tuple[type, ...]:
    """An annotation's plain types (``int | None`` -> (int,)); () where it names others."""
    if hint is None:
        return ()
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    args = [a for a in (typing.get_args(hint) if union else (hint,)) if a is not type(None)]
    return tuple(args) if args and all(a in _PLAIN_TYPES for a in args) else ()


def _check_kinds(where: str, key: str, value: Any, kinds: tuple[type, ...]) -> Any:
    """``value`` as one of ``kinds`` (an int where a float but no int is taken: as a
    float; a bool is no int and an int no bool); else ConfigError naming the key."""
    if float in kinds and int not in kinds and type(value) is int:
        return float(value)
    if any(type(value) is kind for kind in kinds):
        return value
    raise ConfigError(
        f"[{where}] {key} must be of type {' or '.join(k.__name__ for k in kinds)}, "
        f"got {value!r} ({type(value).__name__})"
    )


def _env_shape(env: str, kwargs: dict) -> tuple[int, int, int]:
    """(M, N, T): the environment's context and action dimensions and test contexts,
    checked (1 <= M <= MAX_CONTEXT_DIMS, N >= 1, 1 <= T <= MAX_TEST_CONTEXTS). A
    benchmark is not built (``envs.dims``, ``_test_grid``); a user's ``module:function``
    is, once (as ``envs.dims`` would), and read."""
    if envs.is_factory_name(env):
        built = envs.make(env, **kwargs)
        M, N, T = built.n_context_dims, built.n_action_dims, len(built.test_contexts)
        how = "its test_contexts"
    else:
        M, N = envs.dims(env, **kwargs)
        T, how = _test_grid(env, kwargs, M)
    where = f"[env] of {env} ({', '.join(f'{k} = {v!r}' for k, v in kwargs.items()) or 'defaults'})"
    if not 1 <= M <= MAX_CONTEXT_DIMS:
        raise ConfigError(
            f"{where}: {M} context dimensions; at least 1, at most {MAX_CONTEXT_DIMS}"
        )
    if N < 1:
        raise ConfigError(f"{where}: {N} action dimensions; at least 1")
    if how and not 1 <= T <= MAX_TEST_CONTEXTS:
        raise ConfigError(
            f"{where}: {how} = {T:,} test contexts; at least 1, at most "
            f"{MAX_TEST_CONTEXTS:,} (every update evaluates each of them in every run)"
        )
    return M, N, T


def _test_grid(env: str, kwargs: dict, M: int) -> tuple[int, str]:
    """The benchmarks' test contexts T from their [env] arguments, as their ``make``
    builds them, and how it follows; (0, "") for another registered one."""
    if env == "rastrigin":
        n = kwargs.get("n_test") or (51 if M == 1 else 11)
        return (_power(n, M) if n >= 1 else n), f"n_test^n_context_dims = {n}^{M}"
    if env == "catapult":
        return kwargs.get("n_test", 51), "n_test"
    if env == "arm":
        g = kwargs.get("test_grid", envs.module("arm").TEST_GRID)
        return (g * g if g >= 1 else g), f"test_grid^2 = {g}^2"
    return 0, ""


def _power(base: int, exponent: int, cap: int = 2**62) -> int:
    """``base ** exponent``, or ``cap`` where that is larger (without computing it)."""
    if base <= 1 or exponent * math.log2(base) < math.log2(cap):
        return base**exponent
    return cap


def _setup_bytes(env: str, kwargs: dict, M: int, T: int) -> tuple[int, str]:
    """What a benchmark's ``make`` allocates on the host before a run: the Rastrigin's
    checking grid and test contexts (NumPy arrays and Python tuples of them), the
    catapult's dense action grid per test context (``best_rewards``); 0 for others."""
    if env == "rastrigin":
        points = _power(41 if M <= 3 else 5, M) + T
        return points * (64 + 48 * M), f"{points:,} box and test points of {M} dims"
    if env == "catapult":
        per_context = 1441 * 401 * 4 * 3 + 16 * 441 * 2 * 8 * 4
        return T * per_context, f"n_test = {T} contexts x a 1441 x 401 action grid"
    return 0, ""


STATE_COPIES = 2  # a scan holds its carry twice: the step's input and its output


class MemoryPlan(NamedTuple):
    """The planned memory of one configuration (``planned_memory``): bytes one run of a
    device call holds, by part, and bytes on the host, by part. A run's part is its
    carried state (held ``STATE_COPIES`` times), an update's working arrays, or its
    output (the metrics it returns)."""

    configuration: str  # its results file, e.g. creps__ue200.npz
    runs_per_call: int  # the runs of one device call, on one device
    runs_text: str  # where they come from ([experiment] n_runs, the grid, max_batch)
    per_run: dict[str, tuple[int, str, str]]  # part: (bytes, its sizes, state|work|output)
    host: dict[str, tuple[int, str]]  # part: (bytes, its sizes)

    def _cost(self, nbytes: int, kind: str) -> int:
        return nbytes * (STATE_COPIES if kind == "state" else 1)

    @property
    def run_bytes(self) -> int:
        """One run's: its state twice, its working arrays, its outputs."""
        return sum(self._cost(b, kind) for b, _, kind in self.per_run.values())

    @property
    def device_bytes(self) -> int:
        return self.runs_per_call * self.run_bytes

    @property
    def host_bytes(self) -> int:
        return sum(b for b, _ in self.host.values())

    def largest_run_part(self) -> tuple[str, int, str]:
        """(part, bytes, sizes) of a run's costliest part (its state counted twice)."""
        parts = [(n, self._cost(b, k), t) for n, (b, t, k) in self.per_run.items()]
        return max(parts, key=lambda p: p[1])

    def largest_host_part(self) -> tuple[str, int, str]:
        """(part, bytes, sizes) of the host's costliest part."""
        return max(((n, b, t) for n, (b, t) in self.host.items()), key=lambda p: p[1])


def planned_memory(exp: Experiment, method: str, update_every: int, n_devices: int = 1):
    """What one configuration of ``exp`` will hold, planned from its sizes alone (no
    tracing, no compilation): a ``MemoryPlan``.

    A device call runs ``runs_per_call`` runs (grid points x n_runs, or max_batch, over
    ``n_devices``). Each carries its history (n_episodes x (M + N + 1) floats), its
    policy (N x F and N x N), the Nyström features' landmarks and C x C normaliser,
    PUBSVE's support vectors, the SVR's reservoir and model, the arms' statistics
    (n_training_contexts) or the continuous selection's memory: twice (a scan's carry
    in and out). An update's working arrays count once each (XLA keeps most of them
    alive through the scan's body): the training set, the test grid and the batch (T +
    update_every episodes), PUBSVE's kernel ((capacity + update_every)²), the SVR's
    fit (svr_max_samples x its landmarks, or svr_max_samples² for the exact kernel)
    and the history's normalised rewards (its episodes x the landmarks and PUBSVE's
    support vectors), the continuous selection's candidates x memory kernel, the
    features' C x C eigendecomposition. A run returns its metrics (updates x records,
    T errors, the final policy). The host holds the configuration's saved arrays (all
    runs, twice while the chunks are joined), the runs' inputs and the benchmark's
    set-up. Floats are 4 or 8 bytes by [experiment] dtype. Not counted: the reward's
    own temporaries (a simulator's), compiled code, JAX's own buffers.

    Measured against XLA's own plan (``memory_analysis``: arguments, outputs,
    temporaries), which every stored configuration's manifest entry records
    (``memory_planned_bytes``; 105 of them under results/, CPU and H200 sweeps of every
    committed experiment): the estimate is 0.65 to 1.75 times XLA's plan, but up to
    4.3 times for aC-REPS on a GPU, where XLA fuses the rewards' normalisation over the
    history (tests/test_adversarial_config.py keeps it within [1/2, 5]); for kernels
    of 1,600², 400 Nyström components and 3,000 arms on a CPU, 0.5 to 1.7 times. It is
    compared with the machine's memory as it is, without a margin: it catches sizes
    off by orders of magnitude, and is no allocator (``JCPS_MEMORY_BYTES`` sets a
    budget of your own).
    """
    static = exp.static(method, update_every)
    f = np.dtype(exp.dtype).itemsize
    M, N, T = exp.env_shape
    G = math.prod(len(v) for v in exp.grid.values())
    batch = G * exp.n_runs
    chunk = min(batch, exp.max_batch) if exp.max_batch > 0 else batch
    runs_text = f"[experiment] n_runs = {exp.n_runs:,} x {G:,} grid points"
    if exp.max_batch > 0:
        runs_text += f", max_batch = {exp.max_batch:,}"
    if n_devices > 1:
        runs_text += f", over {n_devices} devices"
    per_run = _run_parts(static, M, N, T, f)
    saved, saved_text, _ = per_run["metrics"]
    padded = -(-batch // chunk) * chunk
    host = {
        "saved arrays": (2 * batch * saved, f"{batch:,} runs ({runs_text}) x ({saved_text})"),
        "inputs": (padded * (len(schema.flat_hyper_names()) + 2) * 8, f"{padded:,} runs"),
        "benchmark set-up": _setup_bytes(exp.env, exp.env_kwargs, M, T),
    }
    name = f"{method}__ue{update_every}.npz"  # results.config_file
    return MemoryPlan(name, -(-chunk // n_devices), runs_text, per_run, host)


def _run_parts(static, M: int, N: int, T: int, f: int) -> dict[str, tuple[int, str, str]]:
    """{part: (bytes one run holds, the sizes it follows from, its kind)}: the parts of
    every run, then those of the components it uses (``planned_memory``)."""
    F, ue, U = static.features.n_features, static.update_every, static.n_updates
    cap, n_upd = static.history_capacity, static.n_samples_per_update
    parts = {
        "history": (
            cap * (M + N + 1) * f,
            f"[experiment] n_episodes = {static.n_episodes:,} (a history of {cap:,} "
            f"episodes) x (M + N + 1 = {M + N + 1}) floats",
            "state",
        ),
        "policy": (3 * (N * F + N * N) * f, f"N = {N:,} action dims x (F = {F:,} + N)", "state"),
        "training set": (
            3 * max(n_upd, ue) * (F + N + 2) * f,
            f"[algorithm] n_samples_per_update = {n_upd:,} x (F + N + 2 = {F + N + 2:,})",
            "work",
        ),
        "test grid": (
            2 * (T + ue) * (M + N + F + 2) * f,
            f"T = {T:,} test contexts + update_every = {ue:,} episodes x (M + N + F + 2)",
            "work",
        ),
    }
    if static.features.name == "nystroem":
        C = static.features.n_components
        text = f"[features] n_components = {C:,} (a C x C normaliser)"
        parts["features"] = ((C * C + C * M) * f, text, "state")
        parts["features' fit"] = (3 * C * C * f, text, "work")
    records = _component_parts(parts, static, M, N, f)
    parts["metrics"] = (
        ((U + 1) + U * records + T + N * F + N * N) * f,
        f"{U:,} updates x {records:,} records + T = {T:,} errors + the final policy",
        "output",
    )
    return parts


def _component_parts(parts: dict, static, M: int, N: int, f: int) -> int:
    """Add PUBSVE's, the SVR's, the arms' and the continuous selection's parts (where
    the run uses them) to ``parts``; return the scalars a run records per update."""
    from jcps import selection as selections
    from jcps.core import svr

    ue, cap, uses = static.update_every, static.history_capacity, static.uses
    records = 20  # scalars per update: the method's, PUBSVE's and the selection's
    if "pubsve" in uses:
        c, a = static.pubsve.capacity, static.pubsve.active_size
        text = f"[algorithm] pubsve_capacity = {c:,} + update_every = {ue:,}"
        parts["PUBSVE"] = (c * (M + 3) * f, text, "state")
        parts["PUBSVE's fit"] = (((c + ue) ** 2 + a * a) * f, f"{text}: a (C + ue)² kernel", "work")
    if "svr" in uses:
        n = min(static.svr.max_samples, cap)
        L = static.svr.landmarks if static.svr.landmarks >= 0 else svr.default_landmarks(M)
        text = (
            f"[algorithm] svr_max_samples = {static.svr.max_samples:,} (a reservoir of {n:,}) "
            f"x svr_landmarks = {L:,}" + (" (the exact kernel: n x n)" if L == 0 else "")
        )
        state = n * (M + 2) + L * M + (L + 1) ** 2
        support = static.pubsve.capacity if "pubsve" in uses else 0  # V̂ at every episode
        fit = (n * n if L == 0 else n * (L + 2) + 2 * (L + 1) ** 2) + cap * (L + 2 + support)
        parts["SVR"] = (state * f + 4 * n, text, "state")
        parts["SVR's fit"] = (fit * f, text + " and the history's rewards", "work")
    if "bandit" in uses and "continuous" not in uses:  # continuous reads D-UCB's γ, B, ξ only
        k = static.bandit.n_training_contexts
        K = _power(max(2, round(k ** (1.0 / M))), M)  # kernels.box_grid's arms
        records += 2 * K  # arm_counts, arm_rho per update
        text = f"[algorithm] n_training_contexts = {k:,} ({K:,} arms)"
        parts["arms"] = (K * (M + 6) * f, text, "state")
    if "continuous" in uses:
        c, L = static.continuous.candidates, static.continuous.memory
        text = f"[algorithm] continuous_candidates = {c:,} x continuous_memory = {L:,}"
        parts["continuous selection"] = (L * (M + 2) * f, text, "state")
        parts["continuous choice"] = ((c * L + c * (M + 2)) * f, text, "work")
    if not selections.get(static.context_selection).BATCHED:  # its episodes' scan
        parts["episodes"] = (ue * (M + N + 4) * f, f"update_every = {ue:,} episodes", "output")
    return records


def available_memory() -> tuple[int | None, str]:
    """(bytes a sweep may use on this machine now, where the figure comes from): the
    environment variable ``JCPS_MEMORY_BYTES`` where set (a budget of your own), else
    Linux's MemAvailable (free memory and the page cache the kernel can drop), else
    ``SC_PAGE_SIZE * SC_AVPHYS_PAGES`` (free pages only); (None, why) where unknown.

    Host memory, as a GPU's is not known before JAX starts its backend (which
    ``config.load`` must not do: ``jax.distributed.initialize`` comes later); the sweep
    checks the device's own limit once it runs (``sweep.start_experiment``)."""
    try:
        return machine.host_memory()
    except ValueError as err:
        raise ConfigError(str(err)) from None


def check_memory(exp: Experiment, n_devices: int = 1, device_limit: int | None = None) -> None:
    """Refuse ``exp`` where a configuration's planned memory (``planned_memory``) passes
    what this machine has: the device calls and the host's arrays together against the
    host's available memory (``available_memory``), or, given ``device_limit`` (a GPU's
    bytes), the device calls against it and the host's arrays against the host's. A
    budget set in ``JCPS_MEMORY_BYTES`` replaces both (the device calls and the host's
    arrays together against it).

    Raises:
        ConfigError: naming the configuration, the estimate, the memory it has, and
            the costliest part with the values it follows from.
    """
    host, how = available_memory()
    if host is None:
        return
    if how == "JCPS_MEMORY_BYTES":  # a budget of one's own: for everything, the device's too
        device_limit = None
    for method in exp.methods:
        for ue in exp.update_every:
            plan = planned_memory(exp, method, ue, n_devices)
            if device_limit is None:
                over = plan.device_bytes + plan.host_bytes > host
            else:
                over = plan.device_bytes > device_limit or plan.host_bytes > host
            if over:
                raise ConfigError(_memory_message(plan, host, how, device_limit))


def _memory_message(plan: MemoryPlan, host: int, how: str, device_limit: int | None) -> str:
    part, size, sizes = plan.largest_run_part()
    host_part, host_size, host_sizes = plan.largest_host_part()
    if device_limit is None:
        have = f"the {_bytes(host)} this machine has available ({how})"
    else:
        have = f"the device's {_bytes(device_limit)} (and the host's {_bytes(host)}, {how})"
    return (
        f"{plan.configuration} plans about {_bytes(plan.device_bytes)} per device call "
        f"({plan.runs_per_call:,} runs: {plan.runs_text}; {_bytes(plan.run_bytes)} a run, "
        f"most of it the {part}, {_bytes(size)}: {sizes}) and {_bytes(plan.host_bytes)} "
        f"on the host (most of it the {host_part}, {_bytes(host_size)}: {host_sizes}), "
        f"more than {have}. Lower these sizes, or set [experiment] max_batch (fewer "
        "runs per device call)"
    )


def _bytes(n: float) -> str:
    """1234567 -> '1.2 MB' (powers of 1000, as the error's scale is what matters)."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000:
            return f"{int(n)} B" if unit == "B" else f"{n:.3g} {unit}"
        n = n / 1000 if unit != "PB" else n
    return f"{n:,.0f} PB"


# --- command-line overrides of any table's key: --set section.key=value -------------


def parse_assignment(text: str) -> tuple[str, Any]:
    """``--set``'s ``KEY=VALUE``: the key as written, the value as a TOML literal (``4``,
    ``0.5``, ``[0.1, 0.2]``, ``"x"``, ``true``), else as the text itself (a string:
    ``dtype=float64``). Raises ConfigError where ``=`` or the key is missing."""
    key, eq, value = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise ConfigError(
            f"--set {text!r}: write KEY=VALUE, e.g. --set n_runs=4 or --set hyper.epsilon=0.5"
        )
    try:
        return key, tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return key, value.strip()


def apply_sets(
    data: dict, profile: str | None, sets: dict[str, Any], source: str = "<toml>"
) -> tuple[dict, dict]:
    """``sets`` ({"section.key": value}; a bare key is an [experiment] key) applied to a
    copy of the parsed file. Returns (the data, the [experiment] overrides, which win
    over the profile's as ``--runs`` does). A set key wins over the profile's too: an
    [algorithm] or [grid] key is dropped from ``[profile.X.algorithm]`` /
    ``[profile.X.grid]``, and a [hyper] key from the [grid] tables as well
    (``hyper.epsilon=0.5`` runs ε = 0.5 alone). Unknown keys are errors with the
    closest known key (the tables' own keys are checked by ``parse``)."""
    data = copy.deepcopy(data)
    overrides: dict[str, Any] = {}
    profiles = data.get("profile") if isinstance(data.get("profile"), dict) else {}
    chosen = profiles.get(profile) if isinstance(profiles.get(profile), dict) else {}
    for key, value in sets.items():
        section, dot, name = key.partition(".")
        if not dot:
            section, name = "experiment", key
        if section not in SET_SECTIONS or not name:
            raise ConfigError(f"--set {key}: {_set_hint(key, section)}")
        if section == "experiment":
            if name not in _EXPERIMENT_KEYS:
                raise ConfigError(f"--set {key}: {_set_hint(key, section)}")
            overrides[name] = value
            continue
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [{section}] must be a table, got {table!r}")
        table[name] = value
        drop = {"algorithm": ("algorithm",), "grid": ("grid",), "hyper": ("grid",)}
        for sub in drop.get(section, ()):
            for holder in (chosen, data if section == "hyper" else {}):
                if isinstance(holder.get(sub), dict):
                    holder[sub].pop(name, None)
    return data, overrides


def _set_hint(key: str, section: str) -> str:
    """What a bad ``--set`` key should have been: the sections, the closest keys."""
    known = {
        "experiment": _EXPERIMENT_KEYS,
        "features": _FEATURE_KEYS,
        "algorithm": _algorithm_keys(),
        "hyper": _hyper_keys(),
        "grid": [*_hyper_keys(), "update_every"],
    }
    qualified = [f"{s}.{k}" for s, keys in known.items() if s != "experiment" for k in keys]
    exact = [q for q in qualified if q.partition(".")[2] == key]
    guess = (
        f" (did you mean {' or '.join(exact)}?)"
        if exact
        else _closest(key, [*_EXPERIMENT_KEYS, *qualified])
    )
    return (
        f"no such key{guess}; write KEY=VALUE with KEY an [experiment] key or "
        f"SECTION.KEY, SECTION one of {', '.join(SET_SECTIONS)}"
    )
