"""The report's section on continuous context selection (issue 20).

Reads ``<root>/catapult_continuous`` (Fig. 5's protocol: C-REPS and aC-REPS with
uniform contexts, round robin and D-UCB over K = 17 training contexts, and the
continuous selection) and ``<root>/rastrigin2d_continuous`` (M = 2: D-UCB over a
5 × 5 grid, continuous, uniform). Every test is paired by seed (the methods of a
sweep share their seed keys): two-sided Wilcoxon signed-rank. NumPy and SciPy only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.experiment import names, results
from jcps.paper.results_folder import input_problem
from jcps.paper.stats import (
    ALPHA,
    REGIONS,
    corrected,
    fmt,
    fmt_p,
    paired_effect,
    region_errors,
    wilcoxon,
    window_mean,
)
from jcps.paper.verdicts import (
    FAMILY,
    INCONCLUSIVE,
    NOT_REPRODUCED,
    REPRODUCED,
    claim,
    margin_error,
    margin_optimum,
    not_tested,
)

FOLDERS = ("catapult_continuous", "rastrigin2d_continuous")
FIGURE = "outlook (continuous selection)"
# (challenger, reference) pairs tested for each base method
PAIRS = (
    ("continuous", "active"),
    ("continuous", "uniform"),
    ("continuous", "round_robin"),
    ("active", "uniform"),
    ("active", "round_robin"),
)


def _selection(name: str) -> tuple[str, str]:
    base, _, chosen = name.partition("+")
    return base, chosen or "uniform"


def comparison(folder: Path) -> dict | None:
    """Per base method and selection: final error (mean ± s.e., median), the last
    2,000 episodes' mean, per-region final errors; and the paired tests of ``PAIRS``."""
    if not (folder / "manifest.json").exists():
        return None
    return _comparison(folder, *results.load_runs(folder))


def _comparison(folder: Path, manifest: dict, runs: dict) -> dict:
    catapult = manifest["config"]["env"] == "catapult"
    # Errors below the floor are float32 rounding: tests must not read them as results.
    floor = manifest["error_floor"]
    by = {}  # (base, selection) -> arrays of grid point 0
    for (name, _), arr in runs.items():
        by[_selection(name)] = arr
    rows, tests = [], []
    for (base, chosen), arr in sorted(by.items()):
        err, ep = np.maximum(arr["test_error"][0], floor), arr["episodes"]
        final = err[:, -1]
        row = {
            "method": base,
            "selection": chosen,
            "n": len(final),
            "final_mean": float(final.mean()),
            "final_se": float(final.std(ddof=1) / np.sqrt(len(final))),
            "final_median": float(np.median(final)),
            "above_0.1": int(np.sum(final > 0.1)),  # runs far from the optimum at the end
            "last_2000_mean": float(window_mean(err, ep).mean()),
        }
        if catapult:
            reg = region_errors(folder, {"final_context_errors": arr["final_context_errors"]})
            row["regions"] = {k: float(v.mean()) for k, v in reg.items()}
        rows.append(row)
    for base in sorted({b for b, _ in by}):
        for a, b in PAIRS:
            if (base, a) not in by or (base, b) not in by:
                continue
            xa = np.maximum(by[(base, a)]["test_error"][0], floor)
            xb = np.maximum(by[(base, b)]["test_error"][0], floor)
            x, y = xa[:, -1], xb[:, -1]
            ep = by[(base, a)]["episodes"]
            test = {
                "method": base,
                "challenger": a,
                "reference": b,
                "final_diff_median": float(np.median(x - y)),
                "final_diff_mean": float(np.mean(x - y)),
                "final_p": wilcoxon(x, y),
                "last_2000_diff_median": float(
                    np.median(window_mean(xa, ep) - window_mean(xb, ep))
                ),
                "last_2000_p": wilcoxon(window_mean(xa, ep), window_mean(xb, ep)),
                "n": len(x),
            }
            test["effects"] = _effects(x, y, xa, xb, ep, catapult)
            if catapult:
                fa = region_errors(
                    folder, {"final_context_errors": by[(base, a)]["final_context_errors"]}
                )
                fb = region_errors(
                    folder, {"final_context_errors": by[(base, b)]["final_context_errors"]}
                )
                test["regions_p"] = {k: wilcoxon(fa[k], fb[k]) for k in REGIONS}
            tests.append(test)
    _correct(tests)
    return {"env": manifest["config"]["env"], "rows": rows, "tests": tests}


def _effects(x, y, xa, xb, ep, catapult: bool) -> dict:
    """``paired_effect`` of the final errors (primary) and of the last 2,000 episodes'
    means (sensitivity), each with its margin and the margin's why: on the catapult
    ``margin_error`` of the reference, on the Rastrigin ``margin_optimum``."""
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(xb))):
        return {}  # non-finite errors: the claim is not tested (``input_problem``)
    wa, wb = window_mean(xa, ep), window_mean(xb, ep)
    out = {}
    for name, (u, v), what in (
        ("final", (x, y), "final error"),
        ("last_2000", (wa, wb), "mean error over the last 2,000 episodes"),
    ):
        if catapult:
            margin, why = margin_error(np.median(v), f"D-UCB's median {what}")
        else:
            margin, why = margin_optimum(np.median(np.concatenate([xa[:, 0], xb[:, 0]])))
        out[name] = paired_effect(u, v, what, "m" if catapult else "error", margin)
        out[name]["margin_why"] = why
    return out


def _correct(tests: list[dict]) -> None:
    """Holm and BH over the table's final and last-2,000 p-values (its own family;
    ``stats.corrected``)."""
    keys = [(t, k) for t in tests for k in ("final_p", "last_2000_p")]
    for (t, k), h, b in zip(keys, *corrected([t[k] for t, k in keys]), strict=True):
        t[k.replace("_p", "_p_holm")], t[k.replace("_p", "_p_bh")] = float(h), float(b)


def _verdict_gain(p: float, diff: float, p_small: float) -> str:
    """Errors below the results' floor (float32 rounding) are clipped to it first.
    Reproduced if the continuous selection's final errors are significantly lower
    than D-UCB's (paired Wilcoxon, Hodges–Lehmann effect < 0, or the mean paired
    difference where that is 0); not reproduced if they
    are significantly higher or the gain is shown smaller than δ (one-sided, p <
    0.05); inconclusive otherwise."""
    if p < ALPHA:
        return REPRODUCED if diff < 0 else NOT_REPRODUCED
    return NOT_REPRODUCED if p_small < ALPHA else INCONCLUSIVE


def claims(root: Path) -> list[dict]:
    """One claim per environment and base method: continuous beats D-UCB; "not
    tested" where the two configurations' files are missing or unreadable or their
    errors not finite."""
    out = []
    for folder in FOLDERS:
        path = Path(root) / folder
        if not (path / "manifest.json").exists():
            continue
        manifest, runs = results.load_runs(path)
        comp = _comparison(path, manifest, runs)
        listed = {_selection(m) for m in manifest["config"]["methods"]}
        metrics = ("test_error", "final_context_errors")[: 1 + (comp["env"] == "catapult")]
        for base in sorted(b for b, c in listed if c == "continuous" and (b, "active") in listed):
            key = f"continuous_{comp['env']}_{base}"
            paper = (
                f"continuous context selection learns {names.label(base)} on the "
                f"{comp['env']} better than D-UCB over fixed training contexts (issue 20)"
            )
            pair = (f"{base}+continuous", f"{base}+active")
            if problem := input_problem(manifest, runs, pair, metrics):
                out.append(not_tested(FIGURE, key, paper, f"incomplete: {problem}"))
                continue
            test = next(
                t
                for t in comp["tests"]
                if t["method"] == base
                and (t["challenger"], t["reference"]) == ("continuous", "active")
            )
            out.append(_gain_claim(comp, test, key, paper, folder))
    if not out:
        out.append(not_tested(FIGURE, "continuous", "continuous context selection", "no results"))
    return out


def _gain_claim(comp: dict, t: dict, key: str, paper: str, folder: str) -> dict:
    """The claim of one base method's continuous selection against its D-UCB."""
    rows = {r["selection"]: r for r in comp["rows"] if r["method"] == t["method"]}
    c, a = rows["continuous"], rows["active"]
    stat = (
        f"final error {c['final_mean']:.4g} ± {c['final_se']:.2g} (continuous) vs "
        f"{a['final_mean']:.4g} ± {a['final_se']:.2g} (D-UCB), mean ± s.e.; paired "
        f"difference median {t['final_diff_median']:.3g}, mean {t['final_diff_mean']:.3g}; "
        f"runs above 0.1: {c['above_0.1']} vs {a['above_0.1']} of {c['n']}"
    )
    e = t["effects"]["final"]
    direction = e["estimate"] or t["final_diff_mean"]  # HL of 0: the mean's sign
    why = e["margin_why"]
    return claim(
        FIGURE,
        key,
        paper,
        stat,
        f"Wilcoxon {fmt_p(t['final_p'])}; last 2,000: {fmt_p(t['last_2000_p'])}; gain < "
        f"{e['margin']:.3g} {fmt_p(e['p_small_gain'])}",
        t["n"],
        f"{t['method']}+continuous vs {t['method']}+active",
        folder,
        None,
        _verdict_gain.__doc__ + f" The {why}." + FAMILY,
        pairs=t["n"],
        effect=e,
        sensitivity=[t["effects"]["last_2000"]],
        tests={"difference": e["p"], "small gain": e["p_small_gain"]},
        decide=lambda x: _verdict_gain(x["difference"], direction, x["small gain"]),
    )


def tables(root: Path) -> dict:
    return {f: c for f in FOLDERS if (c := comparison(Path(root) / f)) is not None}


def markdown(t: dict) -> list[str]:
    lines = []
    for folder, comp in t.items():
        lines += ["", f"## Continuous context selection: {folder}", ""]
        regions = "regions" in comp["rows"][0]
        head = "| method | selection | final mean ± s.e. | median | runs > 0.1 | last 2,000 |"
        head += " " + " | ".join(REGIONS) + " |" if regions else ""
        lines += [head, "|" + "---|" * (6 + (len(REGIONS) if regions else 0))]
        for r in comp["rows"]:
            cells = [
                r["method"],
                r["selection"],
                f"{r['final_mean']:.4g} ± {r['final_se']:.2g}",
                f"{r['final_median']:.4g}",
                f"{r['above_0.1']}/{r['n']}",
                f"{r['last_2000_mean']:.4g}",
            ]
            if regions:
                cells += [f"{r['regions'][k]:.3g}" for k in REGIONS]
            lines.append("| " + " | ".join(cells) + " |")
        lines += [
            "",
            "Paired by seed; Δ = challenger − reference (negative: the challenger's errors "
            "are lower).",
            "",
            "| method | challenger vs reference | median Δ final | HL Δ final [95 % CI] | "
            "p final | Holm | BH | median Δ last 2,000 | p last 2,000 | Holm | BH |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for x in comp["tests"]:
            e = x["effects"].get("final")
            hl = f"{e['estimate']:.3g} [{fmt(e['ci_low'])}, {fmt(e['ci_high'])}]" if e else "–"
            lines.append(
                f"| {x['method']} | {x['challenger']} vs {x['reference']} | "
                f"{x['final_diff_median']:.3g} | {hl} | {x['final_p']:.2g} | "
                f"{x['final_p_holm']:.2g} | "
                f"{x['final_p_bh']:.2g} | {x['last_2000_diff_median']:.3g} | "
                f"{x['last_2000_p']:.2g} | {x['last_2000_p_holm']:.2g} | "
                f"{x['last_2000_p_bh']:.2g} |"
            )
        lines += [
            "",
            "Holm and BH: corrected over this table's p-values (final and last 2,000).",
        ]
    return lines
