"""The reproduction report: every claim of the paper, tested on the stored results.

``python -m jcps.report RESULTS_DIR`` reads the results folders of one profile
(``rastrigin``, ``catapult``, ``arm``, ``catapult_active``, ``pubsve_toy`` and, where
present, the studies in ``RESULTS_DIR/studies``) and writes ``RESULTS_DIR/report.md``
and ``RESULTS_DIR/report.json``: one row per claim of the paper with the paper's
words, the statistic, its test (p-value or bootstrap fraction, n), the configuration,
the data's provenance and a verdict. No number of the report is typed by hand.

Tests are paired wherever the compared runs share seeds (every configuration of a
sweep uses the same seed keys): Wilcoxon's signed-rank test, two-sided, p < 0.05.
Every claim row carries its declared primary statistic's effect (Hodges–Lehmann
estimate of the paired differences with its 95 % interval, the minimal detectable
shift at its n; the other snapshots as sensitivity) and the p-values its verdict
reads, uncorrected and corrected over the report's whole family (Holm, which the
verdicts use; Benjamini–Hochberg beside it: ``verdicts.apply_family``). Sameness
claims are tested for equivalence within a margin stated in their rule, difference
claims for a gain below it: p ≥ 0.05 alone is "inconclusive", never a verdict.

Partial or broken folders are said so, never read as whole: the provenance table
counts each folder's configuration files read of those its manifest lists ("4 of 6")
and names the missing and unreadable ones and those with non-finite test errors; a
claim whose inputs are among them is "not tested", with that reason (a selection
among the configurations that are there would pass for the grid's pick). A
manifest that cannot be read stops the report with an error that names it.

This module assembles the report (``build``: plain data, written as JSON; ``markdown``)
and holds its command (``main``). The parts, each importing only those listed before it:

- ``results_folder``: ``Experiment``, one results folder and its selection's picks;
- ``stats``: the statistics (paired tests, effect sizes with intervals, equivalence
  tests, MDE, Holm and BH, bootstraps, per-run effects, Fig. 3(b)'s Wilcoxon tables)
  and how numbers are printed;
- ``verdicts``: the verdict words, one claim row (``claim``), the family correction
  (``apply_family``), the margins and every verdict rule of Figs. 1-5 (each
  ``verdict_*`` function says its rule);
- ``claims_grid`` (claims of every grid: faster, best configuration), then
  ``claims_fig1`` ... ``claims_fig5``: the claims of each figure;
- ``studies``: the tables of the studies; ``report_outlook`` and ``report_selection``:
  the outlook sections (C-CMA-ES; continuous context selection), claims and tables.

Its names (``run_log_auc``, ``wilcoxon_tables``, ``fig3_claims``, ...) are importable
from here as before. Plain NumPy and SciPy: the report never imports JAX, and takes
seconds.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jcps.experiment import results
from jcps.paper import report_outlook, report_review, report_selection
from jcps.paper.claims_fig1 import fig1_claims, fig1_sources
from jcps.paper.claims_fig2 import (
    divergence_claim,
    divergence_summary,
    divergence_table,
    fig2_claims,
)
from jcps.paper.claims_fig3 import fig3_claims, replicate_marks
from jcps.paper.claims_fig4 import fig4_claims
from jcps.paper.claims_fig5 import active_comparison, fig5_claims
from jcps.paper.claims_grid import PAPER_BEST, best_claims, faster_claim
from jcps.paper.results_folder import Experiment, files_line, folder_provenance
from jcps.paper.stats import (
    ALPHA,
    CONVERGED,
    DIVERGED,
    LAST_WINDOW,
    REGIONS,
    diverged,
    first_below,
    fmt,
    fmt_p,
    holm_worse,
    mark,
    marks,
    region_errors,
    run_log_auc,
    wilcoxon,
    wilcoxon_tables,
    window_mean,
)
from jcps.paper.studies import (
    FIG5_STUDIES,
    arm_study_rows,
    fig5_round_robin_note,
    fig5_study_rows,
    ridge_study_rows,
)
from jcps.paper.verdicts import (
    INCONCLUSIVE,
    MIN_PAIRS,
    NOT_REPRODUCED,
    NOT_TESTED,
    PARTLY,
    REPRODUCED,
    apply_family,
    claim,
    not_tested,
)

__all__ = [
    "ALPHA",
    "CONVERGED",
    "DIVERGED",
    "FIG5_STUDIES",
    "INCONCLUSIVE",
    "LAST_WINDOW",
    "MIN_PAIRS",
    "NOT_REPRODUCED",
    "NOT_TESTED",
    "PAPER_BEST",
    "PARTLY",
    "PARTS",
    "REGIONS",
    "REPRODUCED",
    "Experiment",
    "active_comparison",
    "apply_family",
    "arm_study_rows",
    "best_claims",
    "build",
    "claim",
    "diverged",
    "divergence_claim",
    "divergence_summary",
    "divergence_table",
    "faster_claim",
    "fig1_claims",
    "fig2_claims",
    "fig3_claims",
    "fig4_claims",
    "fig5_claims",
    "fig5_study_rows",
    "first_below",
    "fmt",
    "fmt_p",
    "holm_worse",
    "main",
    "mark",
    "markdown",
    "marks",
    "not_tested",
    "parts",
    "region_errors",
    "replicate_marks",
    "ridge_study_rows",
    "run_log_auc",
    "wilcoxon",
    "wilcoxon_tables",
    "window_mean",
    "write",
]


# --- the report as data ---------------------------------------------------------------


# The report's parts that read one experiment folder each (and a study of it), with
# that folder: ``jcps.paper.reproduce`` computes them in a worker process as soon as
# the folder is final, while later experiments run, and hands them to ``build``.
PARTS = {"fig2": ("rastrigin", fig2_claims), "fig3": ("catapult", fig3_claims)}


def _studies(root: Path, studies: Path | None) -> Path | None:
    if studies is None and (root / "studies").is_dir():
        return root / "studies"
    return studies


def parts(root: Path, names: tuple[str, ...], studies: Path | None = None) -> dict:
    """{part: claims} of ``PARTS`` (a worker's job; ``build(precomputed=...)`` reads it)."""
    root = Path(root)
    studies = _studies(root, studies)
    return {name: PARTS[name][1](root, studies) for name in names}


def build(root: Path, studies: Path | None = None, precomputed: dict | None = None) -> dict:
    """Every claim, table and provenance of one results root, as plain data.

    ``precomputed``: {part: claims} computed earlier by ``parts`` for this root and
    studies folder, from the folders as they are now (else the report would mix
    states); parts not in it are computed here."""
    root = Path(root)
    studies = _studies(root, studies)
    done = dict(precomputed or {})
    unknown = set(done) - set(PARTS)
    if unknown:
        raise ValueError(f"precomputed parts {sorted(unknown)} are not parts of the report")
    done |= parts(root, tuple(n for n in PARTS if n not in done), studies)
    claims = fig1_claims(root) + done["fig2"] + done["fig3"]
    claims += fig4_claims(root) + fig5_claims(root, studies)
    claims += report_outlook.claims(root) + report_selection.claims(root)
    family = apply_family(claims)
    sources = fig1_sources(root)  # the Fig. 1 toy's manifest, where it has one
    outlook = [f"{env}_cmaes" for env in report_outlook.ENVS] + list(report_selection.FOLDERS)
    for name in ("rastrigin", "catapult", "arm", "catapult_active", *outlook):
        if (root / name / "manifest.json").exists():
            sources[name] = folder_provenance(*results.load_runs(root / name))
    if studies is not None:
        for f in sorted(studies.glob("*/manifest.json")):
            sources[f"studies/{f.parent.name}"] = folder_provenance(*results.load_runs(f.parent))
    tables = {}
    if (root / "catapult" / "manifest.json").exists():
        tables["catapult_wilcoxon"] = wilcoxon_tables(Experiment(root / "catapult"))
    if (root / "rastrigin" / "manifest.json").exists():
        tables["rastrigin_divergence"] = divergence_table(Experiment(root / "rastrigin"))
    for name in ("rastrigin", "catapult", "arm"):
        if (root / name / "manifest.json").exists():
            tables[f"{name}_selection"] = Experiment(root / name).rows
    tables["fig5_studies"] = fig5_study_rows(root, studies)
    tables["catapult_ridge"] = ridge_study_rows(studies)
    tables["arm_sigma"] = arm_study_rows(studies)
    tables["outlook"] = report_outlook.tables(root)
    tables["continuous_selection"] = report_selection.tables(root)
    tables["review"] = report_review.tables(root, studies)
    return {
        "root": str(root),
        "claims": claims,
        "family": family,
        "sources": sources,
        "tables": tables,
    }


# --- the report as Markdown -----------------------------------------------------------


def _md_table(header: list[str], rows: list[list]) -> list[str]:
    esc = lambda x: str(x).replace("|", "\\|").replace("\n", " ")  # noqa: E731
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]


def markdown(rep: dict) -> str:
    """The report as Markdown: the claim table first, then the evidence."""
    return "\n".join(_md_claims(rep) + _md_tables(rep["tables"])) + "\n"


def _md_claims(rep: dict) -> list[str]:
    """The claim table, the rules and the provenance."""
    fam = rep.get("family", {})
    lines = [
        f"# Reproduction report: {rep['root']}",
        "",
        "Generated by `python -m jcps.report` from the stored arrays; every number below is "
        "computed, none typed. Tests are paired (the runs of a sweep share seeds): "
        "Wilcoxon signed-rank, two-sided, p < 0.05. Each row's effect is the "
        "Hodges–Lehmann estimate of the paired differences (first method − second; "
        "negative: the first's errors are lower) of its declared primary statistic, with "
        "its 95 % interval (signed-rank inversion: exact up to 50 pairs, normal above) and "
        "the minimal detectable shift at 80 % power (MDE: normal approximation from the "
        "differences' standard deviation, efficiency 3/π; conservative where a few runs "
        "dominate it, e.g. most runs at the rounding floor). Sameness claims are tested "
        "for equivalence within a stated "
        "margin δ (TOST; non-inferiority for 'at least as fast'), difference claims for a "
        "gain smaller than δ: a verdict is reproduced, not reproduced or inconclusive "
        "(neither shown); the margin column gives the runs its margin test would need "
        "for 80 % power if the true difference were 0 (normal approximation from the "
        "differences' SD, efficiency 3/π: `stats.n_for_margin`), so a reader sees where "
        "a margin test could hardly succeed (like the MDE, very conservative for "
        "heavy-tailed differences: Fig. 2's similar optimum, most runs at the rounding "
        "floor and a few stuck, shows equivalence at 50 runs where it asks for tens of "
        "thousands). "
        f"The claim table is one family: every p-value a verdict reads "
        f"({fam.get('size', 0)} tests); verdicts use Holm's correction over it, "
        "Benjamini–Hochberg is shown beside. Each later section (Fig. 2 at the paper's "
        "configurations and both ridges, the held-out selection, Fig. 5's power and "
        "3,000-run tests, the Fig. 3(b) cells, the study tables) is a secondary analysis "
        "that corrects within itself (its family is stated there) and changes no verdict "
        "of the claim table. "
        "Each verdict's rule and margin are in the section below the table and in "
        "`jcps/paper/verdicts.py` (the outlook's and the continuous selection's in "
        "`jcps/paper/report_outlook.py` and `report_selection.py`).",
        "",
        "## Claims",
        "",
    ]
    lines += _md_table(
        [
            "figure",
            "claim (the paper's words)",
            "statistic",
            "test",
            "n",
            "primary: effect [95 % CI]",
            "MDE",
            "p (uncorrected)",
            "p Holm",
            "p BH",
            "equivalence / margin",
            "verdict",
        ],
        [_md_claim_row(c) for c in rep["claims"]],
    )
    lines += ["", "## Configurations and rules", ""]
    lines += _md_table(
        ["id", "configuration", "source", "rule"],
        [
            [c["id"], c["configuration"], c["source"], " ".join(c["rule"].split())]
            for c in rep["claims"]
        ],
    )
    lines += _md_sensitivity(rep["claims"])
    lines += ["", "## Provenance", ""]
    lines += _md_table(
        ["results", "where they come from"],
        [[k, _source_line(v)] for k, v in rep["sources"].items()],
    )
    return lines


def _md_effect(e: dict) -> str:
    lo, hi = fmt(e["ci_low"]), fmt(e["ci_high"])
    return f"{e['snapshot']}: {fmt(e['estimate'])} [{lo}, {hi}] {e['units']}"


def _md_tests(c: dict, key: str) -> str:
    return "; ".join(f"{k} {fmt(t[key], 2)}" for k, t in c.get("tests", {}).items()) or "–"


def _md_margin(c: dict) -> str:
    """The margin and the one-sided or equivalence test that the verdict reads."""
    e, tests = c.get("effect"), c.get("tests", {})
    if not e or "margin" not in e:
        return "n/a"
    for name, word in (
        ("equivalence", "equivalent within ±"),
        ("non-inferiority", "not worse by "),
        ("small gain", "gain smaller than "),
    ):
        if name in tests:
            h = tests[name]["p_holm"] if "p_holm" in tests[name] else tests[name]["p"]
            shown = "shown" if h < ALPHA else "not shown"
            need = e.get("n_equivalence" if name == "equivalence" else "n_one_sided")
            power = f"; 80 % power needs {need:,} runs (has {e['n']:,})" if need else ""
            return f"{word}{fmt(e['margin'])}: {shown} (Holm p {fmt(h, 2)}){power}"
    return "n/a: no margin test in this rule"


def _md_claim_row(c: dict) -> list:
    e = c.get("effect")
    verdict = f"**{c['verdict']}**"
    if c.get("verdict_uncorrected", c["verdict"]) != c["verdict"]:
        verdict += f" (uncorrected: {c['verdict_uncorrected']})"
    return [
        f'<a id="{c["id"]}"></a>{c["figure"]}',
        c["paper"],
        c["statistic"],
        c["test"],
        c["n"],
        _md_effect(e) if e else f"n/a: {c.get('no_effect') or '–'}",
        fmt(e["mde"]) if e else "n/a",
        _md_tests(c, "p"),
        _md_tests(c, "p_holm"),
        _md_tests(c, "p_bh"),
        _md_margin(c),
        verdict,
    ]


def _md_sensitivity(claims: list[dict]) -> list[str]:
    rows = [
        [c["id"], _md_effect(e), fmt(e["mde"]), fmt(e["p"], 2)]
        for c in claims
        for e in c.get("sensitivity", [])
    ]
    if not rows:
        return []
    head = [
        "",
        "## Sensitivity: the other snapshots",
        "",
        "Each row's primary snapshot is declared in its claim (above); the others are "
        "reported here, not tested: their p-values are uncorrected and enter no verdict.",
        "",
    ]
    return head + _md_table(["id", "snapshot: effect [95 % CI]", "MDE", "p (uncorrected)"], rows)


def _source_line(p: dict) -> str:
    """A folder's provenance, and which of its files are missing, unreadable or hold
    non-finite test errors (where any are)."""
    line = results.provenance_line(p)
    return f"{line}; {note}" if (note := files_line(p)) else line


def _md_tables(t: dict) -> list[str]:
    """The evidence tables that the report has."""
    out = _md_wilcoxon(t) + _md_selection(t) + _md_fig5(t) + _md_studies(t)
    out += report_outlook.markdown(t.get("outlook", {}))
    out += report_selection.markdown(t.get("continuous_selection", {}))
    return out + report_review.markdown(t.get("review", {}))


def _md_wilcoxon(t: dict) -> list[str]:
    lines = []
    if "catapult_wilcoxon" in t:
        lines += ["", "## Fig. 3(b): the Wilcoxon tables (aC-REPS vs C-REPS)", ""]
        for name, table in t["catapult_wilcoxon"].items():
            ues = sorted({r["update_every"] for r in table})
            by_ue = lambda ue, key, table=table: "".join(  # noqa: E731
                r[key] for r in table if r["update_every"] == ue
            )
            lines.append(
                f"**{name}**: "
                + "; ".join(
                    f"update every {ue}: `{by_ue(ue, 'result')}` (after Holm "
                    f"`{by_ue(ue, 'result_holm')}`)"
                    for ue in ues
                )
                + " (ε ascending)"
            )
            lines.append("")
        lines += [
            "Per cell, p uncorrected and corrected over its table's 15 cells (Holm; BH):",
            "",
        ]
        names = list(t["catapult_wilcoxon"])
        first = t["catapult_wilcoxon"][names[0]]
        lines += _md_table(
            ["update_every", "ε", *(f"{n}: p / Holm / BH" for n in names)],
            [
                [r["update_every"], fmt(r["epsilon"])]
                + [
                    f"{fmt(c['p_value'], 2)} / {fmt(c['p_holm'], 2)} / {fmt(c['p_bh'], 2)} "
                    f"({c['result']})"
                    for c in (t["catapult_wilcoxon"][n][i] for n in names)
                ]
                for i, r in enumerate(first)
            ],
        )
    return lines


def _md_selection(t: dict) -> list[str]:
    lines = []
    for name in ("rastrigin", "catapult", "arm"):
        rows = t.get(f"{name}_selection")
        if not rows:
            continue
        lines += ["", f"## {name}: the selection protocol", ""]
        lines += _md_table(
            [
                "method",
                "update_every",
                "ε",
                "episode",
                "median",
                "95 % CI",
                "log-area",
                "tied",
                "pick",
            ],
            [
                [
                    r["method"],
                    r["update_every"],
                    fmt(r.get("epsilon")),
                    f"{r['chosen_at']:,}",
                    fmt(r["chosen_median"]),
                    f"[{fmt(r['chosen_ci_low'])}, {fmt(r['chosen_ci_high'])}]",
                    fmt(r["log_auc"]),
                    "yes" if r["tied"] else "",
                    "**pick**" if r["best"] else "",
                ]
                for r in rows
            ],
        )
    if t.get("rastrigin_divergence"):
        lines += ["", "## Fig. 2: diverging runs per configuration (reach 1e-2, then > 0.1)", ""]
        lines += _md_table(
            ["configuration", "median < 1e-2 at", "as fast as aC-REPS", "diverged"],
            [
                [
                    r["configuration"],
                    fmt(r["reach_1e-2_at"]),
                    "yes" if r["fast"] else "",
                    f"{r['diverged']}/{r['n_runs']}",
                ]
                for r in t["rastrigin_divergence"]
            ],
        )
    return lines


def _md_fig5(t: dict) -> list[str]:
    lines = []
    if t.get("fig5_studies"):
        lines += ["", "## Fig. 5: what drives the bandit, and its variants", ""]
        lines += _md_table(
            [
                "variant",
                "final: active / round robin",
                "HL Δ final [95 % CI]",
                "p / Holm / BH",
                "s ∈ [5, 7]: active / rr",
                "p / Holm / BH",
                "ρ > 0 (updates 1-5; 3+)",
            ],
            [
                [
                    r["variant"],
                    f"{r['final_active']:.3f} / {r['final_round_robin']:.3f}",
                    "{:.3g} [{}, {}]".format(
                        r["final_effect"][0], *map(fmt, r["final_effect"][1:])
                    ),
                    f"{fmt(r['final_p'], 2)} / {fmt(r['final_p_holm'], 2)} / "
                    f"{fmt(r['final_p_bh'], 2)}",
                    f"{r['hill_active']:.3f} / {r['hill_round_robin']:.3f}",
                    f"{fmt(r['hill_p'], 2)} / {fmt(r['hill_p_holm'], 2)} / "
                    f"{fmt(r['hill_p_bh'], 2)}",
                    "unrecorded"
                    if r["rho_positive"] is None
                    else ", ".join(f"{v:.1%}" for v in r["rho_positive"][:5])
                    + f"; {r['rho_positive'][5]:.2%}",
                ]
                for r in t["fig5_studies"]
            ],
        )
        lines += [
            "",
            "Holm and BH: corrected over this table's p-values (final and s ∈ [5, 7] of "
            "every row, its own family).",
        ]
        if note := fig5_round_robin_note(t["fig5_studies"]):
            lines += ["", note]
    return lines


def _md_studies(t: dict) -> list[str]:
    lines = []
    if t.get("catapult_ridge"):
        lines += ["", "## Catapult at update every 200: ridge, ridge on the constant, σ0", ""]
        lines += _md_table(
            [
                "ridge",
                "ridge_constant",
                "σ0",
                "C-REPS ε=0.5/1/2: median @7,400 → @15,000",
                "aC-REPS",
                "marks final",
                "@chosen",
                "last 2,000",
            ],
            [
                [
                    fmt(r["ridge"]),
                    fmt(r["ridge_constant"]),
                    fmt(r["sigma0"]),
                    ", ".join(
                        f"{v[0]:.3f}→{v[1]:.3f}" for k, v in r.items() if k.startswith("creps_eps")
                    ),
                    ", ".join(
                        f"{v[0]:.3f}→{v[1]:.3f}" for k, v in r.items() if k.startswith("acreps_eps")
                    ),
                    f"`{r['final']}` (Holm `{r['final_holm']}`)",
                    f"`{r['chosen_at']}` (Holm `{r['chosen_at_holm']}`)",
                    f"`{r['last_2000']}` (Holm `{r['last_2000_holm']}`)",
                ]
                for r in t["catapult_ridge"]
            ],
        )
    if t.get("arm_sigma"):
        lines += ["", "## Arm: ε × σ0 at update every 100 (median landing error at 7,500)", ""]
        lines += _md_table(
            [
                "method",
                "ε",
                "σ0",
                "median (q25–q75) m",
                "ESS first / median",
                "trace Σ final",
                "best ε for σ0",
            ],
            [
                [
                    r["method"],
                    fmt(r["epsilon"]),
                    fmt(r["sigma0"]),
                    f"{r['median_7500']:.3f} ({r['q25']:.3f}–{r['q75']:.3f})",
                    f"{r['ess_first']:.1f} / {r['ess_median']:.1f}",
                    fmt(r["trace_sigma_final"]),
                    "yes" if r["best_for_sigma0"] else "",
                ]
                for r in t["arm_sigma"]
            ],
        )
    return lines


# --- writing and the command ----------------------------------------------------------


def write(
    root: Path, studies: Path | None = None, precomputed: dict | None = None
) -> tuple[Path, Path]:
    """Build the report of ``root`` and write ``report.md`` and ``report.json`` there
    (``precomputed``: as ``build``'s)."""
    root = Path(root)
    rep = build(root, studies, precomputed)
    results.save_json(root / "report.json", rep)
    results.atomic_write_bytes(root / "report.md", markdown(rep).encode())
    return root / "report.md", root / "report.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m jcps.report",
        description="Test every claim of the paper on a results root (results/quick, "
        "results/paper) and write report.md and report.json there.",
    )
    parser.add_argument("results", help="the results root (holds rastrigin/, catapult/, ...)")
    parser.add_argument("--studies", help="the studies folder (default RESULTS/studies)")
    args = parser.parse_args(argv)
    root = Path(args.results)
    if not root.is_dir():
        print(f"error: {root} is not a folder", file=sys.stderr)
        return 2
    try:
        md, js = write(root, Path(args.studies) if args.studies else None)
    except results.UnreadableResults as err:  # its message names the file
        print(f"error: {err}", file=sys.stderr)
        return 2
    rep = results.load_json(js)
    for c in rep["claims"]:
        print(f"{c['figure']:8} {c['id']:22} {c['verdict']}")
    print(f"wrote {md} and {js}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
