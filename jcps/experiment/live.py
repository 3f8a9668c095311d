"""The sweep's live view: ``OUT/live.jsonl``, appended to after every policy update.

A configuration's results file is written when all its runs end; a paper-scale arm
configuration takes minutes. In ``python -m jcps.sweep`` (unless ``--no-live``; in
``run_experiment`` with ``live=True``), every scan step
of the compiled runs hands the batch's mean test error and mean reward to the host
(``jcps.engine.runner.tapped``), and this module appends one JSON line per grid point
and step:

    {"config": "creps__ue50.npz", "method": "creps", "update_every": 50,
     "point": {"epsilon": 0.5}, "step": 12, "episodes": 600, "runs": 50,
     "test_error": [q25, median, q75], "mean_reward": [q25, median, q75]}

(quartiles over the runs of that grid point in the chunk of runs being computed;
``mean_reward`` is null at the last step, which only tests the final policy). Lines are
appended and flushed one step at a time, so a reader (``jcps plot``) sees every
finished step and at most one partial last line, which ``read`` skips. The step also
advances the configuration's progress bar. The arrays are the same with and without
the stream (bit for bit on the CPU: ``tests/test_live.py``). ``jcps.paper.reproduce``
does not stream (its timings are the programs without the host calls).
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np

FILE = "live.jsonl"


def _quartiles(v: np.ndarray) -> list[float | None]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return [None, None, None]
    return [float(x) for x in np.percentile(v, [25, 50, 75])]


class Stream:
    """Appends a sweep's per-step statistics to ``folder/live.jsonl`` (thread-safe:
    XLA calls ``tap`` from its own threads)."""

    def __init__(self, folder: Path, points: list[dict], n_runs: int, fresh: bool):
        """``points``: the grid points in the order of the run batch (G-major, each
        with ``n_runs`` runs); ``fresh``: start a new file (else append: a resumed
        sweep)."""
        self.path = Path(folder) / FILE
        self.points, self.n_runs = points, n_runs
        self.lock = threading.Lock()
        self.context: dict[str, dict[str, Any]] = {}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if fresh:
            self.path.write_text("")

    def tap_for(self, name: str):
        """The host function ``runner.make_run(..., tap=)`` calls for configuration
        ``name`` (compiled ahead: ``begin`` says which runs each call computes)."""

        def tap(step, err, reward) -> None:
            self._record(name, int(step), np.asarray(err, float), np.asarray(reward, float))

        return tap

    def begin(
        self,
        name: str,
        method: str,
        update_every: int,
        n_updates: int,
        offset: int,
        n_total: int,
        bar=None,
    ) -> None:
        """The next compiled call of ``name`` computes runs offset … of the batch
        (``n_total`` real runs; the rest are padding); ``bar`` advances per step."""
        with self.lock:
            self.context[name] = dict(
                method=method,
                update_every=update_every,
                n_updates=n_updates,
                offset=offset,
                n_total=n_total,
                bar=bar,
            )

    def _record(self, name: str, step: int, err: np.ndarray, reward: np.ndarray) -> None:
        with self.lock:
            ctx = self.context.get(name)
            if ctx is None:
                return
            index = ctx["offset"] + np.arange(err.shape[0])
            real = index < ctx["n_total"]
            point_of = index // self.n_runs
            lines = []
            for g in np.unique(point_of[real]):
                mine = real & (point_of == g)
                lines.append(
                    json.dumps(
                        {
                            "config": name,
                            "method": ctx["method"],
                            "update_every": ctx["update_every"],
                            "point": self.points[int(g)],
                            "step": step,
                            "episodes": step * ctx["update_every"],
                            "runs": int(mine.sum()),
                            "test_error": _quartiles(err[mine]),
                            "mean_reward": None
                            if step >= ctx["n_updates"]
                            else _quartiles(reward[mine]),
                        }
                    )
                )
            with self.path.open("a") as f:
                f.write("".join(line + "\n" for line in lines))
                f.flush()
            if ctx["bar"] is not None:
                ctx["bar"].update(1)


def read(folder: str | Path) -> list[dict]:
    """The stream's complete lines (a partial last line, still being written, is
    skipped); [] where the folder has none."""
    path = Path(folder) / FILE
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # the line being written
    return out


def latest(records: list[dict]) -> dict[tuple, dict[str, np.ndarray]]:
    """Per (config, grid point): steps, episodes and the quartiles of the test error
    over the latest chunk of runs streamed (``{"episodes", "q25", "median", "q75",
    "runs"}``)."""
    out: dict[tuple, dict[str, list]] = {}
    for r in records:
        key = (r["config"], json.dumps(r["point"], sort_keys=True))
        cur = out.setdefault(key, {"episodes": [], "q": [], "runs": r["runs"], "rec": r})
        if cur["episodes"] and r["episodes"] <= cur["episodes"][-1]:
            cur["episodes"], cur["q"] = [], []  # a new chunk of runs starts again at 0
        cur["episodes"].append(r["episodes"])
        cur["q"].append([np.nan if v is None else v for v in r["test_error"]])
        cur["runs"], cur["rec"] = r["runs"], r
    result = {}
    for key, cur in out.items():
        q = np.asarray(cur["q"], float).reshape(-1, 3)
        result[key] = {
            "episodes": np.asarray(cur["episodes"]),
            "q25": q[:, 0],
            "median": q[:, 1],
            "q75": q[:, 2],
            "runs": cur["runs"],
            "record": cur["rec"],
        }
    return result


def warn_multidevice(n_devices: int) -> bool:
    """The stream needs the runs on one device (each device's shard would call the
    host separately); returns whether it can run."""
    if n_devices > 1:
        print(f"live stream: off with {n_devices} devices (one only)", file=sys.stderr)
        return False
    return True
