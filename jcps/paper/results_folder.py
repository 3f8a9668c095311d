"""One results folder as the report reads it: ``Experiment`` (its manifest, its arrays
per summary row and the selection protocol's picks). Plain NumPy; nothing is computed
here but the lookup of a row's runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.experiment import results


class Experiment:
    """One results folder: its manifest, arrays and the selection protocol's picks."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.manifest, self.runs = results.load_runs(self.folder)
        self.cfg = self.manifest["config"]
        self.rows = results.summarise(self.manifest, self.runs)
        self.traced = [k for k in self.cfg["grid"] if k != "update_every"]
        self.floor = self.manifest["error_floor"]  # errors below it are rounding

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
        """Why the grid cannot be tested (a method without results, or results that
        predate the current solvers: ``python -m jcps.sweep --verify``), or None."""
        stale = self.provenance().get("stale")
        if stale:
            return f"stale results (computed with older solvers): {', '.join(stale)}"
        absent = [m for m in ("creps", "acreps") if self.best(m) is None]
        if absent:
            done = self.provenance()["configurations"]
            return f"no {' or '.join(absent)} results yet ({done} configurations done)"
        return None

    def best(self, method: str) -> dict | None:
        return next((r for r in self.rows if r["method"] == method and r["best"]), None)

    def method_rows(self, method: str) -> list[dict]:
        return [r for r in self.rows if r["method"] == method]

    def describe(self, row: dict) -> str:
        parts = [f"update every {row['update_every']}"]
        parts += [f"{'ε' if k == 'epsilon' else k} = {row[k]:g}" for k in self.traced]
        return f"{row['method']} (" + ", ".join(parts) + ")"

    def provenance(self) -> dict:
        return results.provenance(self.manifest)
