"""Fig. 3's claims, on the catapult: aC-REPS is more robust to its configuration (the
Wilcoxon tables of Fig. 3(b), and their rerun in the catapult_ridge study) and its
best configuration has no stalling runs (Fig. 3(c))."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from jcps.paper.claims_grid import best_claims, grid_best_claims
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import fmt_p, holm_worse, marks, mcnemar_greater, wilcoxon_tables
from jcps.paper.verdicts import FAMILY, claim, not_tested, verdict_stall, verdict_tables


def _good_table(table: list[dict]) -> bool:
    m = [r["result"] for r in table]
    return bool(m) and "−" not in m and 2 * m.count("+") >= len(m)


def replicate_marks(exp: Experiment, studies: Path | None) -> str | None:
    """The same seeds and settings rerun in another sweep (the catapult_ridge study
    holds ridge 1e-4, σ0 = 2 at update every 200 in another batch of runs): where float32
    rounding differs with the batch shape, runs diverge from the first update and a mark
    near p = 0.05 can flip. Returns the two sets of marks side by side, and says where
    the rerun's arrays are bit-identical to the experiment's (then the matching marks
    are no independent check: at C-REPS solver version 4 on the CPU, 1,800 runs in one
    call gave the same arrays as 250)."""
    if studies is None or not (studies / "catapult_ridge" / "manifest.json").exists():
        return None
    hyper = exp.cfg.get("hyper", {})
    rep = Experiment(studies / "catapult_ridge")
    same = [
        r
        for r in rep.method_rows("acreps")
        if r["ridge"] == hyper.get("ridge")
        and r["ridge_constant"] == 1.0
        and r["sigma0"] == hyper.get("sigma0")
    ]
    if not same:
        return None
    eps = sorted(r["epsilon"] for r in same)
    mine, theirs = wilcoxon_tables(exp), wilcoxon_tables(rep)
    out = []
    for name in mine:
        pick = lambda t, keep: "".join(  # noqa: E731
            r["result"]
            for r in sorted(t, key=lambda r: r["epsilon"])
            if r["update_every"] == 200 and r["epsilon"] in eps and keep(r)
        )
        a = pick(mine[name], lambda r: True)
        b = pick(
            theirs[name],
            lambda r: (
                r["ridge"] == hyper.get("ridge")
                and r["ridge_constant"] == 1.0
                and r["sigma0"] == hyper.get("sigma0")
            ),
        )
        out.append(f"{name} `{a}` vs `{b}`")
    eps_text = ", ".join(f"{e:g}" for e in eps)
    exp_eps = {r["epsilon"] for r in exp.rows if r["update_every"] == 200}
    pairs = [
        (exp.array(r, "test_error"), rep.array(r, "test_error"))
        for r in [*same, *(r | {"method": "creps"} for r in same)]
        if (r["method"], 200) in exp.runs and (r["method"], 200) in rep.runs
        and r["epsilon"] in exp_eps
    ]  # fmt: skip
    identical = bool(pairs) and all(np.array_equal(a, b, equal_nan=True) for a, b in pairs)
    how = (
        "bit-identical arrays, so the same marks are no independent check"
        if identical
        else "same seeds"
    )
    return (
        f"rerun of update every 200, ε ∈ {{{eps_text}}} in another batch shape "
        f"(study catapult_ridge, {how}): " + "; ".join(out)
    )


WORDS_B = "aC-REPS is more robust with respect to the configuration: Wilcoxon "
WORDS_B += "signed-rank tests (Fig. 3b) show it better or not significantly different"
WORDS_C = "the best C-REPS configuration has some runs that do not improve beyond "
WORDS_C += "a moderate level; aC-REPS does not exhibit this problem (§4.2, Fig. 3c)"


def fig3_claims(root: Path, studies: Path | None = None) -> list[dict]:
    if not (root / "catapult" / "manifest.json").exists():
        return [
            not_tested("Fig. 3b", "fig3b_wilcoxon", WORDS_B, "no catapult results"),
            not_tested("Fig. 3c", "fig3c_stall", WORDS_C, "no catapult results"),
        ]
    exp = Experiment(root / "catapult")
    missing = exp.missing()
    if missing:
        return [
            not_tested("Fig. 3b", "fig3b_wilcoxon", WORDS_B, missing),
            not_tested("Fig. 3c", "fig3c_stall", WORDS_C, missing),
            *grid_best_claims(exp, "Fig. 3"),
        ]
    out = [tables_claim(exp, studies), stall_claim(exp)]
    return out + best_claims(exp, "Fig. 3")


def tables_claim(exp: Experiment, studies: Path | None) -> dict:
    """Fig. 3(b): the marks of the three Wilcoxon tables (and of their rerun)."""
    tables = wilcoxon_tables(exp)
    n_good = sum(_good_table(t) for t in tables.values())
    counts = {name: {s: marks(t).count(s) for s in "+o−"} for name, t in tables.items()}
    stat = "; ".join(
        f"{name}: {c['+']} +, {c['o']} o, {c['−']} − ({holm_worse(tables[name])} − after Holm)"
        for name, c in counts.items()
    )
    n_cells = len(tables["final"])
    replicate = replicate_marks(exp, studies)
    if replicate:
        stat += "; " + replicate
    return claim(
        "Fig. 3b",
        "fig3b_wilcoxon",
        WORDS_B,
        stat,
        "paired Wilcoxon per configuration, p < 0.05",
        n_cells,
        "every (update_every, ε)",
        "catapult",
        verdict_tables(n_good),
        verdict_tables.__doc__,
        no_effect="a count of the marks of the grid's cells; each cell's p, uncorrected and "
        "Holm- and BH-corrected within its table, is in the Fig. 3(b) tables below",
    )


def stall_claim(exp: Experiment) -> dict:
    """Fig. 3(c): runs of the picks that end above twice the pooled median, paired."""
    a, c = exp.best("acreps"), exp.best("creps")
    ea, _ = exp.curve(a)
    ec, _ = exp.curve(c)
    level = 2 * float(np.median(np.concatenate([ea[:, -1], ec[:, -1]])))
    stall_a, stall_c = ea[:, -1] > level, ec[:, -1] > level
    n_a, n_c = int(stall_a.sum()), int(stall_c.sum())
    R = ea.shape[0]
    only_c, only_a = int(np.sum(stall_c & ~stall_a)), int(np.sum(stall_a & ~stall_c))
    p = mcnemar_greater(only_c, only_a)
    return claim(
        "Fig. 3c",
        "fig3c_stall",
        WORDS_C,
        f"runs whose final error exceeds twice the pooled median ({level:.3g}): "
        f"C-REPS {n_c} of {R}, aC-REPS {n_a} of {R}",
        f"exact McNemar (one-sided, {only_c} C-REPS-only vs {only_a} aC-REPS-only) {fmt_p(p)}",
        2 * R,
        f"{exp.describe(a)} vs {exp.describe(c)}",
        "catapult",
        None,
        verdict_stall.__doc__ + FAMILY,
        pairs=R,
        tests={"McNemar": p},
        decide=functools.partial(_decide_stall, n_c=n_c, n_a=n_a),
        no_effect="a count of stalled runs (paired yes/no outcomes): the McNemar test of "
        "the discordant pairs enters the family, no location shift to estimate",
    )


def _decide_stall(t: dict, n_c, n_a):
    # a module-level function (with functools.partial): claims travel between processes
    return verdict_stall(n_c, n_a, t["McNemar"])
