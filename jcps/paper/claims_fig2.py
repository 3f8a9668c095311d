"""Fig. 2's claims, on the Rastrigin: the same optimum, aC-REPS faster, and fast C-REPS
configurations diverging (at the experiment's ridge and, where the study exists, at the
authors' library's; ``divergence_table`` is the report's table of diverging runs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.paper.claims_grid import best_claims, faster_claim, grid_best_claims
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import CONVERGED, DIVERGED, diverged, first_below, fmt_p, wilcoxon
from jcps.paper.verdicts import (
    both_ridges,
    claim,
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
    a, c = exp.best("acreps"), exp.best("creps")
    ea, _ = exp.curve(a)
    ec, _ = exp.curve(c)
    initial = float(np.median(np.concatenate([ea[:, 0], ec[:, 0]])))
    fa, fc = np.maximum(ea[:, -1], exp.floor), np.maximum(ec[:, -1], exp.floor)
    ma, mc = float(np.median(fa)), float(np.median(fc))
    p_same = wilcoxon(fa, fc)
    out = [
        claim(
            "Fig. 2",
            "fig2_same",
            words["same"],
            f"final median error aC-REPS {ma:.2g}, C-REPS {mc:.2g} (initial {initial:.3g}; "
            f"errors below the rounding floor {exp.floor:.2g} count as the floor)",
            f"Wilcoxon {fmt_p(p_same)}",
            ea.shape[0],
            f"{exp.describe(a)} vs {exp.describe(c)}",
            "rastrigin",
            verdict_same_optimum(ma, mc, initial),
            verdict_same_optimum.__doc__,
        ),
        faster_claim(exp, "Fig. 2", "fig2_fast", words["fast"], boot=True),
        divergence_claim(exp, words["div"], studies),
    ]
    return out + best_claims(exp, "Fig. 2")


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
    )
