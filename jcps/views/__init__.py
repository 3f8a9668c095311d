"""Views of any results folder a sweep wrote (``python -m jcps.sweep X.toml --out DIR``):
``plot`` (learning curves and final errors per test context, PNG and PDF) and
``summary`` (a Markdown and JSON summary of one folder or a root of several, with
paired tests). The paper's own figures and report are ``jcps.paper``; these views
know nothing about the paper's experiments.

This module reads a folder for both (``read``): the manifest, the configuration files
present so far (a sweep still running has written only some) and those missing, and
the configurations' labels from the manifest's config. Results are read through
``jcps.experiment.results`` and ``jcps.experiment.protocol`` only: plain NumPy, no JAX.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jcps.experiment import names, protocol, results

# The grid keys' symbols in labels, as the paper's tables write them (the components'
# own labels, ``engine.schema.labels``, import their modules and so JAX).
SYMBOLS = {"epsilon": "ε"}
# Arrays of a configuration file that are no per-evaluation or per-update metric.
NOT_METRICS = {"final_context_errors"}


class FolderError(ValueError):
    """A folder that cannot be read as results, or a request it cannot answer."""


class Folder(NamedTuple):
    path: Path
    manifest: dict  # with "error_floor" (results.load_runs)
    runs: dict  # {(configuration, update_every): {name: array}}, the files present
    missing: list[str]  # configuration files the manifest's config lists but not written

    @property
    def config(self) -> dict:
        return self.manifest["config"]

    @property
    def traced(self) -> list[str]:
        return [k for k in self.config["grid"] if k != "update_every"]

    @property
    def floor(self) -> float:
        return float(self.manifest["error_floor"])

    @property
    def n_expected(self) -> int:
        return len(self.config["methods"]) * len(self.config["grid"]["update_every"])


def read(folder: str | Path) -> Folder:
    """A results folder: its manifest and the configuration files written so far.

    Raises FolderError naming the folder where it holds no ``manifest.json``."""
    path = Path(folder)
    if not (path / "manifest.json").is_file():
        what = "does not exist" if not path.exists() else "has no manifest.json"
        raise FolderError(
            f"{path} {what}: not a results folder (python -m jcps.sweep X.toml --out "
            f"{path} writes its manifest when its first configuration is done)"
        )
    try:
        manifest, runs = results.load_runs(path)
    except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile) as err:
        # a garbled manifest, or a file cut short by a copy (a sweep writes atomically)
        raise FolderError(f"{path}: cannot be read as a results folder: {err!r}") from err
    cfg = manifest["config"]
    expected = [
        results.config_file(m, ue) for m in cfg["methods"] for ue in cfg["grid"]["update_every"]
    ]
    present = {results.config_file(m, ue) for m, ue in runs}
    return Folder(path, manifest, runs, [f for f in expected if f not in present])


def missing_note(view: Folder) -> str | None:
    """ "2 of 4 configuration files; missing: a.npz, b.npz …", or None when complete."""
    if not view.missing:
        return None
    done = view.n_expected - len(view.missing)
    # where results.load_runs records why a file it found was not read (not stored)
    unreadable = view.manifest.get("files", {}).get("unreadable", {})
    listed = [f"{f} (unreadable: {unreadable[f]})" if f in unreadable else f for f in view.missing]
    return (
        f"incomplete: {done} of {view.n_expected} configuration files; missing (a sweep "
        f"still running, or not run): {', '.join(listed)}"
    )


def varying(view: Folder) -> list[str]:
    """The grid keys (update_every included) with more than one value: those that
    tell the configurations of one method apart."""
    return [k for k, v in view.config["grid"].items() if len(v) > 1]


def setting(key: str, value) -> str:
    if key == "update_every":
        return f"update every {int(value)}"
    return f"{SYMBOLS.get(key, key)} = {value:g}"


def label(view: Folder, row: dict) -> str:
    """A configuration's label: its method (and context selection), then the grid
    values that vary in this folder (``aC-REPS, ε = 0.5``)."""
    parts = [names.label(row["method"])]
    parts += [setting(k, row[k]) for k in varying(view)]
    return ", ".join(parts)


def fixed(view: Folder) -> str:
    """The grid values every configuration shares (``update every 50``), for titles."""
    grid = view.config["grid"]
    return ", ".join(setting(k, v[0]) for k, v in grid.items() if len(v) == 1)


def configurations(view: Folder):
    """Every configuration present: ``(row, arrays of its file, grid index)``, the row
    as ``protocol.config_rows`` gives it (``method`` is the configuration's name)."""
    for row, _err, _ep, g in protocol.config_rows(view.manifest, view.runs):
        yield row, view.runs[(row["method"], row["update_every"])], g


def metrics(view: Folder) -> list[str]:
    """The names of the per-evaluation ([G, R, E]) and per-update ([G, R, E − 1])
    metrics of the files present."""
    out = set()
    for arrays in view.runs.values():
        n = len(arrays["episodes"])
        for k, v in arrays.items():
            if k not in NOT_METRICS and np.ndim(v) == 3 and np.shape(v)[2] in (n, n - 1):
                out.add(k)
    return sorted(out)


def describe(view: Folder) -> str:
    """One line: the experiment, its scale and the settings shared by all."""
    cfg = view.config
    line = f"{cfg['name']}: {cfg['env']}, {cfg['n_runs']} runs × {cfg['n_episodes']:,} episodes"
    if shared := fixed(view):
        line += f", {shared}"
    return line
