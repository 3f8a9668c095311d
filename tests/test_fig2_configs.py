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
