"""Fig. 1's claim: PUBSVE's V̂ is an upper boundary of its training data (the toy of
``pubsve_toy``, written by ``jcps.paper.illustrations`` with its manifest), and the
toy's provenance as the report states it (``fig1_sources``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.experiment import results
from jcps.experiment.provenance import COMPUTED_MANIFEST, computed_provenance
from jcps.paper.verdicts import claim, not_tested, verdict_upper_bound

FOLDER = "pubsve_toy"


def fig1_claims(root: Path) -> list[dict]:
    paper = "V̂ is an upper boundary: V̂(s_i) ≥ r_i on its training data (§3.2)"
    f = root / FOLDER / "iterations.npz"
    if not f.exists():
        return [not_tested("Fig. 1", "fig1_upper_bound", paper, f"{f} is missing")]
    d = results.load_npz(f)
    n_fits = int(d["n_iterations"])
    if any(f"k{k}_upper_train" not in d for k in range(n_fits)):
        why = (
            f"{f} predates V̂ at the training points (only V̂ on the plotting grid): "
            f"regenerate it with `python -m jcps.paper.illustrations {root / FOLDER}`"
        )
        return [not_tested("Fig. 1", "fig1_upper_bound", paper, why)]
    worst, n = np.inf, 0
    for k in range(n_fits):
        # each fit's training set: the support vectors carried into it, then the new samples
        r = np.concatenate([d[f"k{k}_carried_r"], d[f"k{k}_new_r"]])
        v = d[f"k{k}_upper_train"]  # V̂(s_i) at exactly those points
        worst = min(worst, float(np.min(v - r) / (np.ptp(r) or 1.0)))
        n += len(r)
    return [
        claim(
            "Fig. 1",
            "fig1_upper_bound",
            paper,
            f"min (V̂(s_i) − r_i) / range(r) = {worst:.2e} over {n_fits} incremental fits "
            "(V̂ at the training points)",
            "bound check",
            n,
            "H = 100, γ = 10·d̄",
            FOLDER,
            verdict_upper_bound(worst),
            verdict_upper_bound.__doc__,
        )
    ]


def fig1_sources(root: Path) -> dict[str, dict]:
    """{"pubsve_toy": its provenance} for the report's provenance table, where the
    toy's data is there (a folder without a manifest says it has none)."""
    folder = Path(root) / FOLDER
    if not (folder / "iterations.npz").exists():
        return {}
    path = folder / COMPUTED_MANIFEST
    return {FOLDER: computed_provenance(results.load_json(path) if path.exists() else None)}
