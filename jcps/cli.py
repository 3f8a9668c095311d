"""The ``jcps`` command (also ``python -m jcps``): ``jcps sweep …``, ``jcps plot …``,
``jcps figures …``, ``jcps report …``, ``jcps reproduce …``, ``jcps bench …``,
``jcps numerics …``; ``jcps --version``.

Each sub-command is the ``python -m`` tool of the same name (``jcps sweep X.toml`` is
``python -m jcps.sweep X.toml``), with the same options and ``--help``. ``bench`` and
``numerics`` run ``benchmarks/`` and so need a repository checkout. ``report`` reads
what its folder holds: a results root of the paper gets the paper's report
(``python -m jcps.report``), any other results folder, or a root of several, a summary
(``jcps.views.summary``).

A command's module is imported when the command runs, so ``jcps --help``,
``jcps --version`` and the ``--help`` of ``plot``, ``report`` and ``figures`` import no
JAX. ``sweep``, ``reproduce``, ``initial-throw``, ``bench`` and ``numerics`` import it
with their modules, before their parsers exist (``jcps.experiment.sweep`` imports
``config``, which imports the runner), so their ``--help`` does too.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import jcps

# name -> (module, one line for ``jcps --help``); None: handled in this module
COMMANDS = {
    "sweep": ("jcps.sweep", "grid sweeps of one experiment file (TOML), resumable"),
    "plot": ("jcps.views.plot", "learning curves of any results folder (PNG, PDF)"),
    "figures": ("jcps.figures", "the paper's figures from stored results"),
    "report": (  # dispatched here (``report``): the paper's report or jcps.views.summary
        None,
        "the paper's report on a paper results root, else a summary of any results folder",
    ),
    "reproduce": ("jcps.reproduce", "every experiment, figure and the report of one profile"),
    "initial-throw": ("jcps.envs.initial_throw", "the arm's initial throw (plain REPS)"),
    "bench": ("benchmarks.run", "jcps against the NumPy reference loop (repository checkout)"),
    "numerics": ("benchmarks.numerics", "solver accuracy at the runner's budgets (checkout)"),
}


# The paper's experiment folders (``jcps.paper.reproduce.EXPERIMENTS``, which imports
# JAX): a root holding one of them is the paper's, and ``jcps report`` runs its report.
PAPER_FOLDERS = ("rastrigin", "catapult", "arm", "catapult_active")


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [
        "usage: jcps COMMAND [options]   (jcps COMMAND --help for a command's options)",
        "       jcps --version",
        "",
        "commands:",
    ]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if argv[0] in ("-V", "--version"):
        print(f"jcps {jcps.__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"jcps: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    if name == "report":
        return report(rest)
    if name == "sweep" and any(a in ("-h", "--help") for a in rest):  # without JAX
        importlib.import_module("jcps.experiment.sweep_cli").parser().parse_args(rest)
    module_name = COMMANDS[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if module_name.startswith("benchmarks") and err.name in ("benchmarks", module_name):
            print(
                f"jcps {name}: needs the repository's benchmarks/ folder; run it from a "
                "checkout of jcps (python -m " + module_name + ")",
                file=sys.stderr,
            )
            return 2
        raise
    return int(module.main(rest) or 0)


def is_paper_root(folder: Path) -> bool:
    """Whether ``folder`` holds one of the paper's experiment folders (with its
    manifest), as ``jcps.paper.report`` reads them."""
    return any((Path(folder) / name / "manifest.json").is_file() for name in PAPER_FOLDERS)


def report(argv: list[str]) -> int:
    """``jcps report DIR``: the paper's report on a paper results root, else a summary."""
    parser = argparse.ArgumentParser(
        prog="jcps report",
        description="On a results root of the paper (it holds "
        + ", ".join(f"{n}/" for n in PAPER_FOLDERS[:-1])
        + f" or {PAPER_FOLDERS[-1]}/ with a manifest): the reproduction report, every "
        "claim tested (report.md, report.json; python -m jcps.report). On any other "
        "results folder, or a root of several: a summary per configuration with the "
        "selection protocol's picks and paired tests (summary.md, summary.json; python "
        "-m jcps.views.summary).",
    )
    parser.add_argument("folder", help="a results root of the paper, or any results folder(s)")
    parser.add_argument("--studies", help="the paper's studies folder (default DIR/studies)")
    parser.add_argument("--out", help="the summary's folder (default DIR); not for the paper's")
    parser.add_argument(
        "--summary", action="store_true", help="the summary, also on a root of the paper"
    )
    args = parser.parse_args(argv)
    folder = Path(args.folder)
    if is_paper_root(folder) and not args.summary:
        if args.out:
            print(
                f"error: --out is for the summary; the paper's report is written into "
                f"{folder} (--summary for the summary of a paper root)",
                file=sys.stderr,
            )
            return 2
        paper = importlib.import_module("jcps.report")
        return int(
            paper.main([str(folder)] + (["--studies", args.studies] if args.studies else [])) or 0
        )
    if args.studies:
        print(
            f"error: --studies is for the paper's report, and {folder} is no root of the "
            f"paper (it holds none of {', '.join(PAPER_FOLDERS)} with a manifest)",
            file=sys.stderr,
        )
        return 2
    summary = importlib.import_module("jcps.views.summary")
    return int(summary.main([str(folder)] + (["--out", args.out] if args.out else [])) or 0)


if __name__ == "__main__":
    sys.exit(main())
