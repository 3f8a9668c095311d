"""The report's verdicts: the four verdict words, one claim row (``claim``) and the rule
of every claim of the paper's figures (the ``verdict_*`` functions; each says its rule
in its docstring, which the report prints beside the verdict).

The rules of the outlook sections are beside their claims, in ``report_outlook`` and
``report_selection``.
"""

from __future__ import annotations

from jcps.paper.stats import ALPHA

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_TESTED = (
    "reproduced",
    "partly",
    "not reproduced",
    "not tested",
)
MIN_PAIRS = 6  # with fewer pairs the smallest two-sided Wilcoxon p is above 0.05


def claim(figure, key, paper, statistic, test, n, configuration, source, verdict, rule, pairs=None):
    """One row of the report; with ``pairs`` < ``MIN_PAIRS`` a paired test cannot
    reach p < 0.05 whatever the data, so the verdict is "not tested" (underpowered)."""
    if pairs is not None and pairs < MIN_PAIRS:
        verdict = NOT_TESTED
        rule = (
            f"underpowered: with {pairs} paired runs the smallest two-sided Wilcoxon p "
            f"is {2 / 2**pairs:.3g} ≥ {ALPHA}. " + rule
        )
    return {
        "figure": figure,
        "id": key,
        "paper": paper,
        "statistic": statistic,
        "test": test,
        "n": n,
        "configuration": configuration,
        "source": source,
        "verdict": verdict,
        "rule": rule,
    }


def not_tested(figure, key, paper, why):
    return claim(figure, key, paper, "–", "–", 0, "–", "–", NOT_TESTED, why)


# --- verdict rules --------------------------------------------------------------


def verdict_upper_bound(worst_relative: float) -> str:
    """Reproduced if V̂(s_i) ≥ r_i − 1e-3·range(r) on every training sample."""
    return REPRODUCED if worst_relative >= -1e-3 else NOT_REPRODUCED


def verdict_same_optimum(med_a: float, med_c: float, initial: float) -> str:
    """Reproduced if both final medians are at most 1e-3 times the initial median
    error (both at the optimum; errors below the rounding floor count as the floor);
    partly if one is."""
    ok = [m <= 1e-3 * initial for m in (med_a, med_c)]
    return REPRODUCED if all(ok) else PARTLY if any(ok) else NOT_REPRODUCED


def verdict_better(p: float, diff: float, boot: float | None = None) -> str:
    """Reproduced if the paired test is significant in the paper's direction (diff < 0)
    and, where a bootstrap over the whole selection is given, ≥ 95 % of its replicates
    agree; partly if only one of the two holds; not reproduced otherwise."""
    sig = p < ALPHA and diff < 0
    if boot is None:
        return REPRODUCED if sig else NOT_REPRODUCED
    robust = boot >= 0.95
    return REPRODUCED if sig and robust else PARTLY if sig or robust else NOT_REPRODUCED


def verdict_hill(p: float, diff: float, extra_gain: float, p_extra: float) -> str:
    """Reproduced if active selection is significantly better inside [5, 7] (paired,
    median difference < 0) and its gain there is significantly larger than outside
    ("primarily"); partly if only the first holds; not reproduced otherwise."""
    better = p < ALPHA and diff < 0
    primarily = p_extra < ALPHA and extra_gain > 0
    return REPRODUCED if better and primarily else PARTLY if better else NOT_REPRODUCED


def verdict_equal(p: float) -> str:
    """ "About equal": reproduced if the paired test finds no difference (p ≥ 0.05);
    this is the absence of evidence of a difference, not a proof of equality."""
    return REPRODUCED if p >= ALPHA else NOT_REPRODUCED


def verdict_diverge(fast_max: float, any_max: float, acreps_frac: float) -> str:
    """Reproduced if a fast C-REPS configuration (its median reaches 1e-2 no later than
    aC-REPS's pick) has ≥ 10 % diverging runs and aC-REPS's pick < 10 %; partly if
    any C-REPS configuration has ≥ 10 %; not reproduced otherwise."""
    if fast_max >= 0.1 and acreps_frac < 0.1:
        return REPRODUCED
    return PARTLY if any_max >= 0.1 else NOT_REPRODUCED


def both_ridges(here: str, study: str) -> str:
    """With the study, each ridge (1e-10 here, 1e-4 in the study) is judged so: the
    verdict is that where both agree, partly where they differ."""
    return here if here == study else PARTLY


def verdict_tables(n_good: int) -> str:
    """A table is good if it has no "−" and "+" in at least half its cells (the
    paper's table: "+" and "o" only, mostly "+"), with the paper's uncorrected marks:
    reproduced if all three (final, chosen-at, last 2,000) are, partly if one or two.
    The statistic also counts "−" after Holm's correction over the table's cells."""
    return REPRODUCED if n_good == 3 else PARTLY if n_good else NOT_REPRODUCED


def verdict_stall(n_c: int, n_a: int, p: float) -> str:
    """Reproduced if ≥ 2 C-REPS runs stall, no aC-REPS run does and the paired exact
    McNemar test (one-sided: runs share seeds) gives p < 0.05; partly if C-REPS
    stalls more often; else not."""
    if n_c >= 2 and n_a == 0 and p < ALPHA:
        return REPRODUCED
    return PARTLY if n_c > n_a else NOT_REPRODUCED


def verdict_best(is_pick: bool, is_tied: bool) -> str:
    """Reproduced if the paper's configuration is the pick, partly if it is tied with
    the pick (its CI overlaps the best), not reproduced otherwise."""
    return REPRODUCED if is_pick else PARTLY if is_tied else NOT_REPRODUCED


def verdict_arm(n_ok: int) -> str:
    """Three tests (faster: per-run log-area; better final median; smaller spread:
    the bootstrap CI of the IQR difference below 0): all three reproduced, one or
    two partly, none not reproduced."""
    return REPRODUCED if n_ok == 3 else PARTLY if n_ok else NOT_REPRODUCED
