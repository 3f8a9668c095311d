"""Fig. 2 at the paper's own configurations beside the picks, and at both ridges.

The claim table judges Fig. 2 at the selection protocol's picks on the experiment's
ridge (1e-10, ``ROOT/rastrigin``). Here every Fig. 2 claim ("a similar optimum",
"much faster in the beginning", "fast C-REPS configurations diverge") is judged, by
the claim table's own functions and rules (``claims_fig2``, ``claims_grid``), at two
pairs of configurations (the picks; the paper's: C-REPS update every 200, ε = 1 and
aC-REPS update every 100, ε = 2, ``PAPER_BEST``) and at both ridges (1e-10 and the
authors' library's 1e-4, ``STUDIES/rastrigin_ridge``). Fixed configurations have no
selection to bootstrap, so "faster" is judged without the selection's bootstrap at
both pairs (the claim table's row has it); the section's tests are one family of its
own (Holm, ``verdicts.apply_family``).
"""

from __future__ import annotations

import copy
from pathlib import Path

from jcps.paper.agreement import md_table
from jcps.paper.claims_fig2 import divergence_summary, divergence_table, same_claim
from jcps.paper.claims_grid import PAPER_BEST, faster_claim
from jcps.paper.results_folder import Experiment
from jcps.paper.verdicts import apply_family

WORDS = {
    "same": "both methods reach a similar optimum (§4.1)",
    "fast": "aC-REPS is much faster in the beginning (§4.1)",
}
RIDGES = (("1e-10", None), ("1e-4", "rastrigin_ridge"))  # (ridge, study folder or root's)


def with_picks(exp: Experiment, picks: dict[str, tuple[int, float]]) -> Experiment:
    """``exp`` whose "best" configuration of each method is ``picks[method]``
    ((update_every, ε)), so that the claims read those configurations; a KeyError names
    a configuration the grid lacks."""
    out = copy.copy(exp)
    out.rows = [dict(r) for r in exp.rows]
    for method, (ue, eps) in picks.items():
        mine = [r for r in out.rows if r["method"] == method]
        if not any(r["update_every"] == ue and r.get("epsilon") == eps for r in mine):
            raise KeyError(f"{method} (update every {ue}, ε = {eps:g}) is not in {exp.folder}")
        for r in mine:
            r["best"] = r["update_every"] == ue and r.get("epsilon") == eps
    return out


def fig2_rows(root: Path, studies: Path | None) -> tuple[list[dict], dict[str, str]]:
    """Every Fig. 2 claim at (ridge × the picks, the paper's configurations), and the
    ridges not judged with why."""
    rows, skipped = [], {}
    for ridge, study in RIDGES:
        folder = root / "rastrigin" if study is None else (studies or root / "studies") / study
        if not (folder / "manifest.json").exists():
            skipped[ridge] = f"no {folder}"
            continue
        exp = Experiment(folder)
        if why := exp.missing():
            skipped[ridge] = why
            continue
        for which, e in (("picks", exp), ("paper's", with_picks(exp, PAPER_BEST["rastrigin"]))):
            same = same_claim(e, WORDS["same"])
            fast = faster_claim(e, "Fig. 2", "fig2_fast", WORDS["fast"], boot=False)
            stat, verdict, n = divergence_summary(e)
            stat += "; " + _pair_divergence(e)
            for c in (same, fast):
                c["source"] = exp.folder.name
            div = {"id": "fig2_diverge", "statistic": stat, "verdict": verdict, "n": n}
            rows.append({"ridge": ridge, "configurations": which, "claims": [same, fast, div]})
    family = [c for r in rows for c in r["claims"][:2]]
    if family:
        apply_family(family)
    return rows, skipped


def _pair_divergence(exp: Experiment) -> str:
    """How many runs of the compared pair's two configurations diverge."""
    table = {r["configuration"]: r for r in divergence_table(exp)}
    parts = []
    for m in ("creps", "acreps"):
        r = table[exp.describe(exp.best(m))]
        parts.append(f"{r['configuration']}: {r['diverged']}/{r['n_runs']} runs diverge")
    return "; ".join(parts)


def tables(root: Path, studies: Path | None = None) -> dict:
    """``fig2_rows`` as the report's table data (empty without the root's rastrigin)."""
    root = Path(root)
    if not (root / "rastrigin" / "manifest.json").exists():
        return {}
    rows, skipped = fig2_rows(root, studies)
    return {"rows": rows, "not_judged": skipped}


def markdown(t: dict) -> list[str]:
    """The report's section (nothing without rows)."""
    if not t.get("rows"):
        return []
    lines = [
        "",
        "## Fig. 2 at the paper's configurations and both ridges",
        "",
        "The claim table's Fig. 2 rules at the picks and at the paper's configurations "
        f"(C-REPS update every {PAPER_BEST['rastrigin']['creps'][0]}, ε = "
        f"{PAPER_BEST['rastrigin']['creps'][1]:g}; aC-REPS update every "
        f"{PAPER_BEST['rastrigin']['acreps'][0]}, ε = {PAPER_BEST['rastrigin']['acreps'][1]:g}), "
        "at ridge 1e-10 (the experiment's) and 1e-4 (the authors' library's study). "
        '"Faster" without the selection\'s bootstrap (fixed configurations); verdicts '
        "from Holm-corrected p over this section's tests. In the divergence rows, "
        "\"aC-REPS's pick\" is the pair's aC-REPS configuration.",
        "",
    ]
    lines += md_table(
        ["ridge", "configurations", "claim", "compared", "statistic", "test", "verdict"],
        [
            [
                r["ridge"],
                r["configurations"],
                c["id"],
                c.get("configuration", "every C-REPS configuration"),
                c["statistic"],
                _test(c),
                f"**{c['verdict']}**",
            ]
            for r in t["rows"]
            for c in r["claims"]
        ],
    )
    for ridge, why in t.get("not_judged", {}).items():
        lines += ["", f"ridge {ridge}: not judged ({why})."]
    return lines


def _test(c: dict) -> str:
    """A row's test, with its Holm-corrected p-values where it has tests."""
    test = c.get("test", "count of runs that reach 0.01 and later exceed 0.1")
    tests = c.get("tests") or {}
    if tests:
        test += "; Holm: " + ", ".join(f"{k} {t['p_holm']:.2g}" for k, t in tests.items())
    return test
