"""The results format: the only contract between the sweep and the figures.

A results folder holds
- ``manifest.json``: resolved config, git commit, package versions, device, times;
- ``<method>__ue<update_every>.npz``: one file per compiled configuration, with
  ``test_error`` [G, R, U+1] (G grid points, R runs), ``episodes`` [U+1], one
  array per traced grid key [G], the other metrics [G, R, U] and the final
  policies ``W`` [G, R, N, F] and ``Sigma`` [G, R, N, N];
- ``summary.csv``: one tidy row per (method, configuration);
- extras an environment provides (``landscape.npz``).

Every file is written atomically (a temporary file in the same folder, then
``os.replace``), so an interrupted sweep never leaves a half-written file; but a
folder may still be partial (a sweep still running or killed, a file deleted or
copied short), so reading one says so: ``load_runs`` records in
``manifest["files"]`` which of the configurations the manifest lists (methods ×
update_every) were read, which are missing and which are unreadable (and why),
``files_note`` says it in words, and ``load`` refuses a partial folder unless asked
(``partial=True``). A manifest or a configuration file that cannot be read raises a
ValueError that names it (``read_manifest``, ``read_npz``). The
best-configuration protocol on these arrays is ``jcps.experiment.protocol``, the text
of a manifest's record ``jcps.experiment.provenance`` (both re-exported here).
Plain NumPy: importing this module does not import JAX.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from jcps.core.files import (  # noqa: F401  (the results format's I/O, re-exported)
    atomic_write_bytes,
    load_json,
    load_npz,
    save_csv,
    save_json,
    save_npz,
)

# The selection protocol and the provenance text lived here: still importable from
# here (the figures and the report read them as ``results.X``).
from jcps.experiment import names
from jcps.experiment.protocol import (  # noqa: F401  (re-exported)
    BOOT_SEED,
    FLOOR_ULPS,
    LOG_FLOOR,
    N_BOOT,
    best_configuration,
    chosen_index,
    config_rows,
    error_floor,
    log_auc,
    pick_stability,
    select,
    summarise,
)
from jcps.experiment.provenance import (  # noqa: F401  (re-exported)
    code_note,
    commit_note,
    provenance,
    provenance_line,
    written_note,
)


def config_file(method: str, update_every: int) -> str:
    return f"{method}__ue{update_every}.npz"


def file_method(name: str) -> str:
    """The configuration (method) of a file name: ``creps+active__ue200.npz`` →
    ``creps+active``."""
    return name.rsplit("__ue", 1)[0]


class UnreadableResults(ValueError):
    """A manifest or a results file that cannot be read: "<path>: <reason>"."""

    def __init__(self, path: Path, reason: str):
        super().__init__(path, reason)  # both in args: it pickles (figure workers)
        self.path, self.reason = Path(path), reason

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


class PartialResultsWarning(UserWarning):
    """``load(partial=True)`` read a folder that lacks some of its configurations."""


def read_manifest(path: Path) -> dict:
    """A results folder's ``manifest.json``, checked for what every reader needs.

    Raises ``UnreadableResults`` (a ValueError) naming the file where it is no JSON
    (cut short, garbled), no JSON object, or lacks ``config.methods`` (a list of
    names) or ``config.grid.update_every`` (a list of integers); FileNotFoundError
    where it is not there.
    """
    path = Path(path)
    try:
        manifest = json.loads(path.read_bytes())
    except json.JSONDecodeError as err:
        raise UnreadableResults(
            path,
            f"not valid JSON ({err.msg} at line {err.lineno} column {err.colno}): "
            "a manifest cut short or garbled",
        ) from err
    except UnicodeDecodeError as err:  # binary garbage (json.loads detects the encoding)
        raise UnreadableResults(path, f"not valid JSON (not UTF-8 text: {err.reason})") from err
    if not isinstance(manifest, dict):
        raise UnreadableResults(
            path, f"a manifest is a JSON object; this one is a {type(manifest).__name__}"
        )
    cfg = manifest.get("config")
    if not isinstance(cfg, dict):
        raise UnreadableResults(path, "the manifest has no 'config' object")
    methods = cfg.get("methods")
    if not isinstance(methods, list) or not all(isinstance(m, str) for m in methods):
        raise UnreadableResults(path, f"config.methods must be a list of names, not {methods!r}")
    grid = cfg.get("grid")
    ues = grid.get("update_every") if isinstance(grid, dict) else None
    ok = isinstance(ues, list) and all(isinstance(u, int) and not isinstance(u, bool) for u in ues)
    if not ok:
        raise UnreadableResults(
            path, f"config.grid.update_every must be a list of integers, not {ues!r}"
        )
    return manifest


def read_npz(path: Path, grid_keys: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """One configuration's arrays, checked: ``test_error`` [G, R, T], ``episodes`` [T]
    and each of ``grid_keys`` [G].

    Raises ``UnreadableResults`` (a ValueError) naming the file and what is wrong
    where it is no npz (cut short, garbled: zipfile, zlib and NumPy raise a dozen
    kinds of error on such bytes, none naming the file) or lacks those arrays;
    FileNotFoundError where it is not there.
    """
    path = Path(path)
    try:
        arrays = load_npz(path)
    except FileNotFoundError:
        raise
    except Exception as err:  # any failure to decode: the file is unreadable
        raise UnreadableResults(path, f"not a readable npz: {type(err).__name__}: {err}") from err
    test_error = arrays.get("test_error")
    if test_error is None or np.ndim(test_error) != 3:
        shape = "absent" if test_error is None else f"of shape {np.shape(test_error)}"
        raise UnreadableResults(path, f"test_error is {shape}; a results file has it [G, R, T]")
    G, _, T = test_error.shape
    if np.shape(arrays.get("episodes")) != (T,):
        raise UnreadableResults(
            path,
            f"episodes has shape {np.shape(arrays.get('episodes'))}, test_error "
            f"{test_error.shape}: they must agree on the {T} evaluations",
        )
    for k in grid_keys:
        if np.shape(arrays.get(k)) != (G,):
            raise UnreadableResults(
                path,
                f"grid key {k!r} has shape {np.shape(arrays.get(k))}, not ({G},) (one "
                "value per grid point of test_error)",
            )
    return arrays


def load_runs(folder: Path) -> tuple[dict, dict[tuple[str, int], dict[str, np.ndarray]]]:
    """The manifest and the arrays of every configuration of a results folder that is
    there and readable.

    A folder may be partial: ``manifest["files"]`` (added here, not stored) records
    ``expected`` (the file of every configuration the manifest lists, methods ×
    update_every), ``read``, ``missing`` and ``unreadable`` ({name: why}); where
    ``read`` is not ``expected`` the caller decides (``files_note`` says it in words;
    ``load`` raises, the report does not test the claims those files feed). Raises
    ``UnreadableResults`` naming the file where the manifest, or
    ``test_contexts.npz``, cannot be read.
    """
    folder = Path(folder)
    manifest = read_manifest(folder / "manifest.json")
    cfg = manifest["config"]
    grid_keys = tuple(k for k in cfg["grid"] if k != "update_every")
    scale = 1.0
    if (folder / "test_contexts.npz").exists():
        try:
            scale = float(np.max(np.abs(load_npz(folder / "test_contexts.npz")["V"])))
        except Exception as err:  # as in read_npz
            reason = f"not a readable npz: {type(err).__name__}: {err}"
            raise UnreadableResults(folder / "test_contexts.npz", reason) from err
    manifest["error_floor"] = error_floor(cfg.get("dtype", "float32"), scale)  # not stored
    runs = {}
    files = {"expected": [], "read": [], "missing": [], "unreadable": {}}
    for method in cfg["methods"]:
        for ue in cfg["grid"]["update_every"]:
            name = config_file(method, ue)
            files["expected"].append(name)
            if not (folder / name).exists():
                files["missing"].append(name)
                continue
            try:
                runs[(method, ue)] = read_npz(folder / name, grid_keys)
            except UnreadableResults as err:
                files["unreadable"][name] = err.reason
                continue
            files["read"].append(name)
    manifest["files"] = files  # not stored
    return manifest, runs


def files_note(files: dict, methods: tuple[str, ...] | None = None) -> str | None:
    """``load_runs``'s record in words, or None where every expected file was read:
    "4 of 6 configurations read; missing: a.npz, b.npz; unreadable: c.npz (why)".
    ``methods``: only the files of those configurations count."""
    keep = lambda name: methods is None or file_method(name) in methods  # noqa: E731
    expected = [n for n in files["expected"] if keep(n)]
    missing = [n for n in files["missing"] if keep(n)]
    unreadable = {n: why for n, why in files["unreadable"].items() if keep(n)}
    if not missing and not unreadable:
        return None
    read = len(expected) - len(missing) - len(unreadable)
    parts = [f"{read} of {len(expected)} configurations read"]
    if missing:
        parts.append("missing: " + ", ".join(missing))
    if unreadable:
        parts.append("unreadable: " + ", ".join(f"{n} ({why})" for n, why in unreadable.items()))
    return "; ".join(parts)


def nonfinite(runs: dict, metric: str = "test_error") -> dict[str, int]:
    """{file name: how many of its ``metric`` values are NaN or ±inf}, for the files
    that have any (runs that broke down: no statistic or pick may read them)."""
    out = {}
    for (method, ue), arrays in runs.items():
        if metric in arrays:
            n = int(np.sum(~np.isfinite(np.asarray(arrays[metric], float))))
            if n:
                out[config_file(method, ue)] = n
    return out


def load(folder: Path, metric: str = "test_error", partial: bool = False):
    """A results folder as one tidy long table: a row per method × configuration × run
    × evaluation.

    A partial folder (a configuration file the manifest lists is missing or
    unreadable) raises ValueError naming the files: a table of what is there would
    pass for the whole grid. With ``partial=True`` the table holds the configurations
    that were read and a ``PartialResultsWarning`` names those that were not (the
    record itself: ``load_runs(folder)[0]["files"]``).

    Columns: ``method`` and ``selection`` (the context selection: two axes;
    ``configuration`` is their joint name, ``creps+active``, as in the file names),
    ``update_every``, one per grid key of the experiment (e.g. ``epsilon``), ``run``,
    ``episode`` and ``metric``'s value (column named after it).
    ``test_error`` is evaluated before the first update and after each (docs/algorithms.md §8), so
    the final errors are the rows at the largest episode; a per-update metric
    (``kl``, ``eta``, ``ess``, …) gets the episode at the end of its update.

    Returns a ``pandas.DataFrame`` where pandas is installed, else a dict of NumPy
    columns of equal length.

    Example:
        >>> t = load("results/paper/catapult")  # doctest: +SKIP
        >>> final = t[t.episode == t.episode.max()]  # doctest: +SKIP
    """
    manifest, runs = load_runs(folder)
    if note := files_note(manifest["files"]):
        if not partial:
            raise ValueError(
                f"{folder}: a partial results folder ({note}); pass partial=True to load "
                "the configurations that were read"
            )
        warnings.warn(f"{folder}: {note}; the table holds the rest", PartialResultsWarning, 2)
    grid_keys = [k for k in manifest["config"]["grid"] if k != "update_every"]
    parts: dict[str, list[np.ndarray]] = {}
    for (method, ue), arrays in runs.items():
        if metric not in arrays:
            known = sorted(k for k, v in arrays.items() if np.ndim(v) == 3)
            raise ValueError(
                f"{folder}: no metric {metric!r} in {config_file(method, ue)}; its metrics: {known}"
            )
        value = np.asarray(arrays[metric])
        episodes = np.asarray(arrays["episodes"])
        if value.ndim != 3 or value.shape[2] not in (len(episodes), len(episodes) - 1):
            raise ValueError(
                f"{folder}: {metric!r} has shape {value.shape}; load() takes metrics of "
                "shape [configurations, runs, evaluations or updates]"
            )
        if value.shape[2] == len(episodes) - 1:  # one per update: the episode it ends at
            episodes = episodes[1:]
        G, R, E = value.shape
        base, chosen = names.split(method)
        columns = {
            "configuration": np.full(G * R * E, method),
            "method": np.full(G * R * E, base),
            "selection": np.full(G * R * E, chosen),
            "update_every": np.full(G * R * E, ue),
            **{k: np.repeat(np.asarray(arrays[k]), R * E) for k in grid_keys},
            "run": np.tile(np.repeat(np.arange(R), E), G),
            "episode": np.tile(episodes, G * R),
            metric: value.reshape(-1),
        }
        for k, v in columns.items():
            parts.setdefault(k, []).append(v)
    table = {k: np.concatenate(v) for k, v in parts.items()}
    try:
        import pandas
    except ModuleNotFoundError:
        return table
    return pandas.DataFrame(table)
