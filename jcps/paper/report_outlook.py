"""The report's outlook section (issue 19): PUBSVE with C-CMA-ES.

Reads ``<root>/<env>_cmaes`` (C-CMA-ES, aC-CMA-ES variants (a) and (b); docs/algorithms.md §9)
beside ``<root>/<env>`` (C-REPS, aC-REPS) for the Rastrigin and the catapult. Every
comparison is paired by seed: the experiments share ``seed`` and runs, so run i of
one folder and run i of the other start from the same key. NumPy and SciPy only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jcps.experiment import names
from jcps.paper.claims_grid import log_area_effects
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import (
    ALPHA,
    CONVERGED,
    first_below,
    fmt,
    fmt_p,
    holm_worse,
    marks,
    run_log_auc,
    wilcoxon_tables,
)
from jcps.paper.verdicts import (
    FAMILY,
    INCONCLUSIVE,
    NOT_REPRODUCED,
    PARTLY,
    REPRODUCED,
    claim,
    not_tested,
    verdict_noninferior,
)

ENVS = ("rastrigin", "catapult")
VARIANTS = ("accmaes", "accmaes_draw")
FIGURE = "outlook"


def _verdict_variant(p: float, diff: float, worse_after_holm: int, p_small: float) -> str:
    """Reproduced if the variant's pick has a significantly lower per-run log-area up to
    chosen_at than C-CMA-ES's pick (paired Wilcoxon, Hodges–Lehmann effect < 0) and no
    grid cell is significantly worse at the final episode after Holm's correction
    over the grid; partly if only the first holds; not reproduced if its log-area is
    significantly larger or its gain is shown smaller than δ (one-sided, p < 0.05);
    inconclusive otherwise. The cell marks are Fig. 3(b)'s (+ better, o no detectable
    difference, − worse)."""
    if p < ALPHA and diff < 0:
        return REPRODUCED if worse_after_holm == 0 else PARTLY
    return NOT_REPRODUCED if (p < ALPHA and diff > 0) or p_small < ALPHA else INCONCLUSIVE


def as_fast_claim(cma: Experiment, reps: Experiment) -> dict:
    """C-CMA-ES's pick against C-REPS's pick, each by the selection protocol."""
    env = cma.cfg["env"]
    key, paper = (
        f"outlook_{env}_ccmaes_vs_creps",
        (
            f"C-CMA-ES converges on the {env} at least as fast as C-REPS at its best "
            "configuration (issue 19)"
        ),
    )
    inputs = ((cma, "ccmaes"), (reps, "creps"))
    problems = [f"{e.folder.name}: {x}" for e, m in inputs if (x := e.problems((m,)))]
    if problems:
        return not_tested(FIGURE, key, paper, "incomplete results: " + "; ".join(problems))
    a, c = cma.best("ccmaes"), reps.best("creps")
    if a is None or c is None:
        return not_tested(FIGURE, key, paper, "no C-CMA-ES or C-REPS results")
    upto = min(cma.cfg["chosen_at"], reps.cfg["chosen_at"])
    ea, ep_a = cma.curve(a)
    ec, ep_c = reps.curve(c)
    e, sens, why = log_area_effects((ea, ep_a, cma.floor), (ec, ep_c, reps.floor), upto)
    x, y = run_log_auc(ea, ep_a, upto, cma.floor), run_log_auc(ec, ep_c, upto, reps.floor)
    stat = (
        f"median per-run log10-area up to {upto:,}: C-CMA-ES {np.median(x):.3g}, C-REPS "
        f"{np.median(y):.3g} (median paired difference {np.median(x - y):.3g}); final medians "
        f"{np.median(np.maximum(ea[:, -1], cma.floor)):.3g} vs "
        f"{np.median(np.maximum(ec[:, -1], reps.floor)):.3g} (floored at the rounding level)"
    )
    if env == "rastrigin":
        at_a = first_below(np.median(ea, 0), ep_a, CONVERGED)
        at_c = first_below(np.median(ec, 0), ep_c, CONVERGED)
        stat += f"; median below {CONVERGED:g} after {fmt(at_a)} vs {fmt(at_c)} episodes"
    return claim(
        FIGURE,
        key,
        paper,
        stat,
        f"Wilcoxon {fmt_p(e['p'])}; non-inferiority +{e['margin']:.3g} {fmt_p(e['p_noninferior'])}",
        len(x),
        f"{cma.describe(a)} vs {reps.describe(c)}",
        f"{cma.folder.name}, {reps.folder.name}",
        None,
        verdict_noninferior.__doc__ + f" The {why}." + FAMILY,
        pairs=len(x),
        effect=e,
        sensitivity=sens,
        tests={"difference": e["p"], "non-inferiority": e["p_noninferior"]},
        decide=lambda t: verdict_noninferior(t["non-inferiority"], t["difference"], e["estimate"]),
    )


def variant_claims(cma: Experiment) -> list[dict]:
    """aC-CMA-ES (each variant) against C-CMA-ES, cell by cell and pick against pick."""
    env, out = cma.cfg["env"], []
    base = cma.best("ccmaes")
    for v in VARIANTS:
        key = f"outlook_{env}_{v}_vs_ccmaes"
        paper = (
            f"{names.label(v)} learns faster than C-CMA-ES on the {env} (log-area up to "
            "chosen_at) and is nowhere worse at the final episode"
        )
        if problem := cma.problems(("ccmaes", v)):
            out.append(not_tested(FIGURE, key, paper, f"incomplete results: {problem}"))
            continue
        pick = cma.best(v)
        if pick is None or base is None:
            out.append(not_tested(FIGURE, key, paper, f"no {v} or ccmaes results"))
            continue
        tables = wilcoxon_tables(cma, v, "ccmaes")
        upto = cma.cfg["chosen_at"]
        ea, ep = cma.curve(pick)
        eb, ep_b = cma.curve(base)
        e, sens, why = log_area_effects((ea, ep, cma.floor), (eb, ep_b, cma.floor), upto)
        x, y = run_log_auc(ea, ep, upto, cma.floor), run_log_auc(eb, ep_b, upto, cma.floor)
        worse = holm_worse(tables["final"])
        final = marks(tables["final"])
        stat = (
            f"picks: median per-run log10-area {np.median(x):.3g} vs {np.median(y):.3g} "
            f"(paired difference {np.median(x - y):.3g}); cells at the final episode "
            f"`{final}` ({final.count('+')} better, {final.count('−')} worse, {worse} worse "
            "after Holm)"
        )
        out.append(
            claim(
                FIGURE,
                key,
                paper,
                stat,
                f"Wilcoxon {fmt_p(e['p'])} (picks); gain < {e['margin']:.3g} "
                f"{fmt_p(e['p_small_gain'])}",
                len(x),
                f"{cma.describe(pick)} vs {cma.describe(base)}",
                cma.folder.name,
                None,
                _verdict_variant.__doc__ + f" The {why}." + FAMILY,
                pairs=len(x),
                effect=e,
                sensitivity=sens,
                tests={"difference": e["p"], "small gain": e["p_small_gain"]},
                decide=_variant_decide(e["estimate"], worse),
            )
        )
    return out


def _variant_decide(diff: float, worse: int):
    return lambda t: _verdict_variant(t["difference"], diff, worse, t["small gain"])


def claims(root: Path) -> list[dict]:
    """The outlook's claims for every environment with C-CMA-ES results."""
    out = []
    for env in ENVS:
        cma_dir, reps_dir = Path(root) / f"{env}_cmaes", Path(root) / env
        if not (cma_dir / "manifest.json").exists():
            continue
        cma = Experiment(cma_dir)
        if (reps_dir / "manifest.json").exists():
            out.append(as_fast_claim(cma, Experiment(reps_dir)))
        out += variant_claims(cma)
    return out


def tables(root: Path) -> dict:
    """{env: {variant: Fig. 3(b)-style tables against C-CMA-ES}, and the picks}."""
    out = {}
    for env in ENVS:
        folder = Path(root) / f"{env}_cmaes"
        if not (folder / "manifest.json").exists():
            continue
        cma = Experiment(folder)
        out[env] = {
            "pairs": {v: wilcoxon_tables(cma, v, "ccmaes") for v in VARIANTS},
            "selection": cma.rows,
        }
    return out


def markdown(t: dict) -> list[str]:
    """The outlook's tables: the cell marks and every configuration's statistics."""
    lines = []
    for env, tab in t.items():
        lines += ["", f"## Outlook: C-CMA-ES and aC-CMA-ES on the {env}", ""]
        for v, pairs in tab["pairs"].items():
            for name, rows in pairs.items():
                ues = sorted({r["update_every"] for r in rows})
                cells = "; ".join(
                    f"N = {ue}: `{marks([r for r in rows if r['update_every'] == ue])}` "
                    "(after Holm `"
                    + "".join(r["result_holm"] for r in rows if r["update_every"] == ue)
                    + "`)"
                    for ue in ues
                )
                lines.append(f"**{names.label(v)} vs C-CMA-ES, {name}**: {cells} (σ0 ascending)")
                lines.append("")
        header = "| method | N | σ0 | median @chosen | 95 % CI | log-area | pick |"
        lines += [header, "|---|---|---|---|---|---|---|"]
        for r in tab["selection"]:
            lines.append(
                f"| {r['method']} | {r['update_every']} | {fmt(r.get('sigma0'))} | "
                f"{fmt(r['chosen_median'])} | [{fmt(r['chosen_ci_low'])}, "
                f"{fmt(r['chosen_ci_high'])}] | {fmt(r['log_auc'])} | "
                f"{'**pick**' if r['best'] else ''} |"
            )
    return lines
