"""The report's tables of the studies (``RESULTS/studies``): Fig. 5's variants
(``fig5_study_rows`` and the note on its round robin), the catapult's ridge study and
the arm's ε × σ0 study."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.experiment import results
from jcps.paper.claims_fig5 import active_comparison
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import corrected, marks, wilcoxon_tables

FIG5_STUDIES = {
    "catapult_active": "the paper's protocol (monotonic progress over V̂)",
    "fig5_one_step": "1-step progress (r − the last reward in the context)",
    "fig5_best_reward": "monotonic progress over the best reward so far (no PUBSVE)",
    "fig5_penalty01": "velocity penalty 0.1 (the authors' library)",
    "fig5_gamma": "PUBSVE kernel width γ (0: the rule 10·d̄)",
    "fig5_bonus": "D-UCB's reward bound B (its exploration bonus ∝ B)",
}


def fig5_study_rows(root: Path, studies: Path | None) -> list[dict]:
    rows = []
    for name, what in FIG5_STUDIES.items():
        folder = root / name if name == "catapult_active" else (studies or root) / name
        comp = active_comparison(folder)
        if comp is None or "problem" in comp:  # the provenance table names what is wrong
            continue
        for pt in comp["points"]:
            extra = {k: v for k, v in pt.items() if k in ("gamma", "ducb_B")}
            label = {"gamma": "γ", "ducb_B": "B"}
            rows.append(
                {
                    "study": name,
                    "variant": what + "".join(f", {label[k]} = {v:g}" for k, v in extra.items()),
                    "n": comp["n"],
                    "final_active": pt["final"][0],
                    "final_round_robin": pt["final"][1],
                    "final_p": pt["final_p"],
                    "hill_active": pt["regions"]["[5, 7]"][0],
                    "hill_round_robin": pt["regions"]["[5, 7]"][1],
                    "hill_p": pt["regions"]["[5, 7]"][2],
                    "final_effect": [pt["effects"]["final"][k] for k in EFFECT_KEYS],
                    "rho_positive": pt.get("rho_positive"),
                    "arm_share": pt.get("arm_share"),
                    "source": results.provenance_line(comp["provenance"]),
                    # runs per call of the round robin's sweep (its rounding; docs/sweeps.md)
                    "round_robin_batch": _batch_of(folder, "creps+round_robin__ue200.npz"),
                }
            )
    correct_rows(rows, ("final_p", "hill_p"))
    return rows


EFFECT_KEYS = ("estimate", "ci_low", "ci_high")


def correct_rows(rows: list[dict], keys: tuple[str, ...]) -> None:
    """Holm and BH over the ``keys`` p-values of all ``rows`` (the table's family):
    ``<key>_holm`` and ``<key>_bh`` beside each."""
    h, b = (iter(x) for x in corrected([r[k] for r in rows for k in keys]))
    for r in rows:
        for k in keys:
            r[f"{k}_holm"], r[f"{k}_bh"] = float(next(h)), float(next(b))


def _batch_of(folder: Path, name: str) -> int | None:
    entry = results.read_manifest(folder / "manifest.json").get("configurations", {}).get(name, {})
    return entry.get("n_runs_total")


def fig5_round_robin_note(rows: list[dict]) -> str | None:
    """Where one round-robin configuration (every variant but the velocity penalty
    leaves it unchanged) reads differently between rows, say why: its sweeps ran other
    batches of runs."""
    same = [r for r in rows if r["study"] != "fig5_penalty01"]
    by_value: dict[str, set] = {}
    for r in same:
        by_value.setdefault(f"{r['final_round_robin']:.3f}", set()).add(r["round_robin_batch"])
    batches = list(by_value.values())
    # only where the values split along the batch sizes (recorded, and different)
    if (
        len(by_value) < 2
        or None in set().union(*batches)
        or any(a & b for i, a in enumerate(batches) for b in batches[i + 1 :])
    ):
        return None
    reads = "; ".join(
        f"{v} in sweeps of {', '.join(str(b) for b in sorted(bs))} runs a call"
        for v, bs in by_value.items()
    )
    return (
        "The round robin is the same configuration and seeds in every row but the velocity "
        f"penalty's. Its final error reads {reads}: float32 rounding differs with the batch "
        "shape and grows into other runs (docs/sweeps.md), so a difference of that size "
        "between two rows is the spread of a rerun, and the p-values of rows with the same "
        "active runs move with it."
    )


def ridge_study_rows(studies: Path | None) -> list[dict]:
    """Catapult at update every 200: medians at 7,400 and 15,000 and the three tables,
    per (ridge, ridge_constant, σ0): the marks uncorrected and after Holm over each
    table of the study (``wilcoxon_tables``' ``result_holm``)."""
    if studies is None or not (studies / "catapult_ridge" / "manifest.json").exists():
        return []
    exp = Experiment(studies / "catapult_ridge")
    tables = wilcoxon_tables(exp)
    out = []
    keys = sorted({(r["ridge"], r["ridge_constant"], r["sigma0"]) for r in exp.rows})
    point = lambda r: (r["ridge"], r["ridge_constant"], r["sigma0"])  # noqa: E731
    for ridge, rc, s0 in keys:
        row = {"ridge": ridge, "ridge_constant": rc, "sigma0": s0}
        for method in ("creps", "acreps"):
            for r in exp.method_rows(method):
                if point(r) != (ridge, rc, s0):
                    continue
                row[f"{method}_eps{r['epsilon']:g}"] = (r["chosen_median"], r["final_median"])
        for name, t in tables.items():
            mine = sorted([r for r in t if point(r) == (ridge, rc, s0)], key=lambda r: r["epsilon"])
            row[name] = marks(mine)
            row[f"{name}_holm"] = "".join(r["result_holm"] for r in mine)
        out.append(row)
    return out


def arm_study_rows(studies: Path | None) -> list[dict]:
    if studies is None or not (studies / "arm_sigma" / "manifest.json").exists():
        return []
    exp = Experiment(studies / "arm_sigma")
    out = []
    for r in exp.rows:
        ess, tr = exp.array(r, "ess"), exp.array(r, "trace_sigma")
        out.append(
            {
                "method": r["method"],
                "epsilon": r["epsilon"],
                "sigma0": r["sigma0"],
                "median_7500": r["chosen_median"],
                "q25": r["chosen_q25"],
                "q75": r["chosen_q75"],
                "ess_first": float(np.median(ess[:, 0])),
                "ess_median": float(np.median(ess)),
                "trace_sigma_final": float(np.median(tr[:, -1])),
                "best_for_sigma0": False,
            }
        )
    for m in ("creps", "acreps"):
        for s0 in {r["sigma0"] for r in out}:
            mine = [r for r in out if r["method"] == m and r["sigma0"] == s0]
            min(mine, key=lambda r: r["median_7500"])["best_for_sigma0"] = True
    return out
