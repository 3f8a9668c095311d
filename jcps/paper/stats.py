"""The report's statistics: paired tests, bootstraps and per-run effects of error curves.

Plain NumPy and SciPy on the arrays of stored results (``jcps.experiment.results``),
no claims and no verdicts: those are in ``jcps.paper.verdicts`` and the ``claims_*``
modules. Tests are paired wherever the compared runs share seeds (every configuration
of a sweep uses the same seed keys): Wilcoxon's signed-rank test, two-sided, p < 0.05.
The figures (``jcps.paper.figures``) draw Fig. 3(b) from ``wilcoxon_tables``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.stats

from jcps.experiment import results
from jcps.paper.results_folder import Experiment

ALPHA = 0.05
LAST_WINDOW = 2000  # episodes of the "mean over the last 2,000 episodes" test
# Fig. 5(b): regions of the catapult's targets; [5, 7] lies behind the hill.
REGIONS = {"[2, 5)": (2, 5, "[)"), "[5, 7]": (5, 7, "[]"), "(7, 9.5)": (7, 9.5, "()")}
REGIONS["[9.5, 10]"] = (9.5, 10, "[]")
CONVERGED, DIVERGED = 1e-2, 0.1  # Fig. 2: a run "finds a good solution", then "diverges"


# --- tests ----------------------------------------------------------------------------


def wilcoxon(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided paired Wilcoxon signed-rank p-value (1.0 where all pairs are equal)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if not np.any(x != y):
        return 1.0
    return float(scipy.stats.wilcoxon(x, y).pvalue)


def wilcoxon_greater(x: np.ndarray, y: np.ndarray) -> float:
    """One-sided paired Wilcoxon signed-rank p-value of H1: x − y is located above 0
    (1.0 where all pairs are equal)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if not np.any(x != y):
        return 1.0
    return float(scipy.stats.wilcoxon(x, y, alternative="greater").pvalue)


def mark(p: float, x: np.ndarray, y: np.ndarray) -> str:
    """Fig. 3(b)'s mark for x (aC-REPS) against y (C-REPS): + better, o n.s., − worse."""
    diff = float(np.median(np.asarray(x) - np.asarray(y)))
    if p >= ALPHA or diff == 0:
        return "o"
    return "+" if diff < 0 else "−"


def marks(table: list[dict]) -> str:
    return "".join(r["result"] for r in table)


def holm_worse(table: list[dict]) -> int:
    """Cells where aC-REPS is significantly worse after Holm's correction over the
    table (15 uncorrected tests at 0.05 give one false mark in about a third of
    tables where nothing differs)."""
    adjusted = holm([r["p_value"] for r in table])
    return int(sum(a < ALPHA and r["result"] == "−" for a, r in zip(adjusted, table, strict=True)))


def mcnemar_greater(only_b: int, only_a: int) -> float:
    """The exact McNemar test of paired yes/no outcomes, one-sided: the p-value of
    ``only_b`` or more discordant pairs going b's way out of ``only_b + only_a``
    (1.0 where no pair is discordant)."""
    if not only_b + only_a:
        return 1.0
    return float(scipy.stats.binomtest(only_b, only_b + only_a, 0.5, "greater").pvalue)


def mcnemar(only_a: int, only_b: int) -> float:
    """The exact McNemar test of paired yes/no outcomes, two-sided: twice the smaller
    binomial tail of the ``only_a`` : ``only_b`` discordant pairs at 1/2 (capped at 1;
    1.0 where no pair is discordant)."""
    for name, v in (("only_a", only_a), ("only_b", only_b)):
        if int(v) != v or v < 0:
            raise ValueError(f"{name} must be a count (a non-negative integer), got {v}")
    if not only_a + only_b:
        return 1.0
    return float(scipy.stats.binomtest(int(only_a), int(only_a + only_b), 0.5).pvalue)


def wilcoxon_tables(
    exp: Experiment, method: str = "acreps", baseline: str = "creps"
) -> dict[str, list[dict]]:
    """Fig. 3(b)'s test of ``method`` against ``baseline`` at every grid cell: at the
    final episode, at chosen_at and over the last 2,000 episodes."""
    tables = {"final": [], "chosen_at": [], "last_2000": []}
    for r in exp.method_rows(method):
        other = next(
            (
                c
                for c in exp.method_rows(baseline)
                if c["update_every"] == r["update_every"] and all(c[k] == r[k] for k in exp.traced)
            ),
            None,
        )
        if other is None:
            continue
        ea, ep = exp.curve(r)
        ec, _ = exp.curve(other)
        i = results.chosen_index(ep, exp.cfg["chosen_at"])
        for name, (x, y) in {
            "final": (ea[:, -1], ec[:, -1]),
            "chosen_at": (ea[:, i], ec[:, i]),
            "last_2000": (window_mean(ea, ep), window_mean(ec, ep)),
        }.items():
            p = wilcoxon(x, y)
            tables[name].append(
                {
                    "update_every": r["update_every"],
                    **{k: r[k] for k in exp.traced},
                    "p_value": p,
                    "result": mark(p, x, y),
                    f"{method}_median": float(np.median(x)),
                    f"{baseline}_median": float(np.median(y)),
                    "episode": int(ep[-1] if name == "final" else ep[i])
                    if name != "last_2000"
                    else f"{int(ep[-1]) - LAST_WINDOW}-{int(ep[-1])}",
                }
            )
    for table in tables.values():
        correct_table(table)
    return tables


def corrected(p) -> tuple[np.ndarray, np.ndarray]:
    """Holm and BH of a table's p-values over its finite ones (a non-finite p, of
    non-finite errors, stays out of the family and gets NaN)."""
    p = np.asarray(p, float)
    h, b = np.full(p.shape, np.nan), np.full(p.shape, np.nan)
    ok = np.isfinite(p)
    if ok.any():
        h[ok], b[ok] = holm(p[ok]), benjamini_hochberg(p[ok])
    return h, b


def correct_table(table: list[dict]) -> None:
    """Holm and BH over one table's cells (its own family): each row's ``p_holm``,
    ``p_bh`` and ``result_holm`` (its mark after Holm: "o" where no longer < 0.05)."""
    if not table:
        return
    for r, h, b in zip(table, *corrected([r["p_value"] for r in table]), strict=True):
        r["p_holm"], r["p_bh"] = float(h), float(b)
        r["result_holm"] = r["result"] if h < ALPHA else "o"


# --- effect sizes, equivalence, power and multiplicity -------------------------------

EXACT_MAX_N = 50  # up to this many pairs the signed-rank distribution is used exactly


def _differences(d, name: str = "d") -> np.ndarray:
    d = np.asarray(d, float).ravel()
    if d.size == 0:
        raise ValueError(f"{name} is empty: no paired differences")
    if not np.all(np.isfinite(d)):
        raise ValueError(f"{name} has non-finite values: {d[~np.isfinite(d)][:5]}")
    return d


def signed_rank_cdf(n: int) -> np.ndarray:
    """The exact null distribution of Wilcoxon's T+ for ``n`` untied nonzero pairs:
    P(T+ <= t) for t = 0 .. n(n+1)/2 (a count of the 2^n sign vectors, by recursion
    over the ranks)."""
    counts = np.zeros(n * (n + 1) // 2 + 1)
    counts[0] = 1.0
    for k in range(1, n + 1):
        counts[k:] = counts[k:] + counts[:-k].copy()
    return np.cumsum(counts) / 2.0**n


def _rank_critical(n: int, confidence: float) -> int:
    """The largest c with P(T+ <= c) <= (1 − confidence)/2: exact for n <=
    ``EXACT_MAX_N``, else the normal approximation with continuity correction."""
    tail = (1 - confidence) / 2
    if n <= EXACT_MAX_N:
        return int(np.searchsorted(signed_rank_cdf(n), tail, side="right")) - 1
    mean, sd = n * (n + 1) / 4, np.sqrt(n * (n + 1) * (2 * n + 1) / 24)
    return int(np.floor(mean - 0.5 + scipy.stats.norm.ppf(tail) * sd))


def walsh_averages(d) -> np.ndarray:
    """All (d_i + d_j)/2 for i <= j, sorted."""
    d = _differences(d)
    i, j = np.triu_indices(d.size)
    return np.sort((d[i] + d[j]) / 2)


def hodges_lehmann(d, confidence: float = 0.95) -> tuple[float, float, float]:
    """The Hodges–Lehmann estimate of the location of paired differences ``d`` (the
    median of their Walsh averages) and its ``confidence`` interval by inverting the
    signed-rank test: [W_(c+1), W_(M−c)] of the M sorted Walsh averages, with c the
    largest count of P(T+ <= c) <= (1 − confidence)/2 — the exact signed-rank
    distribution for n <= 50 pairs, its normal approximation (continuity-corrected)
    above (ties and zero differences, e.g. runs at the rounding floor, are not
    corrected for: the Walsh averages carry them, the count c is that of untied
    ranks). Where n is too small for any interval at this confidence (c < 0) the
    interval is the whole line (−inf, inf)."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    w = walsh_averages(d)
    c = _rank_critical(int(np.asarray(d).size), confidence)
    if c < 0:
        return float(np.median(w)), -np.inf, np.inf
    return float(np.median(w)), float(w[c]), float(w[w.size - 1 - c])


def _signed_rank_p(x: np.ndarray, alternative: str) -> float:
    """One-sided Wilcoxon signed-rank p of x's location against 0 (zeros dropped; 1.0
    where every value is 0)."""
    if not np.any(x != 0):
        return 1.0
    return float(scipy.stats.wilcoxon(x, alternative=alternative).pvalue)


def _check_margin(margin: float) -> float:
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"margin must be a finite positive number, got {margin}")
    return float(margin)


def tost_paired(d, margin: float) -> float:
    """Equivalence of paired differences ``d`` within ±``margin``: two one-sided
    Wilcoxon signed-rank tests (H0: location <= −margin, H0: location >= +margin);
    the p-value is the larger of the two, equivalence is shown when it is < 0.05."""
    d, margin = _differences(d), _check_margin(margin)
    return max(_signed_rank_p(d + margin, "greater"), _signed_rank_p(d - margin, "less"))


def noninferiority_paired(d, margin: float) -> float:
    """Non-inferiority of paired differences ``d`` (lower is better): the one-sided
    Wilcoxon signed-rank p of H0: location >= +``margin`` (worse by the margin or
    more); non-inferiority is shown when it is < 0.05."""
    d, margin = _differences(d), _check_margin(margin)
    return _signed_rank_p(d - margin, "less")


def nonsuperiority_paired(d, margin: float) -> float:
    """That paired differences ``d`` (lower is better) show no gain as large as
    ``margin``: the one-sided Wilcoxon signed-rank p of H0: location <= −``margin``
    (a gain of the margin or more); the gain is shown smaller when it is < 0.05."""
    d, margin = _differences(d), _check_margin(margin)
    return _signed_rank_p(d + margin, "greater")


def mde_paired(d, alpha: float = ALPHA, power: float = 0.8) -> float:
    """The minimal detectable shift of paired differences at their n: the location
    shift the two-sided signed-rank test at ``alpha`` detects with probability
    ``power``, by the normal approximation (z_{1−α/2} + z_power)·sd(d)/√(n·3/π) — the
    paired t-test's detectable shift with n scaled by the signed-rank test's
    asymptotic relative efficiency 3/π under normal differences (sd with ddof 1;
    for heavy-tailed differences the signed-rank test does better, so this is
    conservative). 0 where all differences are equal."""
    d = _differences(d)
    if d.size < 2:
        raise ValueError(f"mde_paired needs at least 2 pairs, got {d.size}")
    if not (0 < alpha < 1 and 0 < power < 1):
        raise ValueError(f"alpha and power must be in (0, 1), got {alpha}, {power}")
    z = scipy.stats.norm.ppf(1 - alpha / 2) + scipy.stats.norm.ppf(power)
    return float(z * np.std(d, ddof=1) / np.sqrt(d.size * 3 / np.pi))


def n_for_margin(sd: float, margin: float, sides: int = 2, alpha: float = ALPHA,
                 power: float = 0.8) -> int:  # fmt: skip
    """The paired runs a margin test needs for ``power`` when the true difference is 0:
    TOST within ±``margin`` (``sides`` = 2; both one-sided tests at ``alpha`` must
    reject, so n = ((z_{1−α} + z_{(1+power)/2})·sd/margin)²) or a one-sided
    non-inferiority / small-gain test (``sides`` = 1: z_power in place of
    z_{(1+power)/2}), times π/3 for the signed-rank test's efficiency 3/π under normal
    differences of SD ``sd``; rounded up, and at least the ⌈log2(1/α)⌉ pairs the exact
    one-sided signed-rank test needs to reach p < α at all. As ``mde_paired``, very
    conservative for heavy-tailed differences (a few runs far off inflate the SD,
    the signed-rank test hardly sees them)."""
    if not (np.isfinite(sd) and sd >= 0):
        raise ValueError(f"sd must be a finite non-negative number, got {sd}")
    margin = _check_margin(margin)
    if sides not in (1, 2):
        raise ValueError(f"sides must be 1 (one-sided) or 2 (TOST), got {sides}")
    if not (0 < alpha < 1 and 0 < power < 1):
        raise ValueError(f"alpha and power must be in (0, 1), got {alpha}, {power}")
    z_power = scipy.stats.norm.ppf((1 + power) / 2 if sides == 2 else power)
    z = scipy.stats.norm.ppf(1 - alpha) + z_power
    floor = int(np.ceil(np.log2(1 / alpha)))
    return max(floor, int(np.ceil((z * sd / margin) ** 2 * np.pi / 3)))


def paired_effect(x, y, snapshot: str, units: str, margin: float | None = None) -> dict:
    """The effect of x − y (paired runs, lower is better) at one snapshot: the
    Hodges–Lehmann estimate with its 95 % interval, the minimal detectable shift at 80 %
    power, the two-sided Wilcoxon p and, with a ``margin``, the equivalence (TOST),
    non-inferiority (not worse by the margin) and non-superiority (no gain of the
    margin) p-values and the runs the TOST (``n_equivalence``) and the one-sided margin
    tests (``n_one_sided``) need for 80 % power (``n_for_margin``). Plain floats (None
    for an interval or MDE that too few pairs cannot give), for the report's JSON."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"paired_effect needs two equal 1-d arrays, got {x.shape}, {y.shape}")
    d = x - y
    est, lo, hi = hodges_lehmann(d)
    out = {
        "snapshot": snapshot,
        "units": units,
        "n": int(d.size),
        "estimate": est,
        "ci_low": lo if np.isfinite(lo) else None,  # None: too few pairs for an interval
        "ci_high": hi if np.isfinite(hi) else None,
        "mde": mde_paired(d) if d.size >= 2 else None,
        "p": wilcoxon(x, y),
    }
    if margin is not None:
        out["margin"] = float(margin)
        out["p_equivalence"] = tost_paired(d, margin)
        out["p_noninferior"] = noninferiority_paired(d, margin)
        out["p_small_gain"] = nonsuperiority_paired(d, margin)
        sd = float(np.std(d, ddof=1)) if d.size >= 2 else None
        # the runs each margin test needs for 80 % power at a true difference of 0
        out["n_equivalence"] = None if sd is None else n_for_margin(sd, margin, 2)
        out["n_one_sided"] = None if sd is None else n_for_margin(sd, margin, 1)
    return out


def _p_values(p) -> np.ndarray:
    p = np.asarray(p, float).ravel()
    if np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ValueError(f"p-values must lie in [0, 1], got {p}")
    return p


def holm(p) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error), in the input's order."""
    p = _p_values(p)
    m, order = p.size, np.argsort(p, kind="stable")
    adjusted = np.maximum.accumulate(np.minimum(1.0, (m - np.arange(m)) * p[order]))
    out = np.empty(m)
    out[order] = adjusted
    return out


def benjamini_hochberg(p) -> np.ndarray:
    """Benjamini–Hochberg adjusted p-values (false discovery rate), in input order."""
    p = _p_values(p)
    m, order = p.size, np.argsort(p, kind="stable")
    scaled = p[order] * m / np.arange(1, m + 1)
    adjusted = np.minimum(1.0, np.minimum.accumulate(scaled[::-1])[::-1])
    out = np.empty(m)
    out[order] = adjusted
    return out


# --- per-run effects of error curves --------------------------------------------------


def run_log_auc(
    err: np.ndarray, episodes: np.ndarray, upto: int, floor: float = results.LOG_FLOOR
) -> np.ndarray:
    """Per run: the area under its log10 error curve over [0, upto], per episode
    (errors clipped at ``floor``, below which they are rounding)."""
    i = results.chosen_index(episodes, upto)
    y = np.log10(np.maximum(err[:, : i + 1], floor))
    ep = episodes[: i + 1].astype(float)
    if len(ep) < 2:
        return y[:, 0]
    return np.sum((y[:, 1:] + y[:, :-1]) * np.diff(ep), axis=1) / 2 / (ep[-1] - ep[0])


def per_run_auc(exp: Experiment, row: dict) -> np.ndarray:
    """``run_log_auc`` of one summary row of ``exp``, up to its chosen_at."""
    err, ep = exp.curve(row)
    return run_log_auc(err, ep, exp.cfg["chosen_at"], exp.floor)


def first_below(curve: np.ndarray, episodes: np.ndarray, level: float) -> int | None:
    """The first episode at which ``curve`` is below ``level`` (None: never)."""
    hit = np.flatnonzero(curve < level)
    return int(episodes[hit[0]]) if hit.size else None


def diverged(err: np.ndarray) -> np.ndarray:
    """Per run: it reached ``CONVERGED`` and later rose above ``DIVERGED``."""
    reached = np.cumsum(err < CONVERGED, axis=1) > 0
    return np.any(reached[:, :-1] & (err[:, 1:] > DIVERGED), axis=1)


def window_mean(err: np.ndarray, episodes: np.ndarray, window: int = LAST_WINDOW):
    """Per run: the mean error over the evaluations of the last ``window`` episodes."""
    keep = episodes > episodes[-1] - window
    return err[:, keep].mean(axis=1)


def region_errors(folder: Path, arr: dict) -> dict[str, np.ndarray]:
    """Per run: the mean final error over the test contexts of each region."""
    s = results.load_npz(folder / "test_contexts.npz")["s"][:, 0]
    fe = arr["final_context_errors"][0]
    out = {}
    for name, (lo, hi, kind) in REGIONS.items():
        inside = (s >= lo if kind[0] == "[" else s > lo) & (s <= hi if kind[1] == "]" else s < hi)
        out[name] = fe[:, inside].mean(axis=1)
    return out


def iqr(v: np.ndarray) -> np.ndarray:
    """The interquartile range over the last axis."""
    return np.subtract(*np.percentile(v, [75, 25], axis=-1))


# --- bootstraps -----------------------------------------------------------------------


def bootstrap_faster(exp: Experiment, n_outer: int = 200, n_inner: int = 200) -> float:
    """Bootstrap over runs of the whole protocol: the fraction of replicates in which
    the median paired difference of per-run log-areas (aC-REPS's pick minus C-REPS's)
    is below 0."""
    rng = np.random.default_rng(results.BOOT_SEED)
    chosen_at = exp.cfg["chosen_at"]
    by_method = {m: [exp.curve(r) for r in exp.method_rows(m)] for m in ("creps", "acreps")}
    R = by_method["creps"][0][0].shape[0]
    wins = 0
    for _ in range(n_outer):
        idx = rng.integers(0, R, R)
        auc = {}
        for m, curves in by_method.items():
            sub = [(e[idx], ep) for e, ep in curves]
            pick = results.select(sub, chosen_at, n_inner, rng, exp.floor)["pick"]
            auc[m] = run_log_auc(*sub[pick], chosen_at, exp.floor)
        wins += np.median(auc["acreps"] - auc["creps"]) < 0  # paired, as the main test
    return wins / n_outer


def bootstrap_iqr_difference(x: np.ndarray, y: np.ndarray, n: int = 2000) -> np.ndarray:
    """The bootstrap 95 % interval of IQR(x) − IQR(y), resampling the paired runs."""
    rng = np.random.default_rng(results.BOOT_SEED)
    idx = rng.integers(0, x.shape[0], (n, x.shape[0]))
    return np.percentile(iqr(x[idx]) - iqr(y[idx]), [2.5, 97.5])


# --- how the report prints numbers ----------------------------------------------------


def fmt(x, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, str):
        return x
    return f"{x:.{digits}g}"


def fmt_p(p: float) -> str:
    return f"p = {p:.2g}" if p >= 1e-4 else "p < 1e-4"
