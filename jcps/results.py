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
from collections import Counter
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
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results follow the umask
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def save_npz(path: Path, **arrays) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with open(path, "rb") as f, np.load(f, allow_pickle=False) as data:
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

    Columns: ``method``, ``update_every``, one per grid key of the experiment (e.g.
    ``epsilon``), ``run``, ``episode`` and ``metric``'s value (column named after it).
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
            raise ValueError(f"{folder}: no metric {metric!r} in {config_file(method, ue)}")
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
        columns = {
            "method": np.full(G * R * E, method),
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


# Test errors below ``error_floor`` are rounding of the rewards near the optimum (in
# float32 the paper grid's C-REPS (50, 2) evaluations below 1e-2 from episode 2,000
# on lie between −1.7e-9 and 1.2e-6, 1st to 99th percentile): the selection,
# log-scaled areas and plots clip there, so that configurations at the optimum tie
# instead of ranking by rounding.
FLOOR_ULPS = 16  # the floor in units of the dtype's eps times the rewards' scale
LOG_FLOOR = 1e-9  # the floor when nothing about the dtype or the rewards is known


def error_floor(dtype: str, reward_scale: float = 1.0) -> float:
    """``FLOOR_ULPS`` · eps(dtype) · max(1, reward_scale): the resolution of a test
    error V(s) − r near the optimum, where r ≈ V(s) (float32 Rastrigin, max |V| = 0.33:
    1.9e-6)."""
    return float(FLOOR_ULPS * np.finfo(dtype).eps * max(1.0, reward_scale))


N_BOOT = 1000  # bootstrap replicates of the selection's confidence intervals
BOOT_SEED = 0  # the bootstrap's own seed: summaries are reproducible bit for bit


def chosen_index(episodes: np.ndarray, chosen_at: int) -> int:
    """The last evaluation at or before ``chosen_at`` (7,500 is no multiple of 200)."""
    return int(np.searchsorted(episodes, chosen_at, side="right")) - 1


def log_auc(err: np.ndarray, episodes: np.ndarray, upto: int, floor: float = LOG_FLOOR) -> float:
    """Area under the log10 median curve over [0, upto], divided by its length: the
    paper's "stable and fast" (a lower value: lower errors sooner); errors clip at
    ``floor``."""
    i = chosen_index(episodes, upto)
    y = np.log10(np.maximum(np.median(err[:, : i + 1], axis=0), floor))
    ep = episodes[: i + 1].astype(float)
    if len(ep) < 2:
        return float(y[0])
    return float(np.sum((y[1:] + y[:-1]) * np.diff(ep)) / 2 / (ep[-1] - ep[0]))


def select(
    curves: list[tuple[np.ndarray, np.ndarray]],
    chosen_at: int,
    n_boot: int = N_BOOT,
    rng: np.random.Generator | None = None,
    floor: float = LOG_FLOOR,
) -> dict[str, np.ndarray]:
    """The selection protocol of SPEC §8 over configurations of one method.

    The best median error at ``chosen_at``; every configuration whose 95 % bootstrap
    CI of that median (runs resampled, the same resample for every configuration:
    they share seeds) overlaps the best one's is tied; ties go to the smallest
    ``log_auc`` up to ``chosen_at``.

    Args:
        curves: per configuration, (test errors [R, T], episodes [T]); the same R runs.
        chosen_at: the selection episode.
        n_boot: bootstrap replicates.
        rng: the bootstrap's generator (default: seeded with ``BOOT_SEED``).
        floor: errors clip here (``error_floor``): below it they are rounding.

    Returns:
        ``pick`` (index), ``median``, ``ci_low``, ``ci_high``, ``tied`` [C], ``auc`` [C].
    """
    rng = rng if rng is not None else np.random.default_rng(BOOT_SEED)
    at = np.stack([err[:, chosen_index(ep, chosen_at)] for err, ep in curves])  # [C, R]
    at = np.maximum(at, floor)
    median = np.median(at, axis=1)
    resample = rng.integers(0, at.shape[1], (n_boot, at.shape[1]))
    boot = np.median(at[:, resample], axis=2)  # [C, B]
    ci_low, ci_high = np.percentile(boot, [2.5, 97.5], axis=1)
    best = int(np.argmin(median))
    tied = ci_low <= ci_high[best]
    auc = np.array([log_auc(err, ep, chosen_at, floor) for err, ep in curves])
    pick = int(np.argmin(np.where(tied, auc, np.inf)))
    return dict(pick=pick, median=median, ci_low=ci_low, ci_high=ci_high, tied=tied, auc=auc)


def pick_stability(
    curves: list[tuple[np.ndarray, np.ndarray]],
    chosen_at: int,
    n_outer: int = 200,
    n_inner: int = 200,
    seed: int = BOOT_SEED,
    floor: float = LOG_FLOOR,
) -> float:
    """How often ``select`` on runs resampled with replacement picks the configuration
    it picks on all runs (a bootstrap over runs of the whole protocol)."""
    rng = np.random.default_rng(seed)
    pick = select(curves, chosen_at, rng=np.random.default_rng(seed), floor=floor)["pick"]
    R = curves[0][0].shape[0]
    wins = 0
    for _ in range(n_outer):
        idx = rng.integers(0, R, R)
        sub = [(e[idx], ep) for e, ep in curves]
        wins += select(sub, chosen_at, n_inner, rng, floor)["pick"] == pick
    return wins / n_outer


def config_rows(manifest: dict, runs: dict):
    """Every (method, update_every, grid point): ``(row, errors [R, T], episodes)``."""
    traced = [k for k in manifest["config"]["grid"] if k != "update_every"]
    for (method, ue), arr in runs.items():
        for g in range(arr["test_error"].shape[0]):
            row = {"method": method, "update_every": ue}
            row |= {k: float(arr[k][g]) for k in traced}
            yield row, arr["test_error"][g], arr["episodes"], g


def summarise(manifest: dict, runs: dict) -> list[dict]:
    """Tidy rows: chosen-at and final quartiles per (method, configuration), the
    selection's CI, tie and area (``select``), and the pick of each method (``best``).
    Quartiles count errors below ``manifest["error_floor"]`` as the floor (rounding)."""
    cfg = manifest["config"]
    floor = manifest.get("error_floor", LOG_FLOOR)
    rows, curves = [], []
    for row, err, ep, _ in config_rows(manifest, runs):
        i_chosen = chosen_index(ep, cfg["chosen_at"])
        q = np.percentile(np.maximum(err[:, i_chosen], floor), [25, 50, 75])
        f = np.percentile(np.maximum(err[:, -1], floor), [25, 50, 75])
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
        }
        rows.append(row)
        curves.append((err, ep))
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [i for i, r in enumerate(rows) if r["method"] == method]
        sel = select([curves[i] for i in mine], cfg["chosen_at"], floor=floor)
        for j, i in enumerate(mine):
            rows[i] |= {
                "chosen_ci_low": float(sel["ci_low"][j]),
                "chosen_ci_high": float(sel["ci_high"][j]),
                "log_auc": float(sel["auc"][j]),
                "tied": bool(sel["tied"][j]),
                "best": j == sel["pick"],
            }
    return rows


def best_configuration(rows: list[dict], method: str) -> dict:
    """The row of ``method`` that the selection protocol picks (``select``)."""
    return next(r for r in rows if r["method"] == method and r["best"])


def provenance(manifest: dict) -> dict:
    """Where the arrays come from: profile, scale, machine, versions, solvers, commit."""
    cfg = manifest["config"]
    git = manifest.get("git")
    commit = manifest.get("git_commit", "unknown")
    if git is None:  # manifests before the "git" record: the commit line only
        git = {"commit": commit.removesuffix("-dirty"), "dirty": commit.endswith("-dirty")}
    confs = manifest.get("configurations", {})
    n_expected = len(cfg["methods"]) * len(cfg["grid"]["update_every"])
    numerics = {}
    for name, entry in confs.items():
        numerics[name] = entry.get("numerics")
    solvers = sorted(
        {
            # the solvers' versions ("creps", "svr", "ccmaes"), not their settings
            ", ".join(f"{k} {v}" for k, v in sorted(n.items()) if "_" not in k)
            for n in numerics.values()
            if n
        }
    )
    devices = sorted({str(e.get("device", "unknown")) for e in confs.values()})
    stale = sorted(name for name, e in confs.items() if e.get("stale"))
    versions = manifest.get("versions", {})
    env_params = manifest.get("env_params", {})
    simulator = env_params.get("simulator")
    if simulator is None and cfg["env"] == "arm":
        simulator = "unrecorded (mjx on GPUs, c on CPUs by default)"
    return {
        "profile": cfg["profile"],
        "paper_scale": bool(cfg.get("paper_scale")),
        "n_runs": cfg["n_runs"],
        "n_episodes": cfg["n_episodes"],
        "dtype": cfg.get("dtype"),
        "devices": devices,
        "device_count": manifest.get("device", {}).get("count"),
        "versions": {k: versions[k] for k in ("jax", "mujoco", "mujoco-mjx") if k in versions},
        "simulator": simulator,
        "solvers": solvers or ["unrecorded"],
        "solvers_complete": bool(numerics) and all(numerics.values()),
        "commit": git.get("commit"),
        "dirty": git.get("dirty"),
        "diff_sha256": git.get("diff_sha256"),
        # a device sweep's older .git plus a diff, matched to ``commit`` by sweep --verify
        "recorded_commit": git.get("recorded", {}).get("commit"),
        "configurations": f"{len(confs)} of {n_expected}",
        # per configuration (recorded since 2026-12-19): the commit and processor of
        # the sweep that wrote its file; a resumed folder mixes them
        "written_at": dict(
            Counter(_short(e.get("git_commit", "unrecorded")) for e in confs.values())
        ),
        "written_on": dict(Counter(e.get("cpu", "unrecorded") for e in confs.values())),
        "stale": stale,  # files whose config_hash predates the current solvers
    }


def _short(commit: str) -> str:
    """A manifest's "<sha>[-dirty]" as ten hex digits, keeping the suffix."""
    dirty = commit.endswith("-dirty")
    return commit.removesuffix("-dirty")[:10] + ("-dirty" if dirty else "")


def written_note(p: dict) -> str | None:
    """Where the folder's files were computed, where that is more than the manifest's
    (last sweep's) commit says: "files written at X (4), Y (2); on AMD EPYC, avx512f
    (6)", or that the files predate the record."""
    at, on = dict(p.get("written_at", {})), dict(p.get("written_on", {}))
    if not at and not on:  # no configurations yet
        return None
    n_at, n_on = at.pop("unrecorded", 0), on.pop("unrecorded", 0)
    if not at and not on:
        return (
            f"each file's commit and processor unrecorded ({n_at} files written before they were)"
        )
    commit = _short(str(p.get("commit")) + ("-dirty" if p.get("dirty") else ""))
    parts = []
    if set(at) != {commit} or n_at:
        listed = [f"{k} ({n})" for k, n in at.items()] + [f"unrecorded ({n_at})"] * bool(n_at)
        parts.append("files written at " + ", ".join(listed))
    listed = [f"{k} ({n})" for k, n in on.items()] + [f"unrecorded ({n_on})"] * bool(n_on)
    parts.append("on " + ", ".join(listed))
    return "; ".join(parts)


def commit_note(p: dict, width: int = 10) -> str:
    """ "commit X (clean)", "(dirty tree, diff sha256 …)" or "(tree unknown)", from
    ``provenance``."""
    tree = {True: "dirty tree", False: "clean", None: "tree unknown"}[p["dirty"]]
    if p.get("diff_sha256"):
        tree += f", diff sha256 {p['diff_sha256'][:12]}"
    if p.get("recorded_commit"):
        tree += f"; recorded as {str(p['recorded_commit'])[:width]} + its diff"
    return f"commit {str(p['commit'])[:width]} ({tree})"


def provenance_line(p: dict) -> str:
    scale = "paper scale" if p["paper_scale"] else f"reduced '{p['profile']}' profile"
    parts = [
        f"{scale}, {p['n_runs']} runs × {p['n_episodes']:,} episodes, {p['dtype']}",
        ", ".join(p["devices"]),
        ", ".join(f"{k} {v}" for k, v in p["versions"].items()),
    ]
    if p["simulator"]:
        parts.append(f"simulator {p['simulator']}")
    parts.append("solvers " + "; ".join(p["solvers"]))
    parts.append(commit_note(p))
    if note := written_note(p):
        parts.append(note)
    parts.append(f"{p['configurations']} (method, update_every) configurations")
    if p.get("stale"):
        parts.append(f"STALE (older solvers): {', '.join(p['stale'])}")
    return "; ".join(parts)
