"""Fig. 2's claims, on the Rastrigin: the same optimum, aC-REPS faster, and fast C-REPS
configurations diverging (at the experiment's ridge and, where the study exists, at the
authors' library's; ``divergence_table`` is the report's table of diverging runs)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from jcps.experiment import results
from jcps.paper.claims_grid import best_claims, faster_claim, grid_best_claims
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import (
    CONVERGED,
    DIVERGED,
    diverged,
    first_below,
    fmt_p,
    mcnemar,
    paired_effect,
    window_mean,
)
from jcps.paper.verdicts import (
    FAMILY,
    both_ridges,
    claim,
    margin_optimum,
    not_tested,
    verdict_diverge,
    verdict_same_optimum,
)


def fig2_claims(root: Path, studies: Path | None) -> list[dict]:
    words = {
        "same": "both methods reach a similar optimum (§4.1)",
        "fast": "aC-REPS is much faster in the beginning (§4.1)",
        "div": "configurations of C-REPS that reach the optimum similarly fast are "
        "unstable: the algorithm diverges after finding a good solution (§4.1)",
    }
    if not (root / "rastrigin" / "manifest.json").exists():
        return [
            not_tested("Fig. 2", f"fig2_{k}", w, "no rastrigin results") for k, w in words.items()
        ]
    exp = Experiment(root / "rastrigin")
    missing = exp.missing()
    if missing:
        out = [not_tested("Fig. 2", f"fig2_{k}", w, missing) for k, w in words.items()]
        return out + grid_best_claims(exp, "Fig. 2")
    out = [
        same_claim(exp, words["same"]),
        faster_claim(exp, "Fig. 2", "fig2_fast", words["fast"], boot=True),
        divergence_claim(exp, words["div"], studies),
    ]
    return out + best_claims(exp, "Fig. 2")


def same_optimum_effects(exp: Experiment) -> tuple[dict, list[dict], str]:
    """aC-REPS's pick − C-REPS's: the final error (primary), the error at chosen_at and
    over the last 2,000 episodes (sensitivity), floored at the rounding level, with the
    margin ``margin_optimum``; and the margin's why."""
    ea, ep = exp.curve(exp.best("acreps"))
    ec, ep_c = exp.curve(exp.best("creps"))  # its own evaluations: update_every may differ
    initial = float(np.median(np.concatenate([ea[:, 0], ec[:, 0]])))
    fa, fc = np.maximum(ea, exp.floor), np.maximum(ec, exp.floor)
    margin, why = margin_optimum(initial)
    i = results.chosen_index(ep, exp.cfg["chosen_at"])
    i_c = results.chosen_index(ep_c, exp.cfg["chosen_at"])
    primary = paired_effect(fa[:, -1], fc[:, -1], "final error", "error", margin)
    sens = [
        paired_effect(fa[:, i], fc[:, i_c], f"error at {int(ep[i]):,}", "error", margin),
        paired_effect(
            window_mean(fa, ep), window_mean(fc, ep_c), "mean over the last 2,000", "error", margin
        ),
    ]
    return primary, sens, why


def at_optimum(exp: Experiment, margin: float) -> dict:
    """Runs of aC-REPS's and C-REPS's picks at the optimum (final error ≤ ``margin``,
    floored at the rounding level): the counts, the discordant pairs (the runs share
    seeds) and the paired exact McNemar p, two-sided."""
    fa = np.maximum(exp.curve(exp.best("acreps"))[0][:, -1], exp.floor) <= margin
    fc = np.maximum(exp.curve(exp.best("creps"))[0][:, -1], exp.floor) <= margin
    only_a, only_c = int(np.sum(fa & ~fc)), int(np.sum(fc & ~fa))
    return {
        "acreps": int(fa.sum()),
        "creps": int(fc.sum()),
        "n": int(fa.size),
        "only_acreps": only_a,
        "only_creps": only_c,
        "p": mcnemar(only_a, only_c),
    }


def same_claim(exp: Experiment, words: str) -> dict:
    """Fig. 2's "similar optimum": equivalence of the final errors within ±δ and no
    difference in the share of runs at the optimum (``verdicts.verdict_same_optimum``)."""
    a, c = exp.best("acreps"), exp.best("creps")
    e, sens, why = same_optimum_effects(exp)
    ea, _ = exp.curve(a)
    ec, _ = exp.curve(c)
    initial = float(np.median(np.concatenate([ea[:, 0], ec[:, 0]])))
    ma = float(np.median(np.maximum(ea[:, -1], exp.floor)))
    mc = float(np.median(np.maximum(ec[:, -1], exp.floor)))
    opt = at_optimum(exp, e["margin"])
    row = claim(
        "Fig. 2",
        "fig2_same",
        words,
        f"final median error aC-REPS {ma:.2g}, C-REPS {mc:.2g} (initial {initial:.3g}; "
        f"errors below the rounding floor {exp.floor:.2g} count as the floor); at the "
        f"optimum (final error ≤ δ = {e['margin']:.3g}): aC-REPS {opt['acreps']}/{opt['n']}, "
        f"C-REPS {opt['creps']}/{opt['n']} runs ({opt['only_acreps']} only aC-REPS, "
        f"{opt['only_creps']} only C-REPS)",
        f"Wilcoxon {fmt_p(e['p'])}; TOST ±{e['margin']:.3g} {fmt_p(e['p_equivalence'])}; "
        f"McNemar (at the optimum, two-sided) {fmt_p(opt['p'])}",
        ea.shape[0],
        f"{exp.describe(a)} vs {exp.describe(c)}",
        "rastrigin",
        None,
        verdict_same_optimum.__doc__ + f" The {why}." + FAMILY,
        pairs=ea.shape[0],
        effect=e,
        sensitivity=sens,
        tests={"difference": e["p"], "equivalence": e["p_equivalence"], "share": opt["p"]},
        decide=functools.partial(_decide_same_optimum, p_share=opt["p"]),
    )
    return row | {"at_optimum": opt}


def _decide_same_optimum(t: dict, p_share):
    # a module-level function (with functools.partial): claims travel between processes
    return verdict_same_optimum(t["equivalence"], t["difference"], t["share"], p_share)


def divergence_table(exp: Experiment) -> list[dict]:
    """Per configuration: runs that reached 1e-2 and later rose above 0.1."""
    a = exp.best("acreps")
    t_a = None
    if a is not None:  # a study may hold C-REPS alone (or be half finished)
        ea, ep_a = exp.curve(a)
        t_a = first_below(np.median(ea, 0), ep_a, CONVERGED)
    rows = []
    for r in exp.rows:
        err, ep = exp.curve(r)
        t = first_below(np.median(err, 0), ep, CONVERGED)
        rows.append(
            {
                "configuration": exp.describe(r),
                "method": r["method"],
                **{k: r[k] for k in exp.traced},
                "update_every": r["update_every"],
                "reach_1e-2_at": t,
                "fast": t is not None and t_a is not None and t <= t_a,
                "diverged": int(diverged(err).sum()),
                "n_runs": int(err.shape[0]),
            }
        )
    return rows


def divergence_summary(exp: Experiment) -> tuple[str, str, int]:
    """The divergence statistic of one grid, its verdict and its C-REPS run count."""
    rows = divergence_table(exp)
    frac = lambda rs: max((r["diverged"] / r["n_runs"] for r in rs), default=0.0)  # noqa: E731
    cr = [r for r in rows if r["method"] == "creps"]
    fast = [r for r in cr if r["fast"]]
    a = exp.describe(exp.best("acreps"))
    a_frac = next(r["diverged"] / r["n_runs"] for r in rows if r["configuration"] == a)
    ridge = exp.cfg.get("hyper", {}).get("ridge", exp.cfg["grid"].get("ridge", ["?"])[0])
    n_cr, n_ar = (
        sum(r["n_runs"] for r in cr),
        sum(r["n_runs"] for r in rows) - sum(r["n_runs"] for r in cr),
    )
    div_a = sum(r["diverged"] for r in rows if r["method"] == "acreps")
    stat = (
        f"ridge {ridge:g}: {len(fast)} C-REPS configurations as fast as aC-REPS's pick, "
        f"up to {frac(fast):.0%} of their runs diverge; all C-REPS "
        f"{sum(r['diverged'] for r in cr)}/{n_cr} runs, all aC-REPS {div_a}/{n_ar}, "
        f"aC-REPS's pick {a_frac:.0%}"
    )
    return stat, verdict_diverge(frac(fast), frac(cr), a_frac), n_cr


def divergence_claim(exp: Experiment, paper: str, studies: Path | None) -> dict:
    """At the Rastrigin's own ridge (1e-10) and, where the study exists, at the authors'
    library's 1e-4: reproduced only if at both ridges, not reproduced if at neither,
    partly otherwise (a finding that holds at one ridge of two depends on the ridge;
    taking the better of the two would give the claim two chances)."""
    stat, verdict, n = divergence_summary(exp)
    source, with_study = "rastrigin", False
    if studies is not None and (studies / "rastrigin_ridge" / "manifest.json").exists():
        st = Experiment(studies / "rastrigin_ridge")
        if not st.missing():
            st_stat, st_verdict, st_n = divergence_summary(st)
            stat += f"; study rastrigin_ridge, {st_stat}"
            n += st_n
            source += ", studies/rastrigin_ridge"
            with_study = True
            verdict = both_ridges(verdict, st_verdict)
    return claim(
        "Fig. 2",
        "fig2_diverge",
        paper,
        stat,
        f"count of runs that reach {CONVERGED:g} and later exceed {DIVERGED:g}",
        n,
        "every C-REPS configuration, at each ridge",
        source,
        verdict,
        verdict_diverge.__doc__ + (" " + both_ridges.__doc__ if with_study else ""),
        no_effect="a count of runs that diverge, per configuration; no paired statistic",
    )
