"""The claims every grid experiment of the paper makes (Figs. 2-4): aC-REPS's pick is
faster than C-REPS's (``faster_claim``) and the paper's configurations are the picks
of the selection protocol (``best_claims``)."""

from __future__ import annotations

import numpy as np

from jcps.experiment import names, results
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import (
    CONVERGED,
    bootstrap_faster,
    first_below,
    fmt,
    fmt_p,
    per_run_auc,
    wilcoxon,
)
from jcps.paper.verdicts import (
    MIN_PAIRS,
    NOT_TESTED,
    claim,
    not_tested,
    verdict_best,
    verdict_better,
)

# The paper's best configurations (update_every, ε), docs/algorithms.md §8.
PAPER_BEST = {
    "rastrigin": {"creps": (200, 1.0), "acreps": (100, 2.0)},
    "catapult": {"creps": (200, 0.5), "acreps": (200, 0.2)},
    "arm": {"creps": (200, 2.0), "acreps": (50, 2.0)},
}


def faster_claim(exp: Experiment, figure: str, key: str, paper: str, boot: bool) -> dict:
    """aC-REPS's pick against C-REPS's: per-run area under the log error up to chosen_at
    (not tested where their results are incomplete: ``Experiment.problems``)."""
    if problem := exp.problems(("creps", "acreps")):
        return not_tested(figure, key, paper, f"incomplete results: {problem}")
    a, c = exp.best("acreps"), exp.best("creps")
    x, y = per_run_auc(exp, a), per_run_auc(exp, c)
    p, diff = wilcoxon(x, y), float(np.median(x - y))
    frac = bootstrap_faster(exp) if boot else None
    ea, ep_a = exp.curve(a)
    ec, ep_c = exp.curve(c)
    lvl = CONVERGED if exp.cfg["env"] == "rastrigin" else None
    stat = (
        f"median per-run log10-area up to {exp.cfg['chosen_at']:,}: aC-REPS {np.median(x):.3g}, "
        f"C-REPS {np.median(y):.3g} (median paired difference {diff:.3g})"
    )
    if lvl is not None:
        stat += (
            f"; median below {lvl:g} after {fmt(first_below(np.median(ea, 0), ep_a, lvl))} vs "
            f"{fmt(first_below(np.median(ec, 0), ep_c, lvl))} episodes"
        )
    test = f"Wilcoxon {fmt_p(p)}"
    if frac is not None:
        test += f"; bootstrap of the selection: aC-REPS faster in {frac:.0%} of 200"
    return claim(
        figure,
        key,
        paper,
        stat,
        test,
        len(x),
        f"{exp.describe(a)} vs {exp.describe(c)}",
        exp.folder.name,
        verdict_better(p, diff, frac),
        verdict_better.__doc__,
        pairs=len(x),
    )


def best_words(env: str, method: str) -> str:
    """The paper's words for its best configuration of ``method`` on ``env``."""
    ue, eps = PAPER_BEST[env][method]
    return f"the best {names.label(method)} configuration is update every {ue}, ε = {eps:g}"


def best_not_tested(env: str, figure: str, why: str) -> list[dict]:
    """``best_claims``' rows where the grid cannot be tested (``Experiment.missing``)."""
    return [
        not_tested(figure, f"best_{env}_{m}", best_words(env, m), why) for m in ("creps", "acreps")
    ]


def grid_best_claims(exp: Experiment, figure: str) -> list[dict]:
    """``best_claims``, unless nothing of the grid can be tested (stale results, a
    method without any: ``Experiment.blocked``); each method's pick is judged on its
    own configurations' files, so one method's missing file leaves the other's claim."""
    if blocked := exp.blocked():
        return best_not_tested(exp.cfg["env"], figure, blocked)
    return best_claims(exp, figure)


def best_claims(exp: Experiment, figure: str) -> list[dict]:
    out = []
    stability = {}
    for method in ("creps", "acreps"):
        key, words = f"best_{exp.cfg['env']}_{method}", best_words(exp.cfg["env"], method)
        if problem := exp.problems((method,)):  # a pick among what is there: no pick
            out.append(not_tested(figure, key, words, f"incomplete results: {problem}"))
            continue
        rows = exp.method_rows(method)
        curves = [exp.curve(r) for r in rows]
        stability[method] = results.pick_stability(curves, exp.cfg["chosen_at"], floor=exp.floor)
        pick = exp.best(method)
        ue, eps = PAPER_BEST[exp.cfg["env"]][method]
        paper_row = next(
            (r for r in rows if r["update_every"] == ue and r.get("epsilon") == eps), None
        )
        if paper_row is None:
            why = "not run yet" if ue in exp.cfg["grid"]["update_every"] else "not in the grid"
            out.append(not_tested(figure, key, words, why))
            continue
        tied = [exp.describe(r).split(" (")[1].rstrip(")") for r in rows if r["tied"]]
        verdict, rule = verdict_best(paper_row is pick, paper_row["tied"]), verdict_best.__doc__
        if pick["n_runs"] < MIN_PAIRS:  # gated as the paired tests are
            verdict = NOT_TESTED
            rule = (
                f"underpowered: {pick['n_runs']} runs a configuration, fewer than {MIN_PAIRS} "
                "(the paired tests' floor): a bootstrap interval of the median of so few "
                "runs spans nearly all of them, and a rerun can pick another. " + rule
            )
        out.append(
            claim(
                figure,
                key,
                words,
                f"pick: {exp.describe(pick)}, median {pick['chosen_median']:.3g} at "
                f"{pick['chosen_at']:,}; the paper's: median {paper_row['chosen_median']:.3g} "
                f"[{paper_row['chosen_ci_low']:.3g}, {paper_row['chosen_ci_high']:.3g}]; "
                f"{len(tied)} of {len(rows)} configurations tied "
                f"({exp.provenance()['configurations']} (method, update_every) done)",
                f"95 % bootstrap CI overlap, ties by log-area; the pick wins "
                f"{stability[method]:.0%} of 200 bootstrap replicates",
                pick["n_runs"],
                exp.describe(pick),
                exp.folder.name,
                verdict,
                rule,
            )
        )
    return out
