"""The report's verdicts: the verdict words, one claim row (``claim``), the family
correction over all rows (``apply_family``), the equivalence margins (``margin_*``)
and the rule of every claim of the paper's figures (the ``verdict_*`` functions; each
says its rule in its docstring, which the report prints beside the verdict).

Verdicts are three-way where a test decides them: reproduced (the claim is shown),
not reproduced (its opposite or its absence within a stated margin is shown),
inconclusive (neither); "partly" only where a rule names its middle case.

The rules of the outlook sections are beside their claims, in ``report_outlook`` and
``report_selection``.
"""

from __future__ import annotations

import numpy as np

from jcps.paper.stats import ALPHA, benjamini_hochberg, holm

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_TESTED = (
    "reproduced",
    "partly",
    "not reproduced",
    "not tested",
)
INCONCLUSIVE = "inconclusive"
MIN_PAIRS = 6  # with fewer pairs the smallest two-sided Wilcoxon p is above 0.05
MARGIN_FRACTION = 0.05  # the equivalence margins' fraction (see ``margin_error``)
OPTIMUM = 1e-3  # "at the optimum": within this fraction of the initial median error
NO_EFFECT = "a bound check or a count: no paired statistic"


def claim(
    figure, key, paper, statistic, test, n, configuration, source, verdict, rule,
    pairs=None, effect=None, sensitivity=(), tests=None, decide=None, no_effect=None,
):  # fmt: skip
    """One row of the report. ``effect``: ``stats.paired_effect`` of the row's primary
    statistic at its declared snapshot (``sensitivity``: the same at the other
    snapshots, reported, not tested); ``no_effect``: why there is none. ``tests``:
    {name: uncorrected p} of every test the verdict reads, which enter the report's
    family (``apply_family``); ``decide(p)`` gives the verdict from such a dict, so
    the family-corrected verdict is computed again in ``apply_family`` (``verdict``
    is the uncorrected one where ``decide`` is given). With ``pairs`` <
    ``MIN_PAIRS`` a paired test cannot reach p < 0.05 whatever the data, so the
    verdict is "not tested" (underpowered) and the row enters no family."""
    tests = dict(tests or {})
    if decide is not None:
        verdict = decide(tests)
    if pairs is not None and pairs < MIN_PAIRS:
        verdict, decide, tests = NOT_TESTED, None, {}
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
        "effect": effect,
        "no_effect": None if effect is not None else (no_effect or NO_EFFECT),
        "sensitivity": list(sensitivity),
        "tests": {k: {"p": float(v)} for k, v in tests.items()},
        "_decide": decide,
    }


def not_tested(figure, key, paper, why):
    return claim(figure, key, paper, "–", "–", 0, "–", "–", NOT_TESTED, why, no_effect=why)


def apply_family(claims: list[dict]) -> dict:
    """Holm (family-wise) and Benjamini–Hochberg (false discovery rate) over every
    test of every tested row (the family: each p-value a verdict reads); writes each
    test's ``p_holm`` and ``p_bh``, keeps the uncorrected verdict as
    ``verdict_uncorrected`` and decides the verdict again from the Holm-corrected p.
    Returns the family's size and method. Drops the rows' ``_decide`` (not data)."""
    keys = [(i, k) for i, c in enumerate(claims) for k in c.get("tests", {})]
    p = [claims[i]["tests"][k]["p"] for i, k in keys]
    if p:
        for (i, k), h, b in zip(keys, holm(p), benjamini_hochberg(p), strict=True):
            claims[i]["tests"][k].update(p_holm=float(h), p_bh=float(b))
    for c in claims:
        decide = c.pop("_decide", None)
        c["verdict_uncorrected"] = c["verdict"]
        if decide is not None:
            c["verdict"] = decide({k: t["p_holm"] for k, t in c["tests"].items()})
    return {"size": len(p), "correction": "Holm (verdicts); Benjamini–Hochberg shown"}


def margin_error(reference: float, what: str = "the reference's median") -> tuple[float, str]:
    """The equivalence margin of an error statistic: ``MARGIN_FRACTION`` of the
    reference's level at the same snapshot, and the sentence that says why."""
    m = MARGIN_FRACTION * abs(float(reference))
    why = (
        f"margin δ = {m:.3g} = {MARGIN_FRACTION:.0%} of {what} ({reference:.3g}): a gap "
        "smaller than a twentieth of the level is below what the paper's curves resolve "
        "and what its words ('about equal', 'slightly better') distinguish"
    )
    return m, why


def margin_optimum(initial: float) -> tuple[float, str]:
    """The margin of a Rastrigin error: ``OPTIMUM`` × the initial median error (its
    errors fall over seven decades to the optimum, so a fraction of the level would
    sit below the rounding floor)."""
    m = OPTIMUM * float(initial)
    why = (
        f"margin δ = {m:.3g} = {OPTIMUM:g} × the initial median error ({initial:.3g}): an "
        "error below a thousandth of the initial one is at the optimum on the paper's "
        "log-scale figure, so errors within δ of each other reach the same optimum "
        "(errors below the rounding floor count as the floor)"
    )
    return m, why


def margin_log_area(initial: float, final: float) -> tuple[float, str]:
    """The margin of a per-run log10-area: ``MARGIN_FRACTION`` of the decades the
    median curves fall (log10 initial median − log10 of the lower final median)."""
    span = abs(np.log10(initial) - np.log10(final))
    m = MARGIN_FRACTION * span
    why = (
        f"margin δ = {m:.3g} decades = {MARGIN_FRACTION:.0%} of the {span:.3g} decades the "
        "median curves fall from the initial error: the area between two curves "
        "smaller than a twentieth of the learning that happened is not 'much faster' "
        "and is 'as fast'"
    )
    return m, why


# --- verdict rules --------------------------------------------------------------


def verdict_upper_bound(worst_relative: float) -> str:
    """Reproduced if V̂(s_i) ≥ r_i − 1e-3·range(r) on every training sample."""
    return REPRODUCED if worst_relative >= -1e-3 else NOT_REPRODUCED


FAMILY = (
    " p-values are Holm-corrected over the report's whole family (every test a verdict "
    "reads); the uncorrected verdict is in report.json."
)


def verdict_better(
    p: float, diff: float, boot: float | None = None, p_small: float | None = None
) -> str:
    """Reproduced if the paired test is significant in the paper's direction (the
    Hodges–Lehmann effect < 0) and, where a bootstrap over the whole selection is
    given, ≥ 95 % of its replicates agree; partly if only one of those two holds (the
    only middle case). Otherwise not reproduced if the difference is significant the
    other way or the gain is shown smaller than the margin δ (one-sided signed-rank
    test of H0: a gain ≥ δ, p < 0.05); inconclusive if neither."""
    sig = p < ALPHA and diff < 0
    if boot is not None:
        robust = boot >= 0.95
        if sig or robust:
            return REPRODUCED if sig and robust else PARTLY
    elif sig:
        return REPRODUCED
    if (p < ALPHA and diff > 0) or (p_small is not None and p_small < ALPHA):
        return NOT_REPRODUCED
    return INCONCLUSIVE


def verdict_equal(p_equivalence: float, p: float) -> str:
    """Sameness ("about equal", "a similar optimum"): reproduced if equivalence within
    ±δ is shown (two one-sided signed-rank tests, TOST, p < 0.05); not reproduced if,
    without that, a difference is shown (two-sided paired Wilcoxon p < 0.05);
    inconclusive if neither (p ≥ 0.05 alone is no evidence of sameness)."""
    if p_equivalence < ALPHA:
        return REPRODUCED
    return NOT_REPRODUCED if p < ALPHA else INCONCLUSIVE


def verdict_same_optimum(p_equivalence: float, p: float, p_share: float,
                          p_share_uncorrected: float) -> str:  # fmt: skip
    """ "A similar optimum" needs both parts: the final errors' location equivalent
    within ±δ (TOST p < 0.05) and the share of runs at the optimum (final error ≤ δ)
    not different (the paired exact McNemar test, two-sided). Reproduced if the
    location is equivalent and the shares do not differ even uncorrected (McNemar
    p ≥ 0.05 before the family's correction: a correction must not make sameness
    easier to show); not reproduced if the shares differ (McNemar p < 0.05 after the
    correction) or, without the location's equivalence, the locations differ
    (Wilcoxon p < 0.05); inconclusive otherwise (neither shown, or a share difference
    significant only uncorrected). The location test alone passes stuck runs as long
    as most runs reach the optimum; an equivalence of the shares is not required (at
    50 runs no useful margin on a share could be shown)."""
    if p_share < ALPHA:
        return NOT_REPRODUCED
    if p_equivalence < ALPHA:
        return REPRODUCED if p_share_uncorrected >= ALPHA else INCONCLUSIVE
    return NOT_REPRODUCED if p < ALPHA else INCONCLUSIVE


def verdict_noninferior(p_noninferior: float, p: float, diff: float) -> str:
    """ "At least as fast" (lower is better): reproduced if non-inferiority is shown
    (one-sided signed-rank test of H0: worse by δ or more, p < 0.05); not reproduced
    if, without that, it is significantly worse (two-sided p < 0.05, effect > 0);
    inconclusive otherwise."""
    if p_noninferior < ALPHA:
        return REPRODUCED
    return NOT_REPRODUCED if p < ALPHA and diff > 0 else INCONCLUSIVE


def verdict_hill(
    p: float, diff: float, extra_gain: float, p_extra: float, p_small: float | None = None
) -> str:
    """Reproduced if active selection is significantly better inside [5, 7] (paired,
    Hodges–Lehmann effect < 0) and its gain there is significantly larger than
    outside ("primarily": a one-sided signed-rank test of the per-run gain inside
    [5, 7] minus the gain outside, H1: larger inside, the claim's direction); partly
    if only the first holds; not reproduced if it is
    significantly worse inside [5, 7] or its gain there is shown smaller than δ
    (one-sided, p < 0.05); inconclusive otherwise."""
    better = p < ALPHA and diff < 0
    primarily = p_extra < ALPHA and extra_gain > 0
    if better:
        return REPRODUCED if primarily else PARTLY
    if (p < ALPHA and diff > 0) or (p_small is not None and p_small < ALPHA):
        return NOT_REPRODUCED
    return INCONCLUSIVE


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
    """Not reproduced if the counts contradict the claim (aC-REPS stalls in ≥ 2 runs,
    or C-REPS in fewer than 2); reproduced if no aC-REPS run stalls and the paired
    exact McNemar test (one-sided: runs share seeds) gives p < 0.05; partly
    otherwise (C-REPS stalls in ≥ 2 runs, aC-REPS in at most 1, not significantly
    fewer)."""
    if n_a >= 2 or n_c < 2:
        return NOT_REPRODUCED
    return REPRODUCED if n_a == 0 and p < ALPHA else PARTLY


def verdict_best(is_pick: bool, is_tied: bool) -> str:
    """Reproduced if the paper's configuration is the pick, partly if it is tied with
    the pick (its CI overlaps the best), not reproduced otherwise."""
    return REPRODUCED if is_pick else PARTLY if is_tied else NOT_REPRODUCED


def verdict_arm(n_ok: int, n_against: int = 0) -> str:
    """Three tests (faster: per-run log-area; better final error; smaller spread:
    the bootstrap CI of the IQR difference below 0): all three reproduced, one or
    two partly; none: not reproduced if a test is significant the other way,
    inconclusive otherwise."""
    if n_ok:
        return REPRODUCED if n_ok == 3 else PARTLY
    return NOT_REPRODUCED if n_against else INCONCLUSIVE
