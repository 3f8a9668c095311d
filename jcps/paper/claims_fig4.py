"""Fig. 4's claims, on the arm: aC-REPS learns faster, better and more reliably, and
the paper's configurations are the picks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.paper.claims_grid import best_claims, grid_best_claims, log_area_effects
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import ALPHA, bootstrap_iqr_difference, fmt_p, iqr, paired_effect, run_log_auc
from jcps.paper.verdicts import FAMILY, claim, not_tested, verdict_arm


def fig4_claims(root: Path) -> list[dict]:
    words = "aC-REPS learns good policies fast and reliably; C-REPS is slower and less "
    words += "reliable (§4.3, Fig. 4b)"
    if not (root / "arm" / "manifest.json").exists():
        return [not_tested("Fig. 4", "fig4_arm", words, "no arm results")]
    exp = Experiment(root / "arm")
    missing = exp.missing()
    if missing:
        return [
            not_tested("Fig. 4", "fig4_arm", words, missing),
            *grid_best_claims(exp, "Fig. 4"),
        ]
    return [arm_claim(exp, words), *best_claims(exp, "Fig. 4")]


def arm_claim(exp: Experiment, words: str) -> dict:
    """Faster (log-area, primary), better (final error) and more reliable (IQR)."""
    a, c = exp.best("acreps"), exp.best("creps")
    ea, ep_a = exp.curve(a)
    ec, ep_c = exp.curve(c)
    upto = exp.cfg["chosen_at"]
    e, sens, _ = log_area_effects((ea, ep_a, exp.floor), (ec, ep_c, exp.floor), upto)
    x, y = run_log_auc(ea, ep_a, upto, exp.floor), run_log_auc(ec, ep_c, upto, exp.floor)
    final = paired_effect(ea[:, -1], ec[:, -1], "final landing error", "m")
    lo, hi = bootstrap_iqr_difference(ea[:, -1], ec[:, -1])

    def decide(t: dict) -> str:
        ok = [
            t["log-area"] < ALPHA and e["estimate"] < 0,
            t["final"] < ALPHA and final["estimate"] < 0,
            hi < 0,
        ]
        against = [
            t["log-area"] < ALPHA and e["estimate"] > 0,
            t["final"] < ALPHA and final["estimate"] > 0,
            lo > 0,
        ]
        return verdict_arm(sum(ok), sum(against))

    return claim(
        "Fig. 4",
        "fig4_arm",
        words,
        f"median final landing error aC-REPS {np.median(ea[:, -1]):.3g} m, C-REPS "
        f"{np.median(ec[:, -1]):.3g} m; per-run log-area up to {upto:,}: "
        f"{np.median(x):.3g} vs {np.median(y):.3g}; IQR of the final error "
        f"{iqr(ea[:, -1]):.3g} vs {iqr(ec[:, -1]):.3g} m",
        f"Wilcoxon log-area {fmt_p(e['p'])}, final {fmt_p(final['p'])}; bootstrap 95 % CI "
        f"of the IQR difference [{lo:.3g}, {hi:.3g}]",
        ea.shape[0],
        f"{exp.describe(a)} vs {exp.describe(c)}",
        "arm",
        None,
        verdict_arm.__doc__ + FAMILY,
        pairs=ea.shape[0],
        effect=e,
        sensitivity=[final, *sens],
        tests={"log-area": e["p"], "final": final["p"]},
        decide=decide,
    )
