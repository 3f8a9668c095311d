"""Fig. 5's claims, on the catapult with active context selection: ``active_comparison``
(active against round robin, one results folder) and the three claims of §5, decided on
the 3,000 runs beside the root where they are there (``scaled_comparison``; the root's
own runs are then the sensitivity analysis), on the root's own runs otherwise."""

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
    wilcoxon_greater,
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


def active_comparison(folder: Path, contexts: Path | None = None) -> dict | None:
    """Fig. 5's statistics for one results folder (active vs round robin), the test
    contexts read from ``contexts/test_contexts.npz`` (default: the folder's own); None
    where the folder holds no such pair; ``{"problem": why}`` where their files are
    missing or unreadable or their errors not finite (``input_problem``)."""
    if not (folder / "manifest.json").exists():
        return None
    manifest, runs = results.load_runs(folder)
    listed = manifest["config"]["methods"]
    pair = tuple(next((m for m in listed if m.endswith(s)), None) for s in SELECTIONS)
    if None in pair:
        return None
    if problem := input_problem(manifest, runs, pair, ("test_error", "final_context_errors")):
        return {"problem": problem}
    ctx = folder if contexts is None else contexts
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
        reg_a = region_errors(ctx, sub)
        reg_r = region_errors(ctx, {"final_context_errors": rr["final_context_errors"][g : g + 1]})
        # "primarily behind the hill": the gain inside [5, 7] larger than the gain outside
        s_ctx = results.load_npz(ctx / "test_contexts.npz")["s"][:, 0]
        hill = (s_ctx >= 5) & (s_ctx <= 7)
        fa, fr = act["final_context_errors"][g], rr["final_context_errors"][g]
        gain_in = fr[:, hill].mean(1) - fa[:, hill].mean(1)
        gain_out = fr[:, ~hill].mean(1) - fa[:, ~hill].mean(1)
        point["hill_diff"] = float(np.median(-gain_in))
        point["primarily"] = (
            float(np.median(gain_in - gain_out)),
            wilcoxon_greater(gain_in, gain_out),  # one-sided: larger inside
        )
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


POWER_FOLDER = "catapult_active_3000"  # Fig. 5 at 3,000 runs, in ROOT/../power
SAME_EXPERIMENT = ("env", "env_kwargs", "features", "grid", "hyper", "methods")
SAME_EXPERIMENT += ("n_episodes", "dtype", "seed", "chosen_at")


def scaled_comparison(root: Path) -> tuple[dict | None, str]:
    """``active_comparison`` of the 3,000-run folder beside ``root``
    (``ROOT/../power/catapult_active_3000``, where ``claims_power`` finds it; read with
    the root's test contexts, which the packed folder leaves out), or None and why it
    cannot be Fig. 5's primary data (absent, another experiment, incomplete)."""
    folder = root.parent / "power" / POWER_FOLDER
    name = f"{folder.parent.name}/{POWER_FOLDER}"
    if not (folder / "manifest.json").exists():
        return None, f"no {name} beside the root"
    cfg = results.read_manifest(folder / "manifest.json")["config"]
    ref = results.read_manifest(root / "catapult_active" / "manifest.json")["config"]
    if diff := [k for k in SAME_EXPERIMENT if cfg.get(k) != ref.get(k)]:
        return None, f"{name} is another experiment (its {', '.join(diff)} differ)"
    comp = active_comparison(folder, root / "catapult_active")
    if comp is None or "problem" in comp:
        return None, f"{name} is incomplete: {(comp or {}).get('problem', 'no Fig. 5 pair')}"
    return comp | {"source": name}, ""


def fig5_claims(root: Path, studies: Path | None, scaled: bool = True) -> list[dict]:
    """Fig. 5's three claims. Their primary data: with ``scaled``, the 3,000 runs of
    ``scaled_comparison`` where they are there (the root's own 100 runs then the
    sensitivity, reported in each row, not tested); otherwise the root's own runs."""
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
    big, why = scaled_comparison(root) if scaled else (None, "the folder's own runs asked for")
    data = _data(comp, big, why)
    cfg = "C-REPS (update every 200, ε = 2), D-UCB (γ = 0.99, B = 10, ξ = 1e-4) vs round robin"
    return [
        _early(data, cfg, words["early"]),
        _long(data, cfg, words["long"]),
        _hill(data, cfg, words["hill"]),
    ]


def _data(comp: dict, big: dict | None, why: str) -> dict:
    """The rows' primary point (``pt``, its ``n``, ``source``), the paper-scale point
    kept as sensitivity (``sens``, None without the 3,000 runs) and the rule's
    sentence on which data is primary and why."""
    small = {"pt": comp["points"][0], "n": comp["n"], "source": "catapult_active"}
    if big is None:
        note = f" Primary data: catapult_active's {comp['n']} runs ({why})."
        return small | {"sens": None, "note": note}
    mde = small["pt"]["effects"]["final"]["mde"]
    note = (
        f" Primary data: the {big['n']:,} runs of {big['source']} (the same experiment at "
        f"more runs: Fig. 5 decided by as many runs as it takes; the paper's {comp['n']} "
        f"runs detect a final shift of {mde:.3g} m at 80 % power only). The paper-scale "
        f"{comp['n']} runs of catapult_active are the sensitivity analysis: their effect "
        "and p-values are in the statistic column and in report.json's sensitivity, "
        "and enter no verdict and no family."
    )
    return {
        "pt": big["points"][0],
        "n": big["n"],
        "source": f"{big['source']} (primary); catapult_active ({comp['n']} runs, sensitivity)",
        "sens": small,
        "note": note,
    }


def _sens(data: dict, key: str, tests: tuple[str, ...]) -> tuple[str, list[dict]]:
    """The paper-scale sensitivity of snapshot ``key``: its sentence for the statistic
    column (HL [CI] and the p-values ``tests`` of ``paired_effect``) and its effect."""
    if data["sens"] is None:
        return "", []
    e = dict(data["sens"]["pt"]["effects"][key])
    e["data"] = f"catapult_active ({data['sens']['n']} runs)"
    e["snapshot"] = f"paper scale, {data['sens']['n']} runs: {e['snapshot']}"
    names = {"p": "Wilcoxon", "p_equivalence": "TOST", "p_small_gain": "gain < δ"}
    ps = ", ".join(f"{names[t]} {fmt_p(e[t])}" for t in tests)
    text = (
        f"; sensitivity, the paper's {data['sens']['n']} runs: HL {e['estimate']:+.3g} "
        f"[{e['ci_low']:+.3g}, {e['ci_high']:+.3g}] m, {ps}"
    )
    return text, [e]


def _why(effect: dict) -> str:
    """The margin's sentence of one effect (its reference: the round robin's median)."""
    return " " + margin_error(effect["reference"], "the round robin's median")[1] + "."


def _early(data: dict, cfg: str, words: str) -> dict:
    pt, n = data["pt"], data["n"]
    e = pt["effects"]["early"]
    text, sens = _sens(data, "early", ("p", "p_equivalence"))
    return claim(
        "Fig. 5",
        "fig5_early",
        words,
        f"mean error at {pt['early_episode']:,} episodes: active {pt['early'][0]:.3f}, "
        f"round robin {pt['early'][1]:.3f}" + text,
        f"Wilcoxon {fmt_p(pt['early_p'])}; TOST ±{e['margin']:.3g} {fmt_p(e['p_equivalence'])}",
        n,
        cfg,
        data["source"],
        None,
        verdict_equal.__doc__ + _why(e) + data["note"] + FAMILY,
        pairs=n,
        effect=e,
        sensitivity=sens,
        tests={"difference": e["p"], "equivalence": e["p_equivalence"]},
        decide=lambda t: verdict_equal(t["equivalence"], t["difference"]),
    )


def _long(data: dict, cfg: str, words: str) -> dict:
    pt, n = data["pt"], data["n"]
    e = pt["effects"]["final"]
    text, sens = _sens(data, "final", ("p", "p_small_gain"))
    return claim(
        "Fig. 5",
        "fig5_long",
        words,
        f"final mean error active {pt['final'][0]:.3f} ± {pt['final_se'][0]:.3f}, round "
        f"robin {pt['final'][1]:.3f} ± {pt['final_se'][1]:.3f}; last 2,000 episodes "
        f"{pt['last_2000'][0]:.3f} vs {pt['last_2000'][1]:.3f} ({fmt_p(pt['last_2000_p'])})" + text,
        f"Wilcoxon {fmt_p(pt['final_p'])}; gain < {e['margin']:.3g} {fmt_p(e['p_small_gain'])}",
        n,
        cfg,
        data["source"],
        None,
        verdict_better.__doc__ + _why(e) + data["note"] + FAMILY,
        pairs=n,
        effect=e,
        sensitivity=[pt["effects"]["last_2000"], *sens],
        tests={"difference": e["p"], "small gain": e["p_small_gain"]},
        decide=lambda t: verdict_better(t["difference"], e["estimate"], p_small=t["small gain"]),
    )


def _hill(data: dict, cfg: str, words: str) -> dict:
    pt, n = data["pt"], data["n"]
    e, hill = pt["effects"]["hill"], pt["regions"]["[5, 7]"]
    gain = pt["primarily"][0]
    text, sens = _sens(data, "hill", ("p", "p_small_gain"))
    if data["sens"] is not None:
        sens[0]["p_primarily"] = data["sens"]["pt"]["primarily"][1]  # one-sided
        text += f", primarily there (one-sided) {fmt_p(sens[0]['p_primarily'])}"
    return claim(
        "Fig. 5",
        "fig5_hill",
        words,
        f"final error over s ∈ [5, 7]: active {hill[0]:.3f}, round robin {hill[1]:.3f}; "
        + ", ".join(
            f"{k}: {v[0]:.3f} vs {v[1]:.3f} ({fmt_p(v[2])})"
            for k, v in pt["regions"].items()
            if k != "[5, 7]"
        )
        + text,
        f"Wilcoxon {fmt_p(hill[2])}; primarily there: the gain inside [5, 7] minus the gain "
        f"outside, median {gain:.3f} (one-sided, larger inside: {fmt_p(pt['primarily'][1])}); "
        f"gain < {e['margin']:.3g} {fmt_p(e['p_small_gain'])}",
        n,
        cfg,
        data["source"],
        None,
        verdict_hill.__doc__ + _why(e) + data["note"] + FAMILY,
        pairs=n,
        effect=e,
        sensitivity=sens,
        tests={
            "difference": e["p"],
            "primarily": pt["primarily"][1],
            "small gain": e["p_small_gain"],
        },
        decide=lambda t: verdict_hill(
            t["difference"], e["estimate"], gain, t["primarily"], t["small gain"]
        ),
    )
