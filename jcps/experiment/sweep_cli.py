"""The sweep command's arguments (``jcps sweep --help``), apart from the sweep so that
the help answers without importing JAX."""

from __future__ import annotations

import argparse

# The tables ``--set SECTION.KEY=VALUE`` may name.
SET_SECTIONS = ("experiment", "env", "features", "algorithm", "hyper", "grid")

SET_HELP = (
    "override a key of the experiment file (repeatable), after --profile: KEY is an "
    "[experiment] key (n_runs=4, seed=3) or SECTION.KEY with SECTION one of "
    f"{', '.join(SET_SECTIONS)} (hyper.epsilon=0.5, grid.epsilon=[0.5,1.0], "
    "algorithm.pubsve_capacity=128, env.n_test=11); VALUE is a TOML literal (4, 0.5, "
    '[1, 2], true, "text"), else taken as text (dtype=float64). A set [algorithm] or '
    "[grid] key replaces the profile's; hyper.KEY also drops KEY's [grid] axis"
)


def parser() -> argparse.ArgumentParser:
    out = argparse.ArgumentParser(
        prog="jcps sweep",
        description="Run the grid search of an experiment file (vmapped over seeds and "
        "traced hyperparameters, one compilation per shape) and write a results folder. "
        "Every key and size is checked first (the planned memory against this "
        "machine's: JCPS_MEMORY_BYTES sets another budget); errors print one "
        "'error:' line and exit 2.",
    )
    out.add_argument("experiment", help="the experiment's TOML file")
    out.add_argument("--profile", help="a [profile.X] table of the file (quick, paper, ...)")
    out.add_argument("--runs", type=int, help="override [experiment] n_runs")
    out.add_argument("--episodes", type=int, help="override [experiment] n_episodes")
    out.add_argument("--chosen-at", type=int, help="override [experiment] chosen_at")
    out.add_argument(
        "--seed", type=int, help="override [experiment] seed (0 ... 2**32 - 1: the runs' keys)"
    )
    out.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", dest="sets", help=SET_HELP
    )
    out.add_argument("--out", help="results folder (default results/<name>)")
    out.add_argument("--resume", action="store_true", help="skip finished configurations")
    out.add_argument(
        "--verify",
        action="store_true",
        help="run nothing: mark each configuration of --out as matching the current "
        "solvers (its config_hash) or stale, in its manifest",
    )
    out.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    out.add_argument(
        "--no-live",
        dest="live",
        action="store_false",
        help="do not stream: by default every update's test error and reward (quartiles "
        "per grid point) are appended to OUT/live.jsonl while the runs compute, with a "
        "bar per update, and jcps plot OUT draws the configurations in flight from it "
        "(the arrays are the same either way)",
    )
    out.add_argument(
        "--pubsve-impl",
        choices=("xla", "pallas"),
        help="PUBSVE's SOR implementation (default: the Pallas kernel on GPUs, the XLA "
        "loop elsewhere); recorded in the manifest and the configuration hash",
    )
    out.add_argument(
        "--distributed",
        action="store_true",
        help="initialise jax.distributed: shard the runs over the devices of several "
        "processes/hosts (under Slurm or Open MPI the arguments below are detected)",
    )
    out.add_argument("--coordinator", help="host:port of process 0 (with --distributed)")
    out.add_argument("--num-processes", type=int, help="processes in all (with --distributed)")
    out.add_argument("--process-id", type=int, help="this process's index (with --distributed)")
    return out
