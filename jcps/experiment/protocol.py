"""The best-configuration protocol (docs/algorithms.md §8) on a results folder's arrays: the error
floor below which test errors are rounding, the median at the selection episode with
its bootstrap confidence interval, ties broken by the area under the log error curve
(``select``), how stable the pick is (``pick_stability``), and the tidy summary rows
(``summarise``) that ``summary.csv``, the figures and the report read.

Plain NumPy: importing this module does not import JAX (the figures read it).
"""

from __future__ import annotations

import numpy as np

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
    """The selection protocol of docs/algorithms.md §8 over configurations of one method.

    The best median error at ``chosen_at``; every configuration whose 95 % bootstrap
    CI of that median (runs resampled, the same resample for every configuration:
    they share seeds) overlaps the best one's is tied; ties go to the smallest
    ``log_auc`` up to ``chosen_at``. A configuration with a non-finite test error
    anywhere in its curves (NaN or ±inf: a run that broke down) is never the best nor
    tied: NumPy's ``argmin`` would take a NaN median as the smallest.

    Args:
        curves: per configuration, (test errors [R, T], episodes [T]); the same R runs.
        chosen_at: the selection episode.
        n_boot: bootstrap replicates.
        rng: the bootstrap's generator (default: seeded with ``BOOT_SEED``).
        floor: errors clip here (``error_floor``): below it they are rounding.

    Returns:
        ``pick`` (index; None where no configuration is finite), ``median``,
        ``ci_low``, ``ci_high``, ``tied`` [C], ``auc`` [C] and ``finite`` [C] (every
        test error of the configuration is finite).
    """
    rng = rng if rng is not None else np.random.default_rng(BOOT_SEED)
    finite = np.array([bool(np.isfinite(err).all()) for err, _ in curves])
    at = np.stack([err[:, chosen_index(ep, chosen_at)] for err, ep in curves])  # [C, R]
    at = np.maximum(at, floor)
    median = np.median(at, axis=1)
    resample = rng.integers(0, at.shape[1], (n_boot, at.shape[1]))
    boot = np.median(at[:, resample], axis=2)  # [C, B]
    ci_low, ci_high = np.percentile(boot, [2.5, 97.5], axis=1)
    auc = np.array([log_auc(err, ep, chosen_at, floor) for err, ep in curves])
    pick, tied = None, np.zeros(len(curves), bool)
    if finite.any():
        best = int(np.argmin(np.where(finite, median, np.inf)))
        tied = finite & (ci_low <= ci_high[best])
        pick = int(np.argmin(np.where(tied, auc, np.inf)))
    return dict(
        pick=pick, median=median, ci_low=ci_low, ci_high=ci_high, tied=tied, auc=auc, finite=finite
    )


def pick_stability(
    curves: list[tuple[np.ndarray, np.ndarray]],
    chosen_at: int,
    n_outer: int = 200,
    n_inner: int = 200,
    seed: int = BOOT_SEED,
    floor: float = LOG_FLOOR,
) -> float:
    """How often ``select`` on runs resampled with replacement picks the configuration
    it picks on all runs (a bootstrap over runs of the whole protocol); NaN where no
    configuration is finite (nothing is picked). A configuration with a non-finite
    error is left out of every replicate too, not only of those that draw its broken
    run (it is no candidate: ``select``); the pick is the same without it.

    The replicates are ``select`` on ``e[idx]``, drawn from one generator in the
    order a loop over them would draw (each replicate's runs, then its inner
    resample), and computed all at once: the medians per slice are the same numbers
    (``tests/test_adversarial_results.py`` compares with the loop)."""
    curves = [(e, ep) for e, ep in curves if np.isfinite(e).all()]
    if not curves:
        return float("nan")
    rng = np.random.default_rng(seed)
    pick = select(curves, chosen_at, rng=np.random.default_rng(seed), floor=floor)["pick"]
    R = curves[0][0].shape[0]
    idx, inner = [], []
    for _ in range(n_outer):
        idx.append(rng.integers(0, R, R))
        inner.append(rng.integers(0, R, (n_inner, R)))
    idx, inner = np.stack(idx), np.stack(inner)  # [B, R], [B, n_inner, R]
    stats = [_replicate_stats(e, ep, idx, inner, chosen_at, floor) for e, ep in curves]
    median, ci_low, ci_high, auc = (np.stack(x) for x in zip(*stats, strict=True))  # [C, B]
    best = np.argmin(median, axis=0)
    tied = ci_low <= ci_high[best, np.arange(n_outer)]
    picks = np.argmin(np.where(tied, auc, np.inf), axis=0)
    return int(np.sum(picks == pick)) / n_outer


def _replicate_stats(err, episodes, idx, inner, chosen_at: int, floor: float):
    """One configuration's ``select`` statistics in every replicate: the median at
    ``chosen_at``, its bootstrap CI and ``log_auc``, each [B]."""
    i = chosen_index(episodes, chosen_at)
    at = np.maximum(err[idx, i], floor)  # [B, R]
    median = np.median(at, axis=1)
    boot = np.median(np.take_along_axis(at[:, None, :], inner, axis=2), axis=2)  # [B, I]
    ci_low, ci_high = np.percentile(boot, [2.5, 97.5], axis=1)
    curve = np.median(err[idx, : i + 1], axis=1)  # [B, i + 1]: each replicate's median curve
    return median, ci_low, ci_high, _log_auc_rows(curve, episodes[: i + 1], floor)


def _log_auc_rows(curves: np.ndarray, episodes: np.ndarray, floor: float) -> np.ndarray:
    """``log_auc`` of each row of ``curves`` [B, T] (median curves up to chosen_at),
    with its operations in its order: the same numbers row by row."""
    y = np.log10(np.maximum(curves, floor))
    ep = episodes.astype(float)
    if len(ep) < 2:
        return y[:, 0].copy()
    terms = np.ascontiguousarray((y[:, 1:] + y[:, :-1]) * np.diff(ep))
    return np.sum(terms, axis=1) / 2 / (ep[-1] - ep[0])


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
    """The row of ``method`` that the selection protocol picks (``select``).

    Raises ValueError where there is none: ``method`` has no rows, or none with finite
    errors (a row marked best whose median or log-area is not finite, as summaries
    written before ``select`` skipped non-finite configurations may hold, is no pick).
    """
    mine = [r for r in rows if r["method"] == method]
    for r in mine:
        if r["best"] and np.isfinite(r["chosen_median"]) and np.isfinite(r["log_auc"]):
            return r
    if not mine:
        raise ValueError(f"no configuration of {method!r} in the summary rows")
    raise ValueError(
        f"no configuration of {method!r} has finite test errors ({len(mine)} rows): "
        "the selection protocol picks none"
    )
