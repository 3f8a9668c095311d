"""Held-out selection: each method's configuration picked on one half of the seeds and
tested on the other.

The held-out grids (``RESULTS/../heldout/{rastrigin,catapult,arm}``: the paper's grids
at 100 runs a configuration, the same experiments as the root's folders but for the
number of runs) are split into runs 0-49 (selection) and 50-99 (test). On the first
half the report's own protocol (``results.summarise``: the median error at chosen_at,
ties by CI overlap broken by the log-area) picks each method's configuration; on the
second half the two picks are tested against each other (paired Wilcoxon, the
Hodges–Lehmann estimate of aC-REPS − C-REPS with its 95 % CI) on the per-run log-area
up to chosen_at (the "faster" claims of Figs. 2-4), the error at chosen_at and the final
error (errors below the rounding floor count as the floor). The protocol is run on the
second half too: is the first half's pick also the pick, or tied with it, there?
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from jcps.experiment import results
from jcps.paper.agreement import config_differences, md_table, source_line, sources_markdown
from jcps.paper.claims_grid import faster_claim
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import ALPHA, fmt, hodges_lehmann, holm, per_run_auc, wilcoxon
from jcps.paper.verdicts import apply_family

ENVS = ("rastrigin", "catapult", "arm")
FIGURES = {"rastrigin": "Fig. 2", "catapult": "Fig. 3", "arm": "Fig. 4"}
FASTER = "aC-REPS learns faster than C-REPS (the selected configurations)"
METHODS = ("creps", "acreps")
PICK_HEADER = ["grid", "method", "pick (first half)", "pick (second half)"]
PICK_HEADER += ["same / tied there", "the root's pick"]
TEST_HEADER = ["grid", "statistic", "held out: medians aC / C", "HL [95 % CI]", "p (Holm)"]
TEST_HEADER += ["finding (Holm)", "in sample: HL [95 % CI]", "p"]


def subset(exp: Experiment, runs: np.ndarray) -> Experiment:
    """``exp`` restricted to the runs ``runs`` (indices; every per-run array is cut
    along its run axis) and summarised again, so that its picks are the protocol's on
    those runs alone."""
    out = copy.copy(exp)
    out.runs = {}
    for key, arrays in exp.runs.items():
        R = arrays["test_error"].shape[1]
        out.runs[key] = {
            k: v[:, runs] if np.ndim(v) >= 2 and v.shape[1] == R else v for k, v in arrays.items()
        }
    out.rows = results.summarise(out.manifest, out.runs)
    return out


def with_floor(exp: Experiment, floor: float) -> Experiment:
    """``exp`` with the rounding floor ``floor`` (a folder without its test contexts
    cannot compute the floor of its rewards' scale: the root's folder of the same
    experiment can), summarised again."""
    out = copy.copy(exp)
    out.manifest = {**exp.manifest, "error_floor": floor}
    out.floor = floor
    out.rows = results.summarise(out.manifest, out.runs)
    return out


def with_best(exp: Experiment, picks: dict[str, dict]) -> Experiment:
    """``exp`` whose "best" row of each method is the one with ``picks[method]``'s
    configuration (a pick made on other runs), so that the claims read it."""
    out = copy.copy(exp)
    out.rows = [dict(r) for r in exp.rows]
    for method, pick in picks.items():
        target = _same_row(out, pick)
        for r in out.rows:
            if r["method"] == method:
                r["best"] = r is target
    return out


def _same_row(exp: Experiment, row: dict) -> dict:
    """The row of ``exp`` with ``row``'s method and configuration."""
    keys = ("method", "update_every", *exp.traced)
    return next(r for r in exp.rows if all(r[k] == row[k] for k in keys))


def paired_test(x: np.ndarray, y: np.ndarray) -> dict:
    """aC-REPS ``x`` against C-REPS ``y`` (paired runs): medians, the HL estimate of
    x − y with its 95 % CI and Wilcoxon's p."""
    d = np.asarray(x, float) - np.asarray(y, float)
    est, lo, hi = hodges_lehmann(d, 0.95)
    return {
        "medians": (float(np.median(x)), float(np.median(y))),
        "hl": (est, lo, hi),
        "p": wilcoxon(x, y),
        "median_difference": float(np.median(d)),
    }


def _tests(exp: Experiment, a: dict, c: dict) -> dict[str, dict]:
    """The three tests of aC-REPS's row ``a`` against C-REPS's ``c`` on ``exp``'s runs."""
    (ea, ep), (ec, ep_c) = exp.curve(a), exp.curve(c)  # each its own evaluation episodes
    i, i_c = (results.chosen_index(e, exp.cfg["chosen_at"]) for e in (ep, ep_c))
    at = f"{int(ep[i]):,}" + (f" / {int(ep_c[i_c]):,}" if ep[i] != ep_c[i_c] else "")
    f = exp.floor
    return {
        f"log-area up to {exp.cfg['chosen_at']:,}": paired_test(
            per_run_auc(exp, a), per_run_auc(exp, c)
        ),
        f"error at {at}": paired_test(np.maximum(ea[:, i], f), np.maximum(ec[:, i_c], f)),
        f"final error ({int(ep[-1]):,})": paired_test(
            np.maximum(ea[:, -1], f), np.maximum(ec[:, -1], f)
        ),
    }


def heldout(folder: Path, reference: Experiment | None = None) -> dict:
    """Picks on runs 0..R/2−1, tests on R/2..R−1, for one held-out grid; ``reference``
    (the root's folder of the same experiment) lends its rounding floor and its pick."""
    exp = Experiment(folder)
    if reference is not None:
        exp = with_floor(exp, reference.floor)
    R = exp.rows[0]["n_runs"]
    first, second = subset(exp, np.arange(R // 2)), subset(exp, np.arange(R // 2, R))
    picks = {}
    for m in METHODS:
        pick, there = first.best(m), second.best(m)
        on_second = _same_row(second, pick)
        picks[m] = {
            "pick": exp.describe(pick),
            "pick_second": exp.describe(there),
            "same": on_second is there,
            "tied_second": bool(on_second["tied"]),
            "reference": exp.describe(reference.best(m)) if reference is not None else None,
        }
    a, c = first.best("acreps"), first.best("creps")
    picked = with_best(second, {"acreps": a, "creps": c})
    fast = faster_claim(picked, FIGURES[folder.name], f"heldout_{folder.name}_fast", FASTER, False)
    return {
        "claim": fast,
        "env": folder.name,
        "n_runs": R,
        "halves": (f"0-{R // 2 - 1}", f"{R // 2}-{R - 1}"),
        "picks": picks,
        "tests": _tests(second, _same_row(second, a), _same_row(second, c)),
        "in_sample": _tests(first, a, c),
    }


def tables(root: Path, folder: Path | None = None) -> dict:
    """``heldout`` of every grid in ``folder`` (default ``ROOT/../heldout``) whose
    experiment is the root's (``config_differences`` but the number of runs); Holm over
    the held-out tests of all of them."""
    root = Path(root)
    folder = Path(folder) if folder is not None else root.parent / "heldout"
    out = {"grids": [], "not_compared": {}, "folder": str(folder), "sources": {}}
    for env in ENVS:
        if not (folder / env / "manifest.json").exists():
            continue
        ref = Experiment(root / env) if (root / env / "manifest.json").exists() else None
        cfg = results.read_manifest(folder / env / "manifest.json")["config"]
        if ref is None or (diff := config_differences(cfg, ref.cfg, n_runs=False)):
            out["not_compared"][env] = ["no such folder in the root"] if ref is None else diff
            continue
        if problem := Experiment(folder / env).problems():
            out["not_compared"][env] = [problem]
            continue
        out["grids"].append(heldout(folder / env, ref))
        out["sources"][f"{folder.name}/{env}"] = source_line(folder / env)
    if out["grids"]:  # the faster claims on the held-out halves: one family
        out["family"] = apply_family([g["claim"] for g in out["grids"]])
    tests = [t for g in out["grids"] for t in g["tests"].values()]
    if tests:
        for t, p in zip(tests, holm([t["p"] for t in tests]), strict=True):
            t["p_holm"] = float(p)
            t["finding"] = finding(float(p), t["hl"][0])
    return out


def finding(p: float, hl: float) -> str:
    """ "aC-REPS lower" or "aC-REPS higher" (by the sign of the HL estimate) where p <
    0.05 (``tables`` passes p after Holm's correction), else "no detectable
    difference"."""
    if p < ALPHA and hl != 0:
        return "aC-REPS lower" if hl < 0 else "aC-REPS higher"
    return "no detectable difference"


def markdown(t: dict) -> list[str]:
    """The report's section on held-out selection (nothing without grids)."""
    if not t.get("grids") and not t.get("not_compared"):
        return []
    lines = [
        "",
        "## Held-out selection: picked on one half of the seeds, tested on the other",
        "",
        f"`{t['folder']}`: the paper's grids at 100 runs a configuration. Each method's "
        "configuration is picked by the report's protocol on the first half of the runs; "
        "on the second half the protocol is run again (is the first half's pick the pick, "
        "or tied with it?) and the two picks are tested against each other (paired "
        "Wilcoxon, Holm over the table's held-out tests; HL: aC-REPS − C-REPS with its "
        "95 % CI; negative: aC-REPS lower). The root's pick (its own runs) for reference.",
    ]
    lines += sources_markdown(t.get("sources", {}))
    lines += [""]
    lines += md_table(
        PICK_HEADER,
        [
            [
                g["env"],
                m,
                p["pick"],
                p["pick_second"],
                ("yes" if p["same"] else "no") + " / " + ("yes" if p["tied_second"] else "no"),
                p["reference"] or "–",
            ]
            for g in t["grids"]
            for m, p in g["picks"].items()
        ],
    )
    lines += ["", "Tests of the first half's picks (aC-REPS vs C-REPS):", ""]
    lines += md_table(
        TEST_HEADER,
        [_test_cells(g, name) for g in t["grids"] for name in g["tests"]],
    )
    lines += [
        "",
        'The claim table\'s "faster" rule (`claims_grid.faster_claim`: per-run log-area, '
        "its margin and rule) on the second half at the first half's picks, without the "
        "selection's bootstrap (the picks are fixed here), Holm over these rows' tests:",
        "",
    ]
    lines += md_table(
        ["grid", "compared", "statistic", "test", "verdict (uncorrected)"],
        [
            [
                g["env"],
                g["claim"]["configuration"],
                g["claim"]["statistic"],
                g["claim"]["test"],
                f"**{g['claim']['verdict']}** ({g['claim']['verdict_uncorrected']})",
            ]
            for g in t["grids"]
        ],
    )
    for env, why in t["not_compared"].items():
        lines += ["", f"{env}: not compared ({', '.join(why)})."]
    return lines


def _test_cells(g: dict, name: str) -> list:
    h, s = g["tests"][name], g["in_sample"][name]
    hl = lambda v: f"{fmt(v[0])} [{fmt(v[1])}, {fmt(v[2])}]"  # noqa: E731
    return [
        g["env"],
        name,
        f"{fmt(h['medians'][0])} / {fmt(h['medians'][1])}",
        hl(h["hl"]),
        f"{fmt(h['p'], 2)} ({fmt(h['p_holm'], 2)})",
        h["finding"],
        hl(s["hl"]),
        fmt(s["p"], 2),
    ]
