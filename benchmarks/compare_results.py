"""Did a solver change move the paper-scale statistics? ``python -m
benchmarks.compare_results OLD_ROOT NEW_ROOT [EXPERIMENT ...] [--out FILE.md]``.

For every configuration file both roots hold (``EXP/METHOD__ueN.npz``) and every grid
point, the median over runs of the test error at the final episode and of the per-run
log10-area of the error curve over the whole run (``report.run_log_auc``; errors
below the manifest's rounding floor count as the floor, as in the report), with a
95 % percentile-bootstrap interval (2,000 resamples of the runs, seed 0) for each
root. A statistic "moved" where the new median
lies outside the old interval and the old outside the new. The runs of the two roots
share their seeds but not their trajectories, so this asks whether the change is
larger than the run-to-run spread, not whether the arrays agree.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from jcps.experiment import results
from jcps.paper.report import run_log_auc


def _bootstrap(x: np.ndarray, rng, n: int = 2000) -> tuple[float, float, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (np.nan, np.nan, np.nan)
    idx = rng.integers(0, x.size, (n, x.size))
    meds = np.median(x[idx], axis=1)
    return float(np.median(x)), float(np.quantile(meds, 0.025)), float(np.quantile(meds, 0.975))


def _statistics(arrays, floor: float) -> dict[str, np.ndarray]:
    """[grid, runs] per statistic; errors below the manifest's rounding floor count as
    the floor (as in the report, whose per-run log10-area this is, over the whole run)."""
    err = np.maximum(np.asarray(arrays["test_error"], float), floor)  # [grid, runs, points]
    ep = np.asarray(arrays["episodes"])
    return {
        "final error": err[..., -1],
        "log10 area": np.stack([run_log_auc(e, ep, int(ep[-1]), floor) for e in err]),
    }


def compare(old_root: Path, new_root: Path, experiments: list[str]) -> list[dict]:
    rows = []
    for exp in experiments:
        manifest = results.load_runs(new_root / exp)[0]
        floor = float(manifest["error_floor"])
        grid = [k for k in manifest["config"].get("grid", {}) if k != "update_every"]
        for new_path in sorted((new_root / exp).glob("*__ue*.npz")):
            old_path = old_root / exp / new_path.name
            if not old_path.exists():
                continue
            old, new = results.load_npz(old_path), results.load_npz(new_path)
            if str(old["config_hash"]) == str(new["config_hash"]):
                continue  # the same configuration: not recomputed
            so, sn = _statistics(old, floor), _statistics(new, floor)
            for g in range(np.asarray(new["test_error"]).shape[0]):
                point = ", ".join(f"{k} = {float(new[k][g]):g}" for k in grid if k in new)
                for name in so:
                    rng = np.random.default_rng(0)
                    o, n = _bootstrap(so[name][g], rng), _bootstrap(sn[name][g], rng)
                    moved = not (o[1] <= n[0] <= o[2]) and not (n[1] <= o[0] <= n[2])
                    rows.append(
                        dict(
                            experiment=exp,
                            configuration=new_path.stem,
                            point=point,
                            statistic=name,
                            old=o,
                            new=n,
                            moved=moved,
                        )
                    )
    return rows


def markdown(rows: list[dict]) -> str:
    lines = [
        "| experiment | configuration | grid point | statistic | old median [95 % CI] "
        "| new median [95 % CI] | moved |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        o, n = r["old"], r["new"]
        lines.append(
            f"| {r['experiment']} | {r['configuration']} | {r['point']} | {r['statistic']} "
            f"| {o[0]:.3g} [{o[1]:.3g}, {o[2]:.3g}] | {n[0]:.3g} [{n[1]:.3g}, {n[2]:.3g}] "
            f"| {'**yes**' if r['moved'] else 'no'} |"
        )
    n_moved = sum(r["moved"] for r in rows)
    lines.append("")
    lines.append(f"{n_moved} of {len(rows)} statistics moved beyond both intervals.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.compare_results", description=__doc__
    )
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("experiments", nargs="*")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    exps = args.experiments or sorted(p.parent.name for p in args.new.glob("*/manifest.json"))
    rows = compare(args.old, args.new, exps)
    if not rows:
        print("no recomputed configuration both roots hold", file=sys.stderr)
        return 1
    text = markdown(rows)
    if args.out:
        args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
