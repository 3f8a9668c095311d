"""Run every experiment of the paper and draw every figure: ``python -m jcps.reproduce``.

``--profile quick`` is sized for a 2-core CPU (fewer runs and episodes; every
figure says so); ``--profile paper`` is the paper's scale, for a GPU. Finished
configurations are skipped (``--resume`` semantics), so an interrupted
reproduction continues where it stopped. Every experiment's compilations are
submitted at the start, to one pool of threads, and run while earlier experiments
run.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ThreadPoolExecutor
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
    # Every experiment's compilations go to one pool up front, so that later
    # experiments compile while earlier ones run (results do not depend on it).
    n_configs = sum(len(e.methods) * len(e.update_every) for e in exps)
    pool = ThreadPoolExecutor(max_workers=sweep.compile_workers(n_configs))
    finishers = [sweep.start_experiment(e, root / e.name, resume=True, pool=pool) for e in exps]
    illustrations.write(root / "pubsve_toy")
    try:
        for exp, finish in zip(exps, finishers, strict=True):
            t = time.perf_counter()
            finish()
            print(f"{exp.name}: {time.perf_counter() - t:.1f} s", file=sys.stderr)
    finally:  # after a failure, drop the compilations not yet started
        pool.shutdown(wait=False, cancel_futures=True)
    made = figures.draw_all(root, root / "figures")
    print(f"total {time.perf_counter() - t0:.1f} s; figures:", *made, sep="\n  ")
    return 0


if __name__ == "__main__":
    sys.exit(main())
