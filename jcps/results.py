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
``os.replace``), so an interrupted sweep never leaves a half-written file.
Plain NumPy: importing this module does not import JAX.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_npz(path: Path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def save_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, default=_jsonable) + "\n").encode())


def load_json(path: Path):
    return json.loads(Path(path).read_text())


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def save_csv(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    if rows:
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def config_file(method: str, update_every: int) -> str:
    return f"{method}__ue{update_every}.npz"


def load_runs(folder: Path) -> tuple[dict, dict[tuple[str, int], dict[str, np.ndarray]]]:
    """The manifest and every configuration's arrays of a results folder."""
    folder = Path(folder)
    manifest = load_json(folder / "manifest.json")
    cfg = manifest["config"]
    runs = {}
    for method in cfg["methods"]:
        for ue in cfg["grid"]["update_every"]:
            f = folder / config_file(method, ue)
            if f.exists():
                runs[(method, ue)] = load_npz(f)
    return manifest, runs


def summarise(manifest: dict, runs: dict) -> list[dict]:
    """Tidy rows: final and chosen-at quartiles per (method, configuration); best flags."""
    cfg = manifest["config"]
    traced = [k for k in cfg["grid"] if k != "update_every"]
    rows = []
    for (method, ue), arr in runs.items():
        ep = arr["episodes"]
        # The last evaluation at or before chosen_at (7,500 is no multiple of 200).
        i_chosen = int(np.searchsorted(ep, cfg["chosen_at"], side="right")) - 1
        for g in range(arr["test_error"].shape[0]):
            err = arr["test_error"][g]
            final = err[:, -1]
            row = {"method": method, "update_every": ue}
            row |= {k: float(arr[k][g]) for k in traced}
            q = np.percentile(err[:, i_chosen], [25, 50, 75])
            f = np.percentile(final, [25, 50, 75])
            row |= {
                "chosen_at": int(ep[i_chosen]),
                "chosen_q25": q[0],
                "chosen_median": q[1],
                "chosen_q75": q[2],
                "final_episode": int(ep[-1]),
                "final_q25": f[0],
                "final_median": f[1],
                "final_q75": f[2],
                "n_runs": int(err.shape[0]),
                "best": False,
            }
            rows.append(row)
    for method in {r["method"] for r in rows}:
        mine = [r for r in rows if r["method"] == method]
        min(mine, key=lambda r: r["chosen_median"])["best"] = True
    return rows


def best_configuration(rows: list[dict], method: str) -> dict:
    """The row of ``method`` with the best median test error at ``chosen_at``."""
    return next(r for r in rows if r["method"] == method and r["best"])
