"""Fig. 2 at the paper's configurations and both ridges (jcps/paper/claims_fig2_configs.py),
checked against the stored arrays read with plain ``np.load``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jcps.paper import claims_fig2_configs
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import fmt

PAPER = Path(__file__).resolve().parent.parent / "results/paper"


def _npz(path: Path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def test_with_picks_reads_the_paper_configurations():
    exp = claims_fig2_configs.with_picks(
        Experiment(PAPER / "rastrigin"), {"creps": (200, 1.0), "acreps": (100, 2.0)}
    )
    assert exp.describe(exp.best("creps")) == "creps (update every 200, ε = 1)"
    assert exp.describe(exp.best("acreps")) == "acreps (update every 100, ε = 2)"
    with pytest.raises(KeyError, match="update every 300"):
        claims_fig2_configs.with_picks(exp, {"creps": (300, 1.0)})


def test_fig2_at_the_paper_configurations_against_the_raw_arrays():
    rows, skipped = claims_fig2_configs.fig2_rows(PAPER, PAPER / "studies")
    assert not skipped and [(r["ridge"], r["configurations"]) for r in rows] == [
        ("1e-10", "picks"),
        ("1e-10", "paper's"),
        ("1e-4", "picks"),
        ("1e-4", "paper's"),
    ]
    # the medians' first evaluation below 1e-2, from the raw arrays
    first = {}
    for m, ue, eps in (("creps", 200, 1.0), ("acreps", 100, 2.0)):
        raw = _npz(PAPER / f"rastrigin/{m}__ue{ue}.npz")
        g = int(np.flatnonzero(raw["epsilon"] == eps)[0])
        med = np.median(raw["test_error"][g], axis=0)
        first[m] = int(raw["episodes"][np.flatnonzero(med < 1e-2)[0]])
    fast = rows[1]["claims"][1]
    assert f"after {fmt(first['acreps'])} vs {fmt(first['creps'])} episodes" in fast["statistic"]
    # at ridge 1e-4 the paper's C-REPS configuration diverges: count it from the arrays
    raw = _npz(PAPER / "studies/rastrigin_ridge/creps__ue200.npz")
    g = int(np.flatnonzero(raw["epsilon"] == 1.0)[0])
    err = raw["test_error"][g]
    reached = np.cumsum(err < 1e-2, axis=1) > 0
    n_div = int(np.sum(np.any(reached[:, :-1] & (err[:, 1:] > 0.1), axis=1)))
    div = rows[3]["claims"][2]["statistic"]
    assert f"creps (update every 200, ε = 1, ridge = 0.0001): {n_div}/50 runs diverge" in div


def test_similar_optimum_counts_runs_at_the_optimum_against_the_raw_arrays():
    """fig2_same at the picks: the runs at the optimum (final error ≤ δ = 1e-3 × the
    initial median) per method and the exact two-sided McNemar p, from ``np.load`` and
    a binomial sum; the verdict reads the share test too."""
    from math import comb

    from jcps.paper.claims_fig2 import same_claim

    exp = Experiment(PAPER / "rastrigin")
    row = same_claim(exp, "w")
    raw = {}
    for m in ("acreps", "creps"):
        pick = exp.best(m)
        r = _npz(PAPER / f"rastrigin/{m}__ue{pick['update_every']}.npz")
        raw[m] = r["test_error"][int(np.flatnonzero(r["epsilon"] == pick["epsilon"])[0])]
    margin = 1e-3 * np.median(np.concatenate([raw["acreps"][:, 0], raw["creps"][:, 0]]))
    at = {m: raw[m][:, -1] <= margin for m in raw}  # the rounding floor is far below δ
    only_a = int(np.sum(at["acreps"] & ~at["creps"]))
    only_c = int(np.sum(at["creps"] & ~at["acreps"]))
    k, n = min(only_a, only_c), only_a + only_c
    p = min(1.0, 2 * sum(comb(n, i) for i in range(k + 1)) / 2**n)
    opt = row["at_optimum"]
    assert (opt["acreps"], opt["creps"]) == (int(at["acreps"].sum()), int(at["creps"].sum()))
    assert (opt["only_acreps"], opt["only_creps"]) == (only_a, only_c)
    assert opt["p"] == pytest.approx(p, rel=1e-12)
    assert row["tests"]["share"]["p"] == pytest.approx(p, rel=1e-12)
    assert f"aC-REPS {opt['acreps']}/50, C-REPS {opt['creps']}/50 runs" in row["statistic"]


def test_verdict_same_optimum_needs_both_parts():
    from jcps.paper import verdicts

    v = verdicts.verdict_same_optimum
    assert v(0.01, 0.5, 0.6, 0.6) == verdicts.REPRODUCED
    assert v(0.01, 0.5, 0.2, 0.03) == verdicts.INCONCLUSIVE  # shares differ uncorrected only
    assert v(0.01, 0.5, 0.01, 0.001) == verdicts.NOT_REPRODUCED  # the shares differ
    assert v(0.3, 0.01, 0.6, 0.6) == verdicts.NOT_REPRODUCED  # the locations differ
    assert v(0.3, 0.5, 0.6, 0.6) == verdicts.INCONCLUSIVE
