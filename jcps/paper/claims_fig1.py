"""Fig. 1's claim: PUBSVE's V̂ is an upper boundary of its training data (the toy of
``pubsve_toy``, written by ``jcps.paper.illustrations``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.experiment import results
from jcps.paper.verdicts import claim, not_tested, verdict_upper_bound


def fig1_claims(root: Path) -> list[dict]:
    paper = "V̂ is an upper boundary: V̂(s_i) ≥ r_i on its training data (§3.2)"
    f = root / "pubsve_toy" / "iterations.npz"
    if not f.exists():
        return [not_tested("Fig. 1", "fig1_upper_bound", paper, f"{f} is missing")]
    d = results.load_npz(f)
    worst, n = np.inf, 0
    for k in range(int(d["n_iterations"])):
        s = np.concatenate([d[f"k{k}_carried_s"], d[f"k{k}_new_s"]])
        r = np.concatenate([d[f"k{k}_carried_r"], d[f"k{k}_new_r"]])
        if f"k{k}_upper_train" in d:
            v = d[f"k{k}_upper_train"]
        else:  # older folders: V̂ on the plotting grid, interpolated
            v = np.interp(s, d["grid"], d[f"k{k}_upper"])
        worst = min(worst, float(np.min(v - r) / (np.ptp(r) or 1.0)))
        n += len(r)
    return [
        claim(
            "Fig. 1",
            "fig1_upper_bound",
            paper,
            f"min (V̂(s_i) − r_i) / range(r) = {worst:.2e} over {int(d['n_iterations'])} "
            "incremental fits",
            "bound check",
            n,
            "H = 100, γ = 10·d̄",
            "pubsve_toy",
            verdict_upper_bound(worst),
            verdict_upper_bound.__doc__,
        )
    ]
