"""Fig. 4's claims, on the arm: aC-REPS learns faster, better and more reliably, and
the paper's configurations are the picks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.paper.claims_grid import best_claims, grid_best_claims
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import ALPHA, bootstrap_iqr_difference, fmt_p, iqr, per_run_auc, wilcoxon
from jcps.paper.verdicts import claim, not_tested, verdict_arm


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
    a, c = exp.best("acreps"), exp.best("creps")
    x, y = per_run_auc(exp, a), per_run_auc(exp, c)
    p_auc = wilcoxon(x, y)
    ea, _ = exp.curve(a)
    ec, _ = exp.curve(c)
    p_final = wilcoxon(ea[:, -1], ec[:, -1])
    lo, hi = bootstrap_iqr_difference(ea[:, -1], ec[:, -1])
    ok = [
        p_auc < ALPHA and np.median(x - y) < 0,
        p_final < ALPHA and np.median(ea[:, -1] - ec[:, -1]) < 0,
        hi < 0,
    ]
    return [
        claim(
            "Fig. 4",
            "fig4_arm",
            words,
            f"median final landing error aC-REPS {np.median(ea[:, -1]):.3g} m, C-REPS "
            f"{np.median(ec[:, -1]):.3g} m; per-run log-area up to {exp.cfg['chosen_at']:,}: "
            f"{np.median(x):.3g} vs {np.median(y):.3g}; IQR of the final error "
            f"{iqr(ea[:, -1]):.3g} vs {iqr(ec[:, -1]):.3g} m",
            f"Wilcoxon log-area {fmt_p(p_auc)}, final {fmt_p(p_final)}; bootstrap 95 % CI of "
            f"the IQR difference [{lo:.3g}, {hi:.3g}]",
            ea.shape[0],
            f"{exp.describe(a)} vs {exp.describe(c)}",
            "arm",
            verdict_arm(sum(ok)),
            verdict_arm.__doc__,
            pairs=ea.shape[0],
        ),
        *best_claims(exp, "Fig. 4"),
    ]
