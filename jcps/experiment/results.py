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
``os.replace``), so an interrupted sweep never leaves a half-written file. The
best-configuration protocol on these arrays is ``jcps.experiment.protocol``, the text
of a manifest's record ``jcps.experiment.provenance`` (both re-exported here).
Plain NumPy: importing this module does not import JAX.
"""

from __future__ import annotations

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
    commit_note,
    provenance,
    provenance_line,
    written_note,
)


def config_file(method: str, update_every: int) -> str:
    return f"{method}__ue{update_every}.npz"


def load_runs(folder: Path) -> tuple[dict, dict[tuple[str, int], dict[str, np.ndarray]]]:
    """The manifest and every configuration's arrays of a results folder."""
    folder = Path(folder)
    manifest = load_json(folder / "manifest.json")
    cfg = manifest["config"]
    scale = 1.0
    if (folder / "test_contexts.npz").exists():
        scale = float(np.max(np.abs(load_npz(folder / "test_contexts.npz")["V"])))
    manifest["error_floor"] = error_floor(cfg.get("dtype", "float32"), scale)  # not stored
    runs = {}
    for method in cfg["methods"]:
        for ue in cfg["grid"]["update_every"]:
            f = folder / config_file(method, ue)
            if f.exists():
                runs[(method, ue)] = load_npz(f)
    return manifest, runs


def load(folder: Path, metric: str = "test_error"):
    """A results folder as one tidy long table: a row per method × configuration × run
    × evaluation.

    Columns: ``method`` and ``selection`` (the context selection: two axes;
    ``configuration`` is their joint name, ``creps+active``, as in the file names),
    ``update_every``, one per grid key of the experiment (e.g. ``epsilon``), ``run``,
    ``episode`` and ``metric``'s value (column named after it).
    ``test_error`` is evaluated before the first update and after each (SPEC §8), so
    the final errors are the rows at the largest episode; a per-update metric
    (``kl``, ``eta``, ``ess``, …) gets the episode at the end of its update.

    Returns a ``pandas.DataFrame`` where pandas is installed, else a dict of NumPy
    columns of equal length.

    Example:
        >>> t = load("results/paper/catapult")  # doctest: +SKIP
        >>> final = t[t.episode == t.episode.max()]  # doctest: +SKIP
    """
    manifest, runs = load_runs(folder)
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
