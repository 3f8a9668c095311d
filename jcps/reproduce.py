"""Run every experiment of the paper and draw every figure: ``python -m jcps.reproduce``.

``--profile quick`` is sized for a 2-core CPU (fewer runs and episodes; every
figure says so); ``--profile paper`` is the paper's scale, for a GPU. Finished
configurations are skipped (``--resume`` semantics), so an interrupted
reproduction continues where it stopped.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from jcps import config, figures, illustrations, sweep

EXPERIMENTS = ("rastrigin", "catapult", "arm", "catapult_active")
ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jcps.reproduce", description=__doc__)
    parser.add_argument("--profile", default="quick", help="quick (CPU) or paper (GPU)")
    parser.add_argument("--results", default=None, help="results root (default results/PROFILE)")
    parser.add_argument("--experiments", default=str(ROOT / "experiments"))
    parser.add_argument("--only", nargs="*", default=list(EXPERIMENTS), help="a subset")
    args = parser.parse_args(argv)
    root = Path(args.results or f"results/{args.profile}")
    exps = []
    try:  # validate every file before running any
        for name in args.only:
            exps.append(config.load(Path(args.experiments) / f"{name}.toml", profile=args.profile))
    except config.ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    illustrations.write(root / "pubsve_toy")
    for exp in exps:
        t = time.perf_counter()
        sweep.run_experiment(exp, root / exp.name, resume=True)
        print(f"{exp.name}: {time.perf_counter() - t:.1f} s", file=sys.stderr)
    made = figures.draw_all(root, root / "figures")
    print(f"total {time.perf_counter() - t0:.1f} s; figures:", *made, sep="\n  ")
    return 0


if __name__ == "__main__":
    sys.exit(main())
