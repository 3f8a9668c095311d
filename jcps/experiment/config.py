"""Experiment files: TOML in, a validated, resolved ``Experiment`` out.

The TOML file is the single source of truth of a sweep. Every key is checked
(name, type, range) before anything is compiled, and the error names the key.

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

import dataclasses
import itertools
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jcps import envs, methods, selection
from jcps.core.features import FEATURE_NAMES, FeatureSpec
from jcps.engine import runner, schema
from jcps.experiment import names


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
            raise ConfigError(f"unknown key [{where}] {key}; known keys: {sorted(schema)}")
        out[key] = _check_type(where, key, value, schema[key])
    return out


def _env_parameters(name: str) -> dict[str, Any]:
    """Keyword arguments the benchmark's ``make`` accepts, with their defaults."""
    import importlib
    import inspect

    module = importlib.import_module(envs.ENVS[name])
    return {k: p.default for k, p in inspect.signature(module.make).parameters.items()}


def load(path: str | Path, profile: str | None = None, **overrides) -> Experiment:
    """Read, validate and resolve an experiment file.

    Args:
        path: the TOML file.
        profile: a ``[profile.<name>]`` table whose keys override [experiment].
        overrides: final overrides of [experiment] keys (``n_runs``, ``n_episodes``,
            ``chosen_at``), e.g. from the command line; None values are ignored.

    Raises:
        ConfigError: naming the offending key, before anything is compiled.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"experiment file {path} does not exist") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path} is not valid TOML: {err}") from None
    experiment = parse(data, profile=profile, source=str(path), **overrides)
    # Every other profile of the file is checked too: a bad [profile.paper] value
    # should not wait for the day someone runs it.
    for other in data.get("profile", {}) if isinstance(data.get("profile"), dict) else ():
        if other != profile:
            try:
                parse(data, profile=other, source=str(path))
            except ConfigError as err:
                raise ConfigError(f"[profile.{other}]: {err}") from None
    return experiment


def parse(data: dict, profile: str | None = None, source: str = "<toml>", **overrides):
    """Validate and resolve already-parsed TOML data (see ``load``)."""
    for key in data:
        if key not in _SECTIONS:
            raise ConfigError(f"{source}: unknown section [{key}]; known: {list(_SECTIONS)}")
    exp, profile_algorithm, profile_grid = _experiment_table(data, profile, source, overrides)
    configs = _configuration_names(exp.get("methods", ["creps"]), exp.get("context_selection"))
    env_kwargs, spec = _env_and_features(data, exp["env"], source)
    algorithm = _section(data, "algorithm", _algorithm_keys())
    algorithm |= _section({"algorithm": profile_algorithm}, "algorithm", _algorithm_keys())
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
                f"{source}: no [profile.{profile}] table; profiles: {sorted(profiles)}"
            )
        table = dict(_section(profiles, profile, None))
        profile_algorithm = table.pop("algorithm", {})
        profile_grid = table.pop("grid", {})
        exp |= _section({profile: table}, profile, _EXPERIMENT_KEYS)
    for key, value in overrides.items():
        if value is not None:
            exp[key] = _check_type("command line", key, value, _EXPERIMENT_KEYS[key])
    for key in ("name", "env", "n_runs", "n_episodes"):
        if key not in exp:
            raise ConfigError(f"{source}: [experiment] {key} is required")
    if exp["env"] not in envs.ENVS:
        raise ConfigError(
            f"[experiment] env: unknown environment {exp['env']!r}; {list(envs.ENVS)}"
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


def _env_and_features(data: dict, env: str, source: str) -> tuple[dict, FeatureSpec]:
    """[env] checked against the benchmark's ``make`` and [features] for its contexts."""
    feats = _section(data, "features", _FEATURE_KEYS)
    if "name" not in feats:
        raise ConfigError(f"{source}: [features] name is required; one of {FEATURE_NAMES}")
    env_kwargs = _section(data, "env", None)
    known_env = _env_parameters(env)
    for key, value in env_kwargs.items():
        if key not in known_env:
            raise ConfigError(f"unknown key [env] {key} for {env}; known keys: {sorted(known_env)}")
        default = known_env[key]
        if isinstance(default, int | float | str) and not isinstance(default, bool):
            kind = float if isinstance(default, float) else type(default)
            env_kwargs[key] = _check_type("env", key, value, kind)
    try:
        spec = FeatureSpec(n_context_dims=envs.context_dims(env, **env_kwargs), **feats)
    except ValueError as err:
        raise ConfigError(f"[features] {err}") from None
    return env_kwargs, spec


def _grid(grid_raw: dict, n_episodes: int, hyper: dict):
    """[grid]: update_every (static) and traced lists, every grid point validated."""
    update_every = grid_raw.pop("update_every", [200])
    if not isinstance(update_every, list):
        update_every = [update_every]
    grid: dict[str, tuple[float, ...]] = {}
    for key, values in grid_raw.items():
        if key not in _hyper_keys():
            raise ConfigError(
                f"unknown key [grid] {key}; grid keys: update_every and {list(_hyper_keys())}"
            )
        if not isinstance(values, list):
            values = [values]
        grid[key] = tuple(_check_type("grid", key, v, float) for v in values)
    for key, values in {"update_every": update_every, **grid}.items():
        if len(values) == 0:
            raise ConfigError(f"[grid] {key} is empty: nothing to run")
    for ue in update_every:
        _check_type("grid", "update_every", ue, int)
        if ue < 1:
            raise ConfigError(f"[grid] update_every must be >= 1, got {ue}")
        if n_episodes % ue:
            raise ConfigError(
                f"[experiment] n_episodes = {n_episodes} is not a multiple of "
                f"[grid] update_every = {ue}: a run updates after every {ue} episodes"
            )
    # Traced values: validate every grid point now (the error names the key).
    for point in [{}] + [
        dict(zip(grid, v, strict=True)) for v in itertools.product(*grid.values())
    ]:
        try:
            schema.check_hyper(schema.make_hyper(**(hyper | point)))
        except ValueError as err:
            raise ConfigError(f"[hyper]/[grid] {err}") from None
    return tuple(update_every), grid
