"""Pack results folders into one small ``.npz`` for the trip back from a device machine.

``python -m benchmarks.pack_results OUT.npz FOLDER...`` keeps, for every configuration
file of every folder, the arrays the report's statistics read (``test_error``,
``final_context_errors``, ``mean_reward``, ``episodes``, ``config_hash``, the grid
values and the manifest entry) and each folder's ``manifest.json``; the covariances
(``Sigma``, the largest part of an arm folder) and per-update diagnostics stay behind.
Keys are ``FOLDER/FILE/ARRAY``; ``unpack`` writes them back as results folders that
``jcps.experiment.results.load`` reads (without the arrays left behind).
"""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np

KEEP = (
    "test_error",
    "final_context_errors",
    "mean_reward",
    "episodes",
    "config_hash",
    "manifest_entry",
    "epsilon",
    "sigma0",
    "gamma",
    "update_failed",
)


def pack(out: Path, folders: list[Path]) -> int:
    arrays: dict[str, np.ndarray] = {}
    for folder in folders:
        for path in sorted(folder.glob("*.npz")):
            with np.load(path) as z:
                for name in z.files:
                    if name in KEEP or name.endswith("_values"):
                        arrays[f"{folder.name}/{path.name}/{name}"] = z[name]
        for path in sorted(folder.glob("*.json")):
            arrays[f"{folder.name}/{path.name}"] = np.array(path.read_text())
    np.savez_compressed(out, **arrays)
    return len(arrays)


def unpack(archive: Path, root: Path) -> list[Path]:
    files: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    with np.load(archive) as z:
        for key in z.files:
            parts = key.split("/")
            (root / parts[0]).mkdir(parents=True, exist_ok=True)
            if len(parts) == 2:
                (root / parts[0] / parts[1]).write_text(str(z[key]))
            else:
                files.setdefault((parts[0], parts[1]), {})[parts[2]] = z[key]
    for (folder, name), arrays in files.items():
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        (root / folder / name).write_bytes(buffer.getvalue())
    return sorted({root / f for f, _ in files})


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    n = pack(Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]])
    print(json.dumps({"packed": n, "to": sys.argv[1]}))
