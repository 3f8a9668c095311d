"""One results folder as the report reads it: ``Experiment`` (its manifest, its arrays
per summary row and the selection protocol's picks, and what keeps its claims from
being tested: missing, unreadable or non-finite results), and the provenance of a
folder as the report states it (``folder_provenance``: the manifest's record with the
configuration files counted as read). Plain NumPy; nothing is computed here but the
lookup of a row's runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.experiment import results

GRID_METHODS = ("creps", "acreps")  # the methods every grid experiment compares


class Experiment:
    """One results folder: its manifest, arrays and the selection protocol's picks."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.manifest, self.runs = results.load_runs(self.folder)
        self.cfg = self.manifest["config"]
        self.rows = results.summarise(self.manifest, self.runs)
        self.traced = [k for k in self.cfg["grid"] if k != "update_every"]
        self.floor = self.manifest["error_floor"]  # errors below it are rounding
        self.files = self.manifest["files"]  # expected, read, missing, unreadable

    def curve(self, row: dict) -> tuple[np.ndarray, np.ndarray]:
        """(test errors [R, T], episodes [T]) of one summary row."""
        arr = self.runs[(row["method"], row["update_every"])]
        return arr["test_error"][self.index(row)], arr["episodes"]

    def array(self, row: dict, name: str) -> np.ndarray:
        return self.runs[(row["method"], row["update_every"])][name][self.index(row)]

    def index(self, row: dict) -> int:
        arr = self.runs[(row["method"], row["update_every"])]
        match = np.ones(arr["test_error"].shape[0], bool)
        for k in self.traced:
            match &= np.asarray(arr[k]) == row[k]
        return int(np.flatnonzero(match)[0])

    def missing(self) -> str | None:
        """Why the grid cannot be tested, or None: ``blocked``, or ``problems`` of
        C-REPS's and aC-REPS's results (every grid claim but each method's best
        configuration reads the selection over all their configurations)."""
        if blocked := self.blocked():
            return blocked
        problem = self.problems(GRID_METHODS)
        return f"incomplete results: {problem}" if problem else None

    def blocked(self) -> str | None:
        """Why no claim of the grid can be tested, or None: results that predate the
        current solvers (``python -m jcps.sweep --verify``) or a method without
        results."""
        stale = self.provenance().get("stale")
        if stale:
            return f"stale results (computed with older solvers): {', '.join(stale)}"
        absent = [m for m in GRID_METHODS if not self.method_rows(m)]
        if absent:
            problem = self.problems(GRID_METHODS)
            done = f"({self.provenance()['configurations']} configurations done)"
            return f"no {' or '.join(absent)} results yet " + (f"({problem})" if problem else done)
        return None

    def problems(self, methods: tuple[str, ...] | None = None) -> str | None:
        """What the results of ``methods`` (default: all) lack, or None: configuration
        files missing or unreadable (by name; a pick among the rest would pass for the
        grid's), or test errors that are not finite (runs that broke down)."""
        notes = []
        if note := results.files_note(self.files, methods):
            notes.append(note)
        if bad := self.nonfinite(methods):
            notes.append("non-finite test errors in " + ", ".join(bad))
        return "; ".join(notes) or None

    def nonfinite(self, methods: tuple[str, ...] | None = None) -> list[str]:
        """Every configuration of ``methods`` with NaN or ±inf test errors, described
        with its file and count."""
        out = []
        for r in self.rows:
            if methods is not None and r["method"] not in methods:
                continue
            err, _ = self.curve(r)
            if n := int(np.sum(~np.isfinite(err))):
                name = results.config_file(r["method"], r["update_every"])
                out.append(f"{self.describe(r)} ({name}: {n} of {_values(err.size)})")
        return out

    def best(self, method: str) -> dict | None:
        return next((r for r in self.rows if r["method"] == method and r["best"]), None)

    def method_rows(self, method: str) -> list[dict]:
        return [r for r in self.rows if r["method"] == method]

    def describe(self, row: dict) -> str:
        parts = [f"update every {row['update_every']}"]
        parts += [f"{'ε' if k == 'epsilon' else k} = {row[k]:g}" for k in self.traced]
        return f"{row['method']} (" + ", ".join(parts) + ")"

    def provenance(self) -> dict:
        return folder_provenance(self.manifest, self.runs)


def input_problem(
    manifest: dict, runs: dict, methods: tuple[str, ...], metrics: tuple[str, ...]
) -> str | None:
    """What keeps a claim that reads ``metrics`` of the configurations ``methods`` of
    a folder (read by ``results.load_runs``) from being tested, or None: their files
    missing or unreadable, or non-finite values of those metrics."""
    notes = []
    if note := results.files_note(manifest["files"], methods):
        notes.append(note)
    mine = {k: v for k, v in runs.items() if k[0] in methods}
    for metric in metrics:
        if bad := results.nonfinite(mine, metric):
            listed = ", ".join(f"{k} ({_values(n)})" for k, n in bad.items())
            notes.append(f"non-finite {metric} in {listed}")
    return "; ".join(notes) or None


def folder_provenance(manifest: dict, runs: dict) -> dict:
    """``results.provenance`` of a folder read by ``results.load_runs``, with its
    configurations counted as files read (not as manifest entries: an entry outlives
    its deleted file) of those the manifest lists, and, where there are any, the
    ``missing`` and ``unreadable`` files and the files with ``nonfinite`` test errors
    (``{name: count}``)."""
    p = results.provenance(manifest)
    files = manifest["files"]
    p["configurations"] = f"{len(files['read'])} of {len(files['expected'])}"
    if files["missing"]:
        p["missing"] = list(files["missing"])
    if files["unreadable"]:
        p["unreadable"] = dict(files["unreadable"])
    if bad := results.nonfinite(runs):
        p["nonfinite"] = bad
    return p


def files_line(p: dict) -> str | None:
    """The missing, unreadable and non-finite files of ``folder_provenance``, in words
    (None where there are none)."""
    parts = []
    if p.get("missing"):
        parts.append("MISSING: " + ", ".join(p["missing"]))
    if p.get("unreadable"):
        parts.append("UNREADABLE: " + ", ".join(f"{k} ({v})" for k, v in p["unreadable"].items()))
    if p.get("nonfinite"):
        bad = ", ".join(f"{k} ({_values(n)})" for k, n in p["nonfinite"].items())
        parts.append("NON-FINITE test errors: " + bad)
    return "; ".join(parts) or None


def _values(n: int) -> str:
    return f"{n} value" + "s" * (n != 1)
