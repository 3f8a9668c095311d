"""Fig. 5 decided by enough runs: the power of the paper's 100 runs, the tests at 3,000
runs and the rerun (batch-shape) variance of the round robin.

- ``power_analysis``: from the root's 100-run ``catapult_active``, the SD of the paired
  final differences (active − round robin), the minimal detectable shift at its n
  (``stats.mde_paired``) and the runs needed (``n_for_power``) for 80 % power at
  relative effects of 3, 5 and 10 % of round robin's mean final error.
- ``power_rows``: the 3,000-run folders (``POWER_FOLDERS`` in ``RESULTS/../power``),
  active against round robin at 1,000 episodes ("about equal early"), at the end
  ("slightly better in the long run") and over s ∈ [5, 7] ("behind the hill"): means
  ± s.e., the Hodges–Lehmann estimate of the paired differences with its 95 % CI,
  Wilcoxon's p and the TOST equivalence p within the claim table's margin
  (``verdicts.margin_error``: ``MARGIN_FRACTION`` of round robin's median); and
  ``scaled_claims``: Fig. 5's three claims by the claim table's own rules
  (``claims_fig5.fig5_claims``) on each 3,000-run variant.
- ``rerun_rows``: the same seeds of one configuration from batches of other shapes,
  compared run by run.

Plain NumPy and SciPy on the arrays; no JAX.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import scipy.stats

from jcps.experiment import results
from jcps.paper.agreement import config_differences, md_table, source_line, sources_markdown
from jcps.paper.claims_fig5 import SELECTIONS
from jcps.paper.stats import (
    ALPHA,
    fmt,
    fmt_p,
    hodges_lehmann,
    holm,
    mde_paired,
    region_errors,
    tost_paired,
    wilcoxon,
)
from jcps.paper.verdicts import MARGIN_FRACTION, apply_family, margin_error

REFERENCE = "catapult_active"  # the root's 100-run Fig. 5
POWER_FOLDERS = {
    "catapult_active_3000": "D-UCB, the paper's protocol (monotonic progress over V̂)",
    "fig5_best_reward_3000": "D-UCB, progress over the best reward so far (no PUBSVE)",
    "fig5_gamma_3000": "D-UCB, PUBSVE kernel width γ (0: the rule 10·d̄)",
}
RELATIVE_EFFECTS = (0.03, 0.05, 0.10)
POWER = 0.8
EARLY = 1000  # "initially": the episode of the early test, as in Fig. 5's claim
HILL = "[5, 7]"
SYMBOLS = {"gamma": "γ", "epsilon": "ε"}


def n_for_power(sd: float, effect: float, alpha: float = ALPHA, power: float = POWER) -> int:
    """The paired runs the two-sided signed-rank test at ``alpha`` needs to detect a
    location shift ``effect`` with probability ``power``, for differences of standard
    deviation ``sd``: the inverse of ``stats.mde_paired``, n = ((z_{1−α/2} + z_power)
    · sd / effect)² · π/3 (the paired t-test's n over the signed-rank test's asymptotic
    relative efficiency 3/π under normal differences), rounded up."""
    if not (np.isfinite(sd) and sd > 0):
        raise ValueError(f"sd must be a finite positive number, got {sd}")
    if not (np.isfinite(effect) and effect > 0):
        raise ValueError(f"effect must be a finite positive number, got {effect}")
    if not (0 < alpha < 1 and 0 < power < 1):
        raise ValueError(f"alpha and power must be in (0, 1), got {alpha}, {power}")
    z = scipy.stats.norm.ppf(1 - alpha / 2) + scipy.stats.norm.ppf(power)
    return int(np.ceil((z * sd / effect) ** 2 * np.pi / 3))


def _pair(folder: Path) -> tuple[dict, dict, dict]:
    """(manifest, active arrays, round-robin arrays) of a Fig. 5 folder; each arrays'
    ``"batch"`` is the size of the batch of runs its sweep ran (None: unrecorded)."""
    manifest, runs = results.load_runs(folder)
    listed = manifest["config"]["methods"]
    out = []
    for s in SELECTIONS:
        method = next(m for m in listed if m.endswith(s))
        (_, ue), arrays = next((k, v) for k, v in runs.items() if k[0] == method)
        entry = manifest.get("configurations", {}).get(results.config_file(method, ue), {})
        out.append(arrays | {"batch": entry.get("n_runs_total")})
    return manifest, out[0], out[1]


def power_analysis(folder: Path) -> dict:
    """The power of ``folder``'s paired final errors (active − round robin)."""
    _, act, rr = _pair(folder)
    x, y = act["test_error"][0][:, -1].astype(float), rr["test_error"][0][:, -1].astype(float)
    d, base = x - y, float(y.mean())
    sd, mde = float(np.std(d, ddof=1)), mde_paired(d, ALPHA, POWER)
    return {
        "folder": folder.name,
        "n": int(d.size),
        "round_robin_mean": base,
        "active_mean": float(x.mean()),
        "sd_difference": sd,
        "mde": mde,
        "mde_relative": mde / base,
        "needed": {f"{e:.0%}": n_for_power(sd, e * base) for e in RELATIVE_EFFECTS},
    }


def paired_comparison(x: np.ndarray, y: np.ndarray) -> dict:
    """Active ``x`` against round robin ``y`` (paired runs): means ± s.e., the HL
    estimate of x − y with its 95 % CI, Wilcoxon's p, and TOST's p within the claim
    table's margin (``verdicts.margin_error`` of y's median: ``MARGIN_FRACTION`` of
    it); ``finding`` in words (``finding``)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    d, n = x - y, x.size
    est, lo, hi = hodges_lehmann(d, 0.95)
    p, bound = wilcoxon(x, y), margin_error(float(np.median(y)))[0]
    tost = tost_paired(d, bound)
    se = lambda v: float(np.std(v, ddof=1) / np.sqrt(n))  # noqa: E731
    return {
        "n": n,
        "active": (float(x.mean()), se(x)),
        "round_robin": (float(y.mean()), se(y)),
        "mean_difference": (float(d.mean()), se(d)),
        "hl": (est, lo, hi),
        "p": p,
        "margin": bound,
        "tost_p": tost,
        "finding": finding(p, est, tost),
    }


def finding(p: float, hl: float, tost_p: float) -> str:
    """Active "better" or "worse" where Wilcoxon's p < 0.05 (by the sign of the HL
    estimate; ``power_rows`` passes p after Holm's correction over the variant's three
    tests), "equivalent" where TOST's p < 0.05 (inside the margin); both can hold
    (a real difference smaller than the margin); "inconclusive" where neither does."""
    words = []
    if p < ALPHA:
        words.append("active better" if hl < 0 else "active worse")
    if tost_p < ALPHA:
        words.append("equivalent")
    return " and ".join(words) or "inconclusive"


def _statistics(folder: Path, contexts: Path, act: dict, rr: dict, g: int) -> dict:
    """The per-run values of the three tests at grid point ``g``: (active, round robin)."""
    ep = act["episodes"]
    early = results.chosen_index(ep, EARLY)
    ctx = folder if (folder / "test_contexts.npz").exists() else contexts
    hill = [
        region_errors(ctx, {"final_context_errors": a["final_context_errors"][g : g + 1]})[HILL]
        for a in (act, rr)
    ]
    return {
        f"error at {int(ep[early]):,}": (
            act["test_error"][g][:, early],
            rr["test_error"][g][:, early],
        ),
        f"final error ({int(ep[-1]):,})": (act["test_error"][g][:, -1], rr["test_error"][g][:, -1]),
        f"final error over s ∈ {HILL}": tuple(hill),
    }


def power_rows(power: Path, root: Path) -> tuple[list[dict], dict]:
    """The tests of every 3,000-run folder and grid point, and the folders not compared
    (their experiment differs from the root's ``REFERENCE``: ``config_differences``)."""
    ref = results.read_manifest(root / REFERENCE / "manifest.json")["config"]
    rows, skipped = [], {}
    for name, what in POWER_FOLDERS.items():
        folder = power / name
        if not (folder / "manifest.json").exists():
            continue
        manifest, act, rr = _pair(folder)
        if diff := config_differences(manifest["config"], ref, n_runs=False):
            skipped[name] = diff
            continue
        traced = [k for k in manifest["config"]["grid"] if k not in ("update_every", "epsilon")]
        for g in range(act["test_error"].shape[0]):
            point = ", ".join(f"{SYMBOLS.get(k, k)} = {fmt(float(act[k][g]))}" for k in traced)
            tests = [
                {"folder": name, "variant": what, "point": point, "statistic": stat}
                | paired_comparison(x, y)
                for stat, (x, y) in _statistics(folder, root / REFERENCE, act, rr, g).items()
            ]
            # the family of one variant: Fig. 5's three claims (early, long run, hill)
            for r, p in zip(tests, holm([r["p"] for r in tests]), strict=True):
                r["p_holm_variant"] = float(p)
                r["finding"] = finding(float(p), r["hl"][0], r["tost_p"])
            rows += tests
    return rows, skipped


SCALED = {"catapult_active_3000": None, "fig5_best_reward_3000": None, "fig5_gamma_3000": 10.0}


def scaled_claims(power: Path, root: Path, skip: dict | None = None) -> list[dict]:
    """Fig. 5's three claims by the claim table's own function and rules
    (``claims_fig5.fig5_claims``) on each 3,000-run variant of ``SCALED`` (at its grid
    point where a value is given: the PUBSVE width γ), their tests one family per
    variant (Holm, ``verdicts.apply_family``: Fig. 5's three claims); ``skip``: folders
    not compared."""
    from jcps.paper.claims_fig5 import fig5_claims  # the claims' rules, not their data

    out = []
    with tempfile.TemporaryDirectory(prefix="jcps_power_") as tmp:
        for name, value in SCALED.items():
            folder = power / name
            if (skip and name in skip) or not (folder / "manifest.json").exists():
                continue
            scratch = Path(tmp) / name
            point = as_fig5_root(folder, value, scratch, root / REFERENCE / "test_contexts.npz")
            claims = fig5_claims(scratch, None, scaled=False)
            family = apply_family(claims)
            out.append({"folder": name, "point": point, "claims": claims, "family": family})
    return out


def as_fig5_root(folder: Path, gamma: float | None, into: Path, contexts: Path) -> str:
    """Write ``folder`` (its grid point γ = ``gamma``, or its only one) as a results
    root's ``catapult_active`` under ``into``, with the catapult's test contexts
    ``contexts`` (deterministic; the packed folders left them out); the point in words."""
    manifest = results.read_manifest(folder / "manifest.json")
    grid = manifest["config"]["grid"]
    g, point = 0, ""
    if gamma is not None:
        g, point = grid["gamma"].index(gamma), f"γ = {gamma:g}"
    G = max(len(v) for k, v in grid.items() if k != "update_every")
    target = into / REFERENCE
    target.mkdir(parents=True)
    for f in sorted(folder.glob("*__ue*.npz")):
        arrays = results.load_npz(f)
        results.save_npz(
            target / f.name,
            **{
                k: v[g : g + 1] if k != "episodes" and np.ndim(v) and len(v) == G else v
                for k, v in arrays.items()
            },
        )
    manifest["config"]["grid"] = {
        k: v[g : g + 1] if k != "update_every" and len(v) == G else v for k, v in grid.items()
    }
    manifest.pop("files", None)
    manifest.pop("error_floor", None)
    results.save_json(target / "manifest.json", manifest)
    shutil.copyfile(contexts, target / "test_contexts.npz")
    return point


def rerun_rows(power: Path) -> list[dict]:
    """One configuration's runs from two batches (same seeds, other batch shapes)
    compared run by run at the end: the fraction of runs whose final error differs,
    the difference of the means against the s.e. of a mean and of the paired
    difference."""
    base_name = "catapult_active_3000"
    if not (power / base_name / "manifest.json").exists():
        return []
    _, base_act, base_rr = _pair(power / base_name)
    out = []
    for name in ("fig5_best_reward_3000", "fig5_gamma_3000"):
        if not (power / name / "manifest.json").exists():
            continue
        _, act, rr = _pair(power / name)
        # round robin ignores the swept γ: its grid points repeat one configuration
        pairs = [("round robin", base_rr, rr, 0)]
        if name == "fig5_gamma_3000":  # γ = 0 is the paper's width rule: the same active
            g0 = int(np.flatnonzero(np.asarray(act["gamma"]) == 0)[0])
            pairs.append(("active (γ = 0)", base_act, act, g0))
        for what, a, b, g in pairs:
            x, y = a["test_error"][0][:, -1].astype(float), b["test_error"][g][:, -1].astype(float)
            d = x - y
            se_mean = float(np.std(x, ddof=1) / np.sqrt(x.size))
            se_diff = float(np.std(d, ddof=1) / np.sqrt(x.size))
            out.append(
                {
                    "configuration": what,
                    "folder": name,
                    "batches": f"{base_name} ({_batch(a)}) vs {name} ({_batch(b)})"
                    + (f", γ = {fmt(float(b['gamma'][g]))}" if "gamma" in b else ""),
                    "differ": float(np.mean(x != y)),
                    "differ_1e-3": float(np.mean(np.abs(d) > 1e-3)),
                    "means": (float(x.mean()), float(y.mean())),
                    "difference": float(d.mean()),
                    "se_mean": se_mean,
                    "se_difference": se_diff,
                    "inside_se": bool(abs(d.mean()) <= se_mean),
                    "p": wilcoxon(x, y),
                    "grid_points_equal": _grid_points_equal(b) if what == "round robin" else None,
                }
            )
    return out


def _grid_points_equal(arrays: dict) -> float | None:
    """The fraction of runs whose final errors are equal at every grid point of one
    batch (None where the batch has one grid point)."""
    final = arrays["test_error"][:, :, -1]
    if final.shape[0] < 2:
        return None
    return float(np.mean(np.all(final == final[:1], axis=0)))


def _batch(arrays: dict) -> str:
    return f"batch of {arrays['batch']:,} runs" if arrays["batch"] else "batch unrecorded"


def tables(root: Path, power: Path | None = None) -> dict:
    """The power analysis, the 3,000-run tests (Holm over their Wilcoxon p-values) and
    the rerun rows, for a root and its ``power`` folder (default ``ROOT/../power``);
    empty where neither the root's ``REFERENCE`` nor the power folder exists."""
    root = Path(root)
    power = Path(power) if power is not None else root.parent / "power"
    out = {}
    if (root / REFERENCE / "manifest.json").exists():
        out["analysis"] = power_analysis(root / REFERENCE)
        if power.is_dir():
            out["rows"], out["not_compared"] = power_rows(power, root)
            if out["rows"]:
                adjusted = holm([r["p"] for r in out["rows"]])
                for r, p in zip(out["rows"], adjusted, strict=True):
                    r["p_holm_table"] = float(p)
            out["rerun"] = rerun_rows(power)
            out["scaled"] = scaled_claims(power, root, out["not_compared"])
            out["power"] = str(power)
            out["sources"] = {
                f"{power.name}/{name}": source_line(power / name)
                for name in POWER_FOLDERS
                if (power / name / "manifest.json").exists()
            }
    return out


def markdown(t: dict) -> list[str]:
    """The report's section on Fig. 5's power (nothing without the analysis)."""
    if not t.get("analysis"):
        return []
    a = t["analysis"]
    lines = [
        "",
        "## Fig. 5: power, 3,000 runs and the rerun variance",
        "",
        f"**Power of the {a['n']} runs** of `{a['folder']}`: final mean error active "
        f"{a['active_mean']:.3f}, round robin {a['round_robin_mean']:.3f}; SD of the paired "
        f"final differences {a['sd_difference']:.3f}; the signed-rank test detects a shift "
        f"of {a['mde']:.3f} ({a['mde_relative']:.0%} of round robin's mean) with "
        f"{POWER:.0%} power at α = {ALPHA}. Runs needed for {POWER:.0%} power: "
        + ", ".join(f"{n:,} at {e}" for e, n in a["needed"].items())
        + " (`n_for_power`: the normal approximation over the signed-rank test's "
        "efficiency 3/π).",
    ]
    if t.get("rows"):
        lines += [
            "",
            f"**The 3,000-run tests** (`{t['power']}`; paired runs; HL: the Hodges–Lehmann "
            "estimate of active − round robin with its 95 % CI; TOST: equivalence within "
            f"±{MARGIN_FRACTION:.0%} of round robin's median (the claim table's margin, "
            "`verdicts.margin_error`); Wilcoxon's p "
            "with Holm's correction over the variant's three tests (Fig. 5's three claims: the "
            "family the finding reads) and over the whole table):",
        ]
        lines += sources_markdown(t.get("sources", {}))
        lines += [""]
        lines += md_table(
            POWER_HEADER,
            [_power_cells(r) for r in t["rows"]],
        )
    lines += _scaled_markdown(t.get("scaled", []))
    for name, why in t.get("not_compared", {}).items():
        lines += [
            "",
            f"{name}: not compared, its experiment differs from the root's in {', '.join(why)}.",
        ]
    if t.get("rerun"):
        lines += _rerun_markdown(t["rerun"])
    return lines


POWER_HEADER = ["variant", "statistic", "active ± s.e.", "round robin ± s.e.", "HL [95 % CI]"]
POWER_HEADER += ["Wilcoxon p (Holm: variant; table)", "TOST p (margin)", "finding"]
RERUN_HEADER = ["configuration", "batches", "final errors differ", "by > 1e-3", "means"]
RERUN_HEADER += ["difference", "s.e. of a mean / of the paired difference", "inside the s.e."]


def _scaled_markdown(scaled: list[dict]) -> list[str]:
    if not scaled:
        return []
    lines = [
        "",
        "**Fig. 5's claims at 3,000 runs**, by the claim table's own rules "
        "(`claims_fig5.fig5_claims`), Holm over each variant's tests:",
        "",
    ]
    return lines + md_table(
        ["variant", "claim", "statistic", "test", "verdict (uncorrected)"],
        [
            [
                POWER_FOLDERS[v["folder"]] + (f" ({v['point']})" if v["point"] else ""),
                c["id"],
                c["statistic"],
                c["test"],
                f"**{c['verdict']}** ({c.get('verdict_uncorrected', c['verdict'])})",
            ]
            for v in scaled
            for c in v["claims"]
        ],
    )


def _power_cells(r: dict) -> list:
    lo, hi = r["hl"][1], r["hl"][2]
    return [
        r["variant"] + (f" ({r['point']})" if r["point"] else ""),
        r["statistic"],
        f"{r['active'][0]:.3f} ± {r['active'][1]:.3f}",
        f"{r['round_robin'][0]:.3f} ± {r['round_robin'][1]:.3f}",
        f"{r['hl'][0]:+.4f} [{lo:+.4f}, {hi:+.4f}]",
        f"{fmt(r['p'], 2)} ({fmt(r['p_holm_variant'], 2)}; {fmt(r['p_holm_table'], 2)})",
        f"{fmt(r['tost_p'], 2)} (±{r['margin']:.4f})",
        r["finding"],
    ]


def _rerun_markdown(rows: list[dict]) -> list[str]:
    lines = [
        "",
        "**Rerun variance**: one configuration's runs (same seeds) from batches of other "
        "shapes, compared run by run at the end; the difference of the means against the "
        "s.e. of one mean:",
        "",
    ]
    lines += md_table(
        RERUN_HEADER,
        [
            [
                r["configuration"],
                r["batches"],
                f"{r['differ']:.1%}",
                f"{r['differ_1e-3']:.1%}",
                f"{r['means'][0]:.4f} / {r['means'][1]:.4f}",
                f"{r['difference']:+.4f} ({fmt_p(r['p'])})",
                f"{r['se_mean']:.4f} / {r['se_difference']:.4f}",
                "yes" if r["inside_se"] else "no",
            ]
            for r in rows
        ],
    )
    for r in (r for r in rows if r.get("grid_points_equal") is not None):
        lines += [
            "",
            f"Within {r['folder']}'s batch, round robin's grid points (the swept value does "
            f"not enter it) are equal run by run in {r['grid_points_equal']:.0%} of runs.",
        ]
    return lines
