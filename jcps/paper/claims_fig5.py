"""Fig. 5's claims, on the catapult with active context selection: ``active_comparison``
(active against round robin, one results folder) and the three claims of §5."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.experiment import results
from jcps.paper.results_folder import input_problem
from jcps.paper.stats import (
    REGIONS,
    fmt_p,
    paired_effect,
    region_errors,
    wilcoxon,
    window_mean,
)
from jcps.paper.verdicts import (
    FAMILY,
    claim,
    margin_error,
    not_tested,
    verdict_better,
    verdict_equal,
    verdict_hill,
)

SELECTIONS = ("+active", "+round_robin")  # Fig. 5 compares these two configurations
SNAPSHOTS = {
    "early": "mean error at episode 1,000",
    "final": "mean error at the final episode",
    "last_2000": "mean error over the last 2,000 episodes",
    "hill": "final error over s ∈ [5, 7]",
}


def fig5_effects(ea, er, ep, fa, fr, hill) -> dict:
    """Per snapshot: ``paired_effect`` of active − round robin (m), each with the margin
    ``margin_error`` of the round robin's median there."""
    early = results.chosen_index(ep, 1000)
    pairs = {
        "early": (ea[:, early], er[:, early]),
        "final": (ea[:, -1], er[:, -1]),
        "last_2000": (window_mean(ea, ep), window_mean(er, ep)),
        "hill": (fa[:, hill].mean(1), fr[:, hill].mean(1)),
    }
    out = {}
    for name, (x, y) in pairs.items():
        margin, _ = margin_error(float(np.median(y)))
        out[name] = paired_effect(x, y, SNAPSHOTS[name], "m", margin)
        out[name]["reference"] = float(np.median(y))
    return out


def active_comparison(folder: Path) -> dict | None:
    """Fig. 5's statistics for one results folder (active vs round robin); None where
    the folder holds no such pair; ``{"problem": why}`` where their files are missing
    or unreadable or their errors not finite (``input_problem``)."""
    if not (folder / "manifest.json").exists():
        return None
    manifest, runs = results.load_runs(folder)
    listed = manifest["config"]["methods"]
    pair = tuple(next((m for m in listed if m.endswith(s)), None) for s in SELECTIONS)
    if None in pair:
        return None
    if problem := input_problem(manifest, runs, pair, ("test_error", "final_context_errors")):
        return {"problem": problem}
    act = next(v for (m, _), v in runs.items() if m == pair[0])
    rr = next(v for (m, _), v in runs.items() if m == pair[1])
    out = {"n": int(act["test_error"].shape[1]), "points": []}
    traced = [k for k in manifest["config"]["grid"] if k != "update_every"]
    for g in range(act["test_error"].shape[0]):
        ea, er, ep = act["test_error"][g], rr["test_error"][g], act["episodes"]
        early = results.chosen_index(ep, 1000)
        point = {k: float(act[k][g]) for k in traced}
        point["early"] = (float(ea[:, early].mean()), float(er[:, early].mean()))
        point["early_p"] = wilcoxon(ea[:, early], er[:, early])
        point["early_episode"] = int(ep[early])
        point["final"] = (float(ea[:, -1].mean()), float(er[:, -1].mean()))
        point["final_se"] = (
            float(ea[:, -1].std(ddof=1) / np.sqrt(len(ea))),
            float(er[:, -1].std(ddof=1) / np.sqrt(len(er))),
        )
        point["final_p"] = wilcoxon(ea[:, -1], er[:, -1])
        point["final_diff"] = float(np.median(ea[:, -1] - er[:, -1]))
        wa, wr = window_mean(ea, ep), window_mean(er, ep)
        point["last_2000"] = (float(wa.mean()), float(wr.mean()))
        point["last_2000_p"] = wilcoxon(wa, wr)
        sub = {k: v[g : g + 1] for k, v in act.items() if k == "final_context_errors"}
        reg_a = region_errors(folder, sub)
        reg_r = region_errors(
            folder, {"final_context_errors": rr["final_context_errors"][g : g + 1]}
        )
        # "primarily behind the hill": the gain inside [5, 7] against the gain outside
        s_ctx = results.load_npz(folder / "test_contexts.npz")["s"][:, 0]
        hill = (s_ctx >= 5) & (s_ctx <= 7)
        fa, fr = act["final_context_errors"][g], rr["final_context_errors"][g]
        gain_in = fr[:, hill].mean(1) - fa[:, hill].mean(1)
        gain_out = fr[:, ~hill].mean(1) - fa[:, ~hill].mean(1)
        point["hill_diff"] = float(np.median(-gain_in))
        point["primarily"] = (float(np.median(gain_in - gain_out)), wilcoxon(gain_in, gain_out))
        point["effects"] = fig5_effects(ea, er, ep, fa, fr, hill)
        point["regions"] = {
            name: (
                float(reg_a[name].mean()),
                float(reg_r[name].mean()),
                wilcoxon(reg_a[name], reg_r[name]),
            )
            for name in REGIONS
        }
        if "rho_positive" in act:
            rho = act["rho_positive"][g].mean(axis=0)  # [U]
            point["rho_positive"] = [float(v) for v in rho[:5]] + [float(rho[2:].mean())]
            counts = act["arm_counts"][g].sum(axis=(0, 1))  # [K]
            point["arm_share"] = (counts / counts.sum()).tolist()
        out["points"].append(point)
    out["provenance"] = results.provenance(manifest)
    return out


def fig5_claims(root: Path, studies: Path | None) -> list[dict]:
    words = {
        "early": "initially, both approaches perform about equal (§5)",
        "long": "in the long run, active context selection learns slightly better policies",
        "hill": "these policies are better primarily in the more difficult contexts "
        "behind the hill (s ∈ [5, 7])",
    }
    comp = active_comparison(root / "catapult_active")
    if comp is None or "problem" in comp:
        why = "no catapult_active results" if comp is None else f"incomplete: {comp['problem']}"
        return [not_tested("Fig. 5", f"fig5_{k}", w, why) for k, w in words.items()]
    pt, n = comp["points"][0], comp["n"]
    cfg = "C-REPS (update every 200, ε = 2), D-UCB (γ = 0.99, B = 10, ξ = 1e-4) vs round robin"
    return [
        _early(pt, n, cfg, words["early"]),
        _long(pt, n, cfg, words["long"]),
        _hill(pt, n, cfg, words["hill"]),
    ]


def _why(effect: dict) -> str:
    """The margin's sentence of one effect (its reference: the round robin's median)."""
    return " " + margin_error(effect["reference"], "the round robin's median")[1] + "."


def _early(pt: dict, n: int, cfg: str, words: str) -> dict:
    e = pt["effects"]["early"]
    return claim(
        "Fig. 5",
        "fig5_early",
        words,
        f"mean error at {pt['early_episode']:,} episodes: active {pt['early'][0]:.3f}, "
        f"round robin {pt['early'][1]:.3f}",
        f"Wilcoxon {fmt_p(pt['early_p'])}; TOST ±{e['margin']:.3g} {fmt_p(e['p_equivalence'])}",
        n,
        cfg,
        "catapult_active",
        None,
        verdict_equal.__doc__ + _why(e) + FAMILY,
        pairs=n,
        effect=e,
        tests={"difference": e["p"], "equivalence": e["p_equivalence"]},
        decide=lambda t: verdict_equal(t["equivalence"], t["difference"]),
    )


def _long(pt: dict, n: int, cfg: str, words: str) -> dict:
    e = pt["effects"]["final"]
    return claim(
        "Fig. 5",
        "fig5_long",
        words,
        f"final mean error active {pt['final'][0]:.3f} ± {pt['final_se'][0]:.3f}, round "
        f"robin {pt['final'][1]:.3f} ± {pt['final_se'][1]:.3f}; last 2,000 episodes "
        f"{pt['last_2000'][0]:.3f} vs {pt['last_2000'][1]:.3f} ({fmt_p(pt['last_2000_p'])})",
        f"Wilcoxon {fmt_p(pt['final_p'])}; gain < {e['margin']:.3g} {fmt_p(e['p_small_gain'])}",
        n,
        cfg,
        "catapult_active",
        None,
        verdict_better.__doc__ + _why(e) + FAMILY,
        pairs=n,
        effect=e,
        sensitivity=[pt["effects"]["last_2000"]],
        tests={"difference": e["p"], "small gain": e["p_small_gain"]},
        decide=lambda t: verdict_better(t["difference"], e["estimate"], p_small=t["small gain"]),
    )


def _hill(pt: dict, n: int, cfg: str, words: str) -> dict:
    e, hill = pt["effects"]["hill"], pt["regions"]["[5, 7]"]
    gain = pt["primarily"][0]
    return claim(
        "Fig. 5",
        "fig5_hill",
        words,
        f"final error over s ∈ [5, 7]: active {hill[0]:.3f}, round robin {hill[1]:.3f}; "
        + ", ".join(
            f"{k}: {v[0]:.3f} vs {v[1]:.3f} ({fmt_p(v[2])})"
            for k, v in pt["regions"].items()
            if k != "[5, 7]"
        ),
        f"Wilcoxon {fmt_p(hill[2])}; primarily there: the gain inside [5, 7] minus "
        f"the gain outside, median {gain:.3f} ({fmt_p(pt['primarily'][1])}); gain < "
        f"{e['margin']:.3g} {fmt_p(e['p_small_gain'])}",
        n,
        cfg,
        "catapult_active",
        None,
        verdict_hill.__doc__ + _why(e) + FAMILY,
        pairs=n,
        effect=e,
        tests={
            "difference": e["p"],
            "primarily": pt["primarily"][1],
            "small gain": e["p_small_gain"],
        },
        decide=lambda t: verdict_hill(
            t["difference"], e["estimate"], gain, t["primarily"], t["small gain"]
        ),
    )
