"""The claims every grid experiment of the paper makes (Figs. 2-4): aC-REPS's pick is
faster than C-REPS's (``faster_claim``) and the paper's configurations are the picks
of the selection protocol (``best_claims``)."""

from __future__ import annotations

import functools

import numpy as np

from jcps.experiment import names, results
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import (
    CONVERGED,
    bootstrap_faster,
    first_below,
    fmt,
    fmt_p,
    paired_effect,
    run_log_auc,
)
from jcps.paper.verdicts import (
    FAMILY,
    MIN_PAIRS,
    NOT_TESTED,
    claim,
    margin_log_area,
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


def log_area_effects(a: tuple, c: tuple, upto: int) -> tuple[dict, list[dict], str]:
    """Paired effects of two runs' curves ``a`` and ``c`` (each (errors [R, T],
    episodes, floor)): the primary, per-run log10-area up to ``upto``, with the margin
    ``margin_log_area`` of the median curves; as sensitivity the log-area up to the
    final episode and the log10 error at ``upto``. Returns them and the margin's why."""
    (ea, ep_a, fl_a), (ec, ep_c, fl_c) = a, c
    initial = float(np.median(np.concatenate([ea[:, 0], ec[:, 0]])))
    final = min(np.median(np.maximum(ea[:, -1], fl_a)), np.median(np.maximum(ec[:, -1], fl_c)))
    margin, why = margin_log_area(initial, float(final))
    x, y = run_log_auc(ea, ep_a, upto, fl_a), run_log_auc(ec, ep_c, upto, fl_c)
    primary = paired_effect(x, y, f"per-run log10-area up to {upto:,}", "decades", margin)
    to_end = (
        run_log_auc(ea, ep_a, int(ep_a[-1]), fl_a),
        run_log_auc(ec, ep_c, int(ep_c[-1]), fl_c),
    )
    ia, ic = results.chosen_index(ep_a, upto), results.chosen_index(ep_c, upto)
    at = (np.log10(np.maximum(ea[:, ia], fl_a)), np.log10(np.maximum(ec[:, ic], fl_c)))
    sensitivity = [
        paired_effect(*to_end, "per-run log10-area up to the final episode", "decades", margin),
        paired_effect(*at, f"log10 error at {upto:,}", "decades"),
    ]
    return primary, sensitivity, why


def faster_claim(exp: Experiment, figure: str, key: str, paper: str, boot: bool) -> dict:
    """aC-REPS's pick against C-REPS's: per-run area under the log error up to chosen_at
    (not tested where their results are incomplete: ``Experiment.problems``)."""
    if problem := exp.problems(("creps", "acreps")):
        return not_tested(figure, key, paper, f"incomplete results: {problem}")
    a, c = exp.best("acreps"), exp.best("creps")
    ea, ep_a = exp.curve(a)
    ec, ep_c = exp.curve(c)
    e, sens, why = log_area_effects(
        (ea, ep_a, exp.floor), (ec, ep_c, exp.floor), exp.cfg["chosen_at"]
    )
    x = run_log_auc(ea, ep_a, exp.cfg["chosen_at"], exp.floor)
    y = run_log_auc(ec, ep_c, exp.cfg["chosen_at"], exp.floor)
    frac = bootstrap_faster(exp) if boot else None
    lvl = CONVERGED if exp.cfg["env"] == "rastrigin" else None
    stat = (
        f"median per-run log10-area up to {exp.cfg['chosen_at']:,}: aC-REPS {np.median(x):.3g}, "
        f"C-REPS {np.median(y):.3g} (median paired difference {np.median(x - y):.3g})"
    )
    if lvl is not None:
        stat += (
            f"; median below {lvl:g} after {fmt(first_below(np.median(ea, 0), ep_a, lvl))} vs "
            f"{fmt(first_below(np.median(ec, 0), ep_c, lvl))} episodes"
        )
    test = f"Wilcoxon {fmt_p(e['p'])}; gain < {e['margin']:.3g} {fmt_p(e['p_small_gain'])}"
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
        None,
        verdict_better.__doc__ + f" The {why}." + FAMILY,
        pairs=len(x),
        effect=e,
        sensitivity=sens,
        tests={"difference": e["p"], "small gain": e["p_small_gain"]},
        decide=functools.partial(_decide_better, estimate=e["estimate"], frac=frac),
    )


def _decide_better(t: dict, estimate, frac):
    # a module-level function (with functools.partial): claims travel between processes
    return verdict_better(t["difference"], estimate, frac, t["small gain"])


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
                no_effect="a selection among configurations (bootstrap CI overlap of the "
                "medians, ties by log-area), not a paired test",
            )
        )
    return out
