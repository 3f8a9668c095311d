"""A summary of any results folder, or of a root of several: ``summary.md`` and
``summary.json`` (``jcps report DIR`` for a folder that is not the paper's;
``python -m jcps.views.summary DIR [--out OUT]``).

Per folder: per configuration (method × context selection × update_every × grid
point), the runs, the final test error's median and quartiles, the area under the
log10 median curve up to the selection episode (``protocol.log_auc``) and the
selection protocol's median at chosen_at with its bootstrap CI (``protocol.select``
through ``protocol.summarise``); each method's pick; and paired tests between
configurations of the folder (they share seeds by construction: run r of every
configuration has the same key): Wilcoxon's signed-rank test, two-sided, on the final
errors, with the median paired difference and Holm's correction over the folder's
tests. Errors below the folder's error floor count as the floor (rounding), as in the
selection. A folder whose sweep is still running is summarised from the files written
so far, and says which are missing. Plain NumPy and SciPy: no JAX.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import scipy.stats

from jcps.experiment import names, protocol, results
from jcps.views import Folder, FolderError, configurations, describe, label, missing_note, read

ALPHA = 0.05
MIN_PAIRS = 6  # below: the two-sided exact signed-rank test cannot reach p < 0.05


def folders(root: str | Path) -> list[Path]:
    """``root`` itself where it is a results folder, else every results folder below it.
    Raises FolderError where there is none."""
    root = Path(root)
    if (root / "manifest.json").is_file():
        return [root]
    found = sorted(p.parent for p in root.rglob("manifest.json")) if root.is_dir() else []
    if not found:
        what = "does not exist" if not root.exists() else "holds no manifest.json"
        raise FolderError(
            f"{root} {what}: neither a results folder nor a root of several (python -m "
            "jcps.sweep X.toml --out DIR writes DIR/manifest.json)"
        )
    return found


def configuration_rows(view: Folder) -> tuple[list[dict], dict[str, np.ndarray]]:
    """The summary's rows (``protocol.summarise`` plus names and labels) and each
    row's final errors [R], clipped at the floor, by the row's ``id``."""
    picked = protocol.summarise(view.manifest, view.runs)  # its rows in config_rows' order
    rows, finals = [], {}
    for (row, arrays, g), stats in zip(configurations(view), picked, strict=True):
        method, chosen = names.split(row["method"])
        name = label(view, row)
        rows.append(
            {
                "id": name,
                "configuration": row["method"],
                "method": method,
                "selection": chosen,
                "update_every": row["update_every"],
                "grid": {k: row[k] for k in view.traced},
            }
            | {k: stats[k] for k in SUMMARY_KEYS}
        )
        finals[name] = np.maximum(np.asarray(arrays["test_error"][g, :, -1], float), view.floor)
    return rows, finals


SUMMARY_KEYS = (
    "n_runs",
    "final_episode",
    "final_q25",
    "final_median",
    "final_q75",
    "log_auc",
    "chosen_at",
    "chosen_median",
    "chosen_ci_low",
    "chosen_ci_high",
    "tied",
    "best",
)


def candidate_pairs(rows: list[dict]) -> dict[tuple[str, str], list[str]]:
    """Which configurations to compare, and why: the picks of every two methods
    ("best"); every two methods at the same update_every and grid point ("cell");
    every configuration against its method's pick ("vs pick")."""
    pairs: dict[tuple[str, str], list[str]] = {}

    def add(a: dict, b: dict, why: str) -> None:
        if a["id"] != b["id"]:
            pairs.setdefault((a["id"], b["id"]), []).append(why)

    picks = [r for r in rows if r["best"]]
    for i, a in enumerate(picks):
        for b in picks[i + 1 :]:
            add(a, b, "best")
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        cells.setdefault((r["update_every"], tuple(sorted(r["grid"].items()))), []).append(r)
    for cell in cells.values():
        for i, a in enumerate(cell):
            for b in cell[i + 1 :]:
                add(a, b, "cell")
    for pick in picks:
        for r in rows:
            if r["configuration"] == pick["configuration"] and not r["best"]:
                add(pick, r, "vs pick")
    return pairs


def paired_test(x: np.ndarray, y: np.ndarray) -> dict:
    """Wilcoxon's signed-rank test of x against y on the pairs where both are finite:
    n, the median of x − y, p (1.0 where every pair is equal; None without pairs)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.shape != y.shape:
        return {"n": 0, "median_diff": None, "p_value": None, "note": "unequal runs: not paired"}
    ok = np.isfinite(x) & np.isfinite(y)
    d = x[ok] - y[ok]
    out = {"n": int(ok.sum()), "median_diff": float(np.median(d)) if d.size else None}
    if not d.size:
        out |= {"p_value": None, "note": "no finite pairs"}
    elif not np.any(d != 0):
        out |= {"p_value": 1.0, "note": "every pair equal"}
    else:
        out |= {"p_value": float(scipy.stats.wilcoxon(x[ok], y[ok]).pvalue), "note": ""}
    if 0 < out["n"] < MIN_PAIRS:
        out["note"] = "; ".join(
            filter(None, [out["note"], f"{out['n']} pairs: p < {ALPHA} is out of reach"])
        )
    return out


def holm(p: list[float | None]) -> list[float | None]:
    """Holm's step-down adjusted p values (None stays None)."""
    idx = [i for i, v in enumerate(p) if v is not None]
    order = sorted(idx, key=lambda i: p[i])
    out: list[float | None] = [None] * len(p)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(order) - rank) * p[i]))
        out[i] = running
    return out


def comparisons(rows: list[dict], finals: dict[str, np.ndarray]) -> list[dict]:
    """The paired tests of ``candidate_pairs``, each with its verdict at ALPHA
    (Holm-adjusted over the folder's tests)."""
    out = []
    for (a, b), why in candidate_pairs(rows).items():
        t = paired_test(finals[a], finals[b])
        out.append({"a": a, "b": b, "why": ", ".join(why)} | t)
    for row, p in zip(out, holm([r["p_value"] for r in out]), strict=True):
        row["p_holm"] = p
        if p is None or p >= ALPHA or not row["median_diff"]:
            row["result"] = "no detectable difference"
        else:
            row["result"] = f"{row['a'] if row['median_diff'] < 0 else row['b']} lower"
    return out


def folder_summary(path: Path, root: Path) -> dict:
    """One folder's summary as plain data."""
    view = read(path)
    rows, finals = configuration_rows(view)
    return {
        "folder": str(path.relative_to(root)) if path != root else ".",
        "name": view.config["name"],
        "env": view.config["env"],
        "describe": describe(view),
        "provenance": provenance(view),
        "chosen_at": view.config["chosen_at"],
        "error_floor": view.floor,
        "missing": view.missing,
        "missing_note": missing_note(view),
        "configurations": rows,
        "best": {r["configuration"]: r["id"] for r in rows if r["best"]},
        "comparisons": comparisons(rows, finals),
    }


def provenance(view: Folder) -> str:
    """Where the arrays come from: dtype, devices, versions, solvers, commit, and where
    the folder's files were written (``results.provenance``; not its "paper scale",
    which means nothing for a folder of one's own)."""
    p = results.provenance(view.manifest)
    parts = [str(p["dtype"]), ", ".join(p["devices"]) or "no configuration yet"]
    parts += [", ".join(f"{k} {v}" for k, v in p["versions"].items())]
    parts += ["solvers " + "; ".join(p["solvers"]), results.code_note(p.get("solver_code"))]
    parts += [results.commit_note(p), results.written_note(p) or ""]
    if p["stale"]:
        parts.append(f"STALE (older solvers): {', '.join(p['stale'])}")
    return "; ".join(x for x in parts if x)


def build(root: str | Path) -> dict:
    """The summary of ``root`` (a results folder, or a root of several)."""
    root = Path(root)
    return {"root": str(root), "folders": [folder_summary(f, root) for f in folders(root)]}


def _g(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def _folder_markdown(f: dict) -> list[str]:
    lines = [f"## {f['name']} (`{f['folder']}`)", "", f["describe"], ""]
    if f["provenance"]:
        lines += [f"Provenance: {f['provenance']}", ""]
    if f["missing_note"]:
        lines += [f"**{f['missing_note'][0].upper()}{f['missing_note'][1:]}**", ""]
    if not f["configurations"]:
        return [*lines, "No configuration file written yet.", ""]
    lines += [
        "| configuration | runs | final error median [IQR] | log AUC | "
        f"median at {f['chosen_at']:,} [95 % CI] | tied | pick |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in f["configurations"]:
        lines.append(
            f"| {r['id']} | {r['n_runs']} | {_g(r['final_median'])} "
            f"[{_g(r['final_q25'])}, {_g(r['final_q75'])}] | {_g(r['log_auc'])} | "
            f"{_g(r['chosen_median'])} [{_g(r['chosen_ci_low'])}, {_g(r['chosen_ci_high'])}] "
            f"| {'yes' if r['tied'] else ''} | {'**best**' if r['best'] else ''} |"
        )
    lines += ["", "Best configuration per method (selection protocol):", ""]
    lines += [f"- {names.label(m)}: {name}" for m, name in f["best"].items()]
    lines += [""]
    if f["comparisons"]:
        lines += [
            "Paired comparisons of the final errors (shared seeds; Wilcoxon signed-rank, "
            "two-sided; Holm over this folder's tests):",
            "",
            "| a | b | why | pairs | median a − b | p | p (Holm) | result | note |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for c in f["comparisons"]:
            lines.append(
                f"| {c['a']} | {c['b']} | {c['why']} | {c['n']} | {_g(c['median_diff'])} | "
                f"{_g(c['p_value'])} | {_g(c['p_holm'])} | {c['result']} | {c['note']} |"
            )
        lines.append("")
    return lines


def markdown(summary: dict) -> str:
    lines = [
        f"# Results summary: `{summary['root']}`",
        "",
        "Per configuration: final test error (median and quartiles over runs, errors "
        "below the folder's error floor counted as the floor); log AUC: the mean log10 "
        "median test error up to the selection episode (lower: lower errors sooner); "
        "the selection protocol's median there with its bootstrap CI, the configurations "
        "tied with the best, and each method's pick (tied ones: the smallest log AUC).",
        "",
    ]
    for f in summary["folders"]:
        lines += _folder_markdown(f)
    return "\n".join(lines)


def write(root: str | Path, out: str | Path | None = None) -> tuple[Path, Path]:
    """Write ``summary.md`` and ``summary.json`` into ``out`` (default: ``root``)."""
    summary = build(root)
    out = Path(out) if out is not None else Path(root)
    results.save_json(out / "summary.json", _finite(summary))
    results.atomic_write_bytes(out / "summary.md", markdown(summary).encode())
    return out / "summary.md", out / "summary.json"


def _finite(x):
    """NaN and infinities as null: the JSON stays strict JSON."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float | np.floating) and not math.isfinite(x):
        return None
    return x.item() if isinstance(x, np.generic) else x


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m jcps.views.summary",
        description="Summarise a results folder of python -m jcps.sweep, or a root of "
        "several: per configuration the final error, log AUC and the selection protocol's "
        "pick; paired Wilcoxon tests between configurations (summary.md, summary.json).",
    )
    parser.add_argument("folder", help="a results folder, or a folder of several")
    parser.add_argument("--out", help="where to write summary.md and summary.json (default DIR)")
    args = parser.parse_args(argv)
    try:
        md, js = write(args.folder, args.out)
    except FolderError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {md} and {js}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
