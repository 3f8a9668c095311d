"""The ``jcps`` command: ``jcps sweep …``, ``jcps figures …``, ``jcps report …``,
``jcps reproduce …``, ``jcps bench …``, ``jcps numerics …``.

Each sub-command is the ``python -m`` tool of the same name (``jcps sweep X.toml`` is
``python -m jcps.sweep X.toml``), with the same options and ``--help``. ``bench`` and
``numerics`` run ``benchmarks/`` and so need a repository checkout.
"""

from __future__ import annotations

import importlib
import sys

# name -> (module, one line for ``jcps --help``)
COMMANDS = {
    "sweep": ("jcps.sweep", "grid sweeps of one experiment file (TOML), resumable"),
    "figures": ("jcps.figures", "the paper's figures from stored results"),
    "report": (
        "jcps.paper.report",
        "the reproduction report: every claim tested on stored results",
    ),
    "reproduce": ("jcps.reproduce", "every experiment, figure and the report of one profile"),
    "initial-throw": ("jcps.envs.initial_throw", "the arm's initial throw (plain REPS)"),
    "bench": ("benchmarks.run", "jcps against the NumPy reference loop (repository checkout)"),
    "numerics": ("benchmarks.numerics", "solver accuracy at the runner's budgets (checkout)"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [
        "usage: jcps COMMAND [options]   (jcps COMMAND --help for a command's options)",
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
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"jcps: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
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


if __name__ == "__main__":
    sys.exit(main())
