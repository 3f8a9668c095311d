"""Cross-machine agreement: the same configurations and seeds computed on two machines,
compared as a statistic.

The paper's reproduction in the results root (``rastrigin``, ``catapult`` and
``catapult_active`` on a CPU, ``arm`` on an H200) and its rerun on one H100, stored
as the statistics arrays of ``benchmarks/pack_results.py`` (``ARCHIVE``, keys
``FOLDER/FILE/ARRAY`` and ``FOLDER/manifest.json``), are read here without JAX. For
every configuration and each of three statistics (the median final error, the median
at chosen_at, the median per-run log-area up to chosen_at; errors below the rounding
floor count as the floor, as in the selection protocol) each machine's value is
tested against the other's bootstrap 95 % interval (runs resampled, ``N_BOOT``
replicates, seed ``BOOT_SEED``); the statistic is the fraction of those checks inside.
The verdicts of Figs. 2-5 computed on both (without the studies, which only one
machine ran) are compared too: a verdict that differs is a flip.

``config_differences`` says whether two manifests describe the same experiment (the
held-out and power folders use it against the root's folders).
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import scipy.stats

from jcps.experiment import results
from jcps.paper.results_folder import Experiment, folder_provenance
from jcps.paper.stats import fmt, run_log_auc

# The H100's rerun of the paper profile, relative to the results root's parent.
ARCHIVE = Path("bench") / "paper_h100_2026-12-23" / "arrays.npz"
FOLDERS = ("rastrigin", "catapult", "arm", "catapult_active")
# Files an environment writes beside the arrays (deterministic: the same on any machine),
# which the archive leaves out; taken from the root's folder of the same experiment.
AUX_FILES = ("test_contexts.npz", "terrain.npz", "landscape.npz")
STATISTICS = ("final median", "median at chosen_at", "log-area median")
# P(|Z| < 1.96/√2): how often one of two independent equal-size samples' medians lies in
# the other's 95 % interval when both come from one distribution (normal limit)
INDEPENDENT = float(2 * scipy.stats.norm.cdf(1.959964 / np.sqrt(2)) - 1)
# Keys of a config that make it another experiment where they differ (n_runs, names,
# the profile's labels and the pinned eta_floor default are not among them).
SAME_KEYS = ("env", "env_kwargs", "seed", "dtype", "features", "n_episodes", "chosen_at")
SAME_ALGORITHM = ("n_samples_per_update", "n_training_contexts")


def config_differences(cfg: dict, ref: dict, n_runs: bool = True) -> list[str]:
    """The keys in which the experiment ``cfg`` differs from ``ref`` ([] where it is
    the same experiment): ``SAME_KEYS``, the algorithm's sample counts, the methods,
    the hyperparameters not swept by either grid and the grid values both sweep;
    with ``n_runs`` the number of runs too."""
    out = [k for k in SAME_KEYS if cfg.get(k) != ref.get(k)]
    alg, alg_ref = cfg.get("algorithm", {}), ref.get("algorithm", {})
    out += [f"algorithm.{k}" for k in SAME_ALGORITHM if alg.get(k) != alg_ref.get(k)]
    if set(cfg["methods"]) != set(ref["methods"]):
        out.append("methods")
    grids = set(cfg["grid"]) | set(ref["grid"])
    hyper, hyper_ref = cfg.get("hyper", {}), ref.get("hyper", {})
    keys = (set(hyper) | set(hyper_ref)) - grids
    out += [f"hyper.{k}" for k in sorted(keys) if hyper.get(k) != hyper_ref.get(k)]
    both = set(cfg["grid"]) & set(ref["grid"])
    out += [f"grid.{k}" for k in sorted(both) if cfg["grid"][k] != ref["grid"][k]]
    if n_runs and cfg.get("n_runs") != ref.get("n_runs"):
        out.append("n_runs")
    return out


def unpack_archive(archive: Path, into: Path, reference: Path) -> list[str]:
    """Write the folders of ``archive`` under ``into`` as results folders, with the
    environment's files (``AUX_FILES``) of the same folder of ``reference``; the names
    of the folders written."""
    folders: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    with open(archive, "rb") as f, np.load(f, allow_pickle=False) as z:
        for key in z.files:
            parts = key.split("/")
            if len(parts) == 2 and parts[1] == "manifest.json":
                (into / parts[0]).mkdir(parents=True, exist_ok=True)
                (into / parts[0] / "manifest.json").write_text(str(z[key]))
            elif len(parts) == 3:
                folders.setdefault(parts[0], {}).setdefault(parts[1], {})[parts[2]] = z[key]
            else:
                raise results.UnreadableResults(archive, f"unexpected key {key!r}")
    for name, files in folders.items():
        for file, arrays in files.items():
            results.save_npz(into / name / file, **arrays)
        for aux in AUX_FILES:
            if (reference / name / aux).exists():
                shutil.copyfile(reference / name / aux, into / name / aux)
    return sorted(folders)


def median_ci(v: np.ndarray, n_boot: int = results.N_BOOT, seed: int = results.BOOT_SEED):
    """(median, lo, hi): the median of per-run values ``v`` and its percentile bootstrap
    95 % interval (runs resampled with replacement)."""
    v = np.asarray(v, float)
    rng = np.random.default_rng(seed)
    boot = np.median(v[rng.integers(0, v.size, (n_boot, v.size))], axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return float(np.median(v)), float(lo), float(hi)


def per_run(exp: Experiment, row: dict) -> dict[str, np.ndarray]:
    """The per-run values behind ``STATISTICS`` for one configuration of ``exp``."""
    err, ep = exp.curve(row)
    i = results.chosen_index(ep, exp.cfg["chosen_at"])
    return {
        "final median": np.maximum(err[:, -1], exp.floor),
        "median at chosen_at": np.maximum(err[:, i], exp.floor),
        "log-area median": run_log_auc(err, ep, exp.cfg["chosen_at"], exp.floor),
    }


def _key(exp: Experiment, row: dict) -> tuple:
    return (row["method"], row["update_every"], *(row[k] for k in exp.traced))


def compare(a: Experiment, b: Experiment) -> list[dict]:
    """Every configuration of both machines and statistic: each value, its interval,
    whether each lies inside the other's, and how many runs agree bit for bit."""
    rows_b = {_key(b, r): r for r in b.rows}
    out = []
    for ra in a.rows:
        rb = rows_b.get(_key(a, ra))
        if rb is None:
            continue
        va, vb = per_run(a, ra), per_run(b, rb)
        same = float(np.mean(a.curve(ra)[0][:, -1] == b.curve(rb)[0][:, -1]))
        for stat in STATISTICS:
            (ma, la, ha), (mb, lb, hb) = median_ci(va[stat]), median_ci(vb[stat])
            out.append(
                {
                    "configuration": a.describe(ra),
                    "statistic": stat,
                    "a": (ma, la, ha),
                    "b": (mb, lb, hb),
                    "a_in_b": bool(lb <= ma <= hb),
                    "b_in_a": bool(la <= mb <= ha),
                    "degenerate": bool(la == ha and lb == hb),
                    "same_final_runs": same,
                }
            )
    return out


def fraction_inside(rows: list[dict], skip_degenerate: bool = False) -> tuple[int, int]:
    """(checks inside, checks): two per row (a in b's interval, b in a's)."""
    rows = [r for r in rows if not (skip_degenerate and r["degenerate"])]
    return sum(r["a_in_b"] + r["b_in_a"] for r in rows), 2 * len(rows)


def claim_verdicts(root: Path) -> dict[str, tuple[str, str]]:
    """{claim id: (verdict, uncorrected verdict)} of Figs. 2-5 on ``root`` without the
    studies, Holm over those claims' tests (``verdicts.apply_family``)."""
    # imported here: the claims are only needed for the flips (config_differences is
    # read by modules that do not test claims)
    from jcps.paper.claims_fig2 import fig2_claims
    from jcps.paper.claims_fig3 import fig3_claims
    from jcps.paper.claims_fig4 import fig4_claims
    from jcps.paper.claims_fig5 import fig5_claims
    from jcps.paper.verdicts import apply_family

    claims = fig2_claims(root, None) + fig3_claims(root, None)
    claims += fig4_claims(root) + fig5_claims(root, None, scaled=False)
    apply_family(claims)
    return {c["id"]: (c["verdict"], c["verdict_uncorrected"]) for c in claims}


def agreement(root: Path, archive: Path | None = None, flips: bool = True) -> dict | None:
    """The cross-machine table of ``root`` against ``archive`` (default: ``ARCHIVE``
    beside the root); None where there is no archive. A folder whose experiment differs
    (``config_differences``) is listed as not compared, with the keys; the verdicts are
    compared (``flips``) only where every folder is the same experiment on both."""
    root = Path(root)
    archive = Path(archive) if archive is not None else root.parent / ARCHIVE
    if not archive.exists():
        return None
    out = {"archive": str(archive), "folders": {}, "not_compared": {}, "rows": [], "sources": {}}
    with tempfile.TemporaryDirectory(prefix="jcps_agreement_") as tmp:
        other = Path(tmp)
        names = unpack_archive(archive, other, root)
        for name in (n for n in FOLDERS if n in names):
            if not (root / name / "manifest.json").exists():
                continue
            a, b = Experiment(root / name), Experiment(other / name)
            out["sources"][f"{archive.name}: {name}"] = source_line(other / name)
            if diff := config_differences(a.cfg, b.cfg):
                out["not_compared"][name] = diff
                continue
            if (why := a.problems()) or (why := b.problems()):
                out["not_compared"][name] = [why]
                continue
            rows = compare(a, b)
            out["rows"] += [{"folder": name, **r} for r in rows]
            out["folders"][name] = {
                "machines": (_machine(a.manifest), _machine(b.manifest)),
                "inside": fraction_inside(rows),
                "inside_informative": fraction_inside(rows, skip_degenerate=True),
                "same_final_runs": float(np.mean([r["same_final_runs"] for r in rows])),
            }
        if flips and out["folders"] and not out["not_compared"]:  # all of the same experiments
            here, there = claim_verdicts(root), claim_verdicts(other)
            out["verdicts"] = [
                {"id": k, "a": v[0], "b": there[k][0], "flip": v[0] != there[k][0]}
                | {"a_uncorrected": v[1], "b_uncorrected": there[k][1]}
                | {"flip_uncorrected": v[1] != there[k][1]}
                for k, v in here.items()
                if k in there
            ]
    out["inside"] = fraction_inside(out["rows"])
    out["inside_informative"] = fraction_inside(out["rows"], skip_degenerate=True)
    return out


def _machine(manifest: dict) -> str:
    dev = manifest.get("device", {})
    kind = dev.get("kind", "?")
    if kind == "cpu":
        return f"CPU ({dev.get('cpu') or dev.get('host', '?')})"
    return kind


def markdown(t: dict | None) -> list[str]:
    """The section of the report (nothing where there is no archive)."""
    if not t:
        return []
    ins, n = t["inside"]
    ins_i, n_i = t["inside_informative"]
    lines = [
        "",
        "## Cross-machine agreement: the paper's reproduction on two machines",
        "",
        f"Machine a: the arrays of this root; machine b: `{t['archive']}` (same "
        "configurations and seeds). For each configuration and statistic, each machine's "
        "value inside the other's bootstrap 95 % interval of the median over runs "
        f"({results.N_BOOT} replicates): **{ins} of {n} checks inside ({ins / max(n, 1):.1%})**; "
        f"{ins_i} of {n_i} ({ins_i / max(n_i, 1):.1%}) leaving out the statistics "
        "where both intervals are one point (every run at the rounding floor). For scale: "
        f"two independent samples of one distribution put a median inside the other's "
        f"95 % interval {INDEPENDENT:.0%} of the time (|Z| < 1.96/√2); runs on common "
        "seeds, which the machines share, agree more.",
        "",
    ]
    lines += md_table(
        ["folder", "machines (a / b)", "inside", "inside (informative)", "final errors equal"],
        [
            [
                name,
                " / ".join(f["machines"]),
                f"{f['inside'][0]} of {f['inside'][1]}",
                f"{f['inside_informative'][0]} of {f['inside_informative'][1]}",
                f"{f['same_final_runs']:.0%} of runs",
            ]
            for name, f in t["folders"].items()
        ],
    )
    for name, why in t["not_compared"].items():
        lines += ["", f"{name}: not compared ({', '.join(why)})."]
    lines += sources_markdown(t.get("sources", {}))
    outside = [r for r in t["rows"] if not (r["a_in_b"] and r["b_in_a"])]
    if outside:
        lines += ["", "Statistics outside the other machine's interval:", ""]
        lines += md_table(
            ["folder", "configuration", "statistic", "a [95 % CI]", "b [95 % CI]"],
            [
                [r["folder"], r["configuration"], r["statistic"], _ci(r["a"]), _ci(r["b"])]
                for r in outside
            ],
        )
    if "verdicts" in t:
        flips = [v for v in t["verdicts"] if v["flip"]]
        raw = [v for v in t["verdicts"] if v["flip_uncorrected"]]
        lines += [
            "",
            f"Verdicts of Figs. 2-5 on both machines (without the studies, which one machine "
            f"ran; Holm over those claims' tests): {len(flips)} of {len(t['verdicts'])} differ"
            + "".join(f"; {v['id']}: {v['a']} (a) vs {v['b']} (b)" for v in flips)
            + f". Uncorrected: {len(raw)} differ"
            + "".join(
                f"; {v['id']}: {v['a_uncorrected']} (a) vs {v['b_uncorrected']} (b)" for v in raw
            )
            + ".",
        ]
    return lines


def _ci(v) -> str:
    return f"{fmt(v[0])} [{fmt(v[1])}, {fmt(v[2])}]"


def source_line(folder: Path) -> str:
    """Where a results folder's arrays come from, as the report's provenance table says
    it (``results.provenance_line`` of ``folder_provenance``)."""
    return results.provenance_line(folder_provenance(*results.load_runs(folder)))


def sources_markdown(sources: dict[str, str]) -> list[str]:
    """The provenance rows of a section's folders (nothing without any)."""
    if not sources:
        return []
    return ["", *md_table(["results", "where they come from"], list(map(list, sources.items())))]


def md_table(header: list[str], rows: list[list]) -> list[str]:
    """A Markdown table (``|`` in cells escaped)."""
    esc = lambda x: str(x).replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
