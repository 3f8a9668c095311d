"""Run every experiment of the paper and draw every figure: ``python -m jcps.reproduce``.

``--profile quick`` is sized for a 2-core CPU (fewer runs and episodes; every
figure says so); ``--profile paper`` is the paper's scale, for a GPU. Finished
configurations are skipped (``--resume`` semantics), so an interrupted
reproduction continues where it stopped. Every experiment's compilations are
submitted at the start, to one pool of threads, and run while earlier experiments
run. The run ends with the reproduction report (``jcps.paper.report``): ``RESULTS/report.md``
and ``report.json``. ``--studies`` also runs the studies of ``experiments/studies``
(the experiments behind the report's explanations) into ``RESULTS/studies``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

from jcps.experiment import config, provenance, results, sweep
from jcps.paper import figures, illustrations, report

EXPERIMENTS = ("rastrigin", "catapult", "arm", "catapult_active")
ROOT = Path(__file__).resolve().parents[2]


class _FigureJobs:
    """``figures.FIGURES`` entries drawn in worker processes once their folders are final."""

    def __init__(self, root: Path, running: set[str], compute: dict | None = None):
        """``compute``: folder → (fn, args); ``fn(*args)`` writes the folder in a
        worker, and the figures that read it wait for that job."""
        compute = compute or {}
        self.root, self.running, self.done = root, running | set(compute), set()
        context = multiprocessing.get_context("spawn")  # no fork of a process running XLA
        self.pool = ProcessPoolExecutor(max_workers=2, mp_context=context)
        self.jobs: dict[int, object] = {}
        self.computing = {f: self.pool.submit(fn, *args) for f, (fn, args) in compute.items()}
        self._submit_ready()

    def _submit_ready(self) -> None:
        for folder, job in self.computing.items():
            # A failed job is raised by ``wait``, after every experiment has run: its
            # figures wait for it, nothing else does.
            if job.done() and job.exception() is None:
                self.done.add(folder)
        for i in range(len(figures.FIGURES)):
            waiting = figures.entry_folders(i) & (self.running - self.done)
            if i not in self.jobs and not waiting:
                self.jobs[i] = self.pool.submit(
                    figures.draw_entry, self.root, self.root / "figures", i
                )

    def finished(self, folder: str) -> None:
        self.done.add(folder)
        self._submit_ready()

    def submit(self, fn, *args):
        """Another job for the worker processes (a part of the report)."""
        return self.pool.submit(fn, *args)

    def cancel(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)

    def wait(self) -> list[Path]:
        try:
            for job in self.computing.values():
                job.result()  # its error, if any, here
            self.done |= self.running
            self._submit_ready()
            return [p for i in sorted(self.jobs) for p in self.jobs[i].result()]
        finally:
            self.pool.shutdown()


class _ReportParts:
    """``report.PARTS`` computed in ``_FigureJobs``' worker processes, each once its
    folder is final (at once where this invocation does not run it)."""

    def __init__(self, drawing: _FigureJobs, root: Path, running: set[str], enabled: bool):
        self.drawing, self.root, self.running = drawing, root, set(running)
        self.todo = {part: folder for part, (folder, _) in report.PARTS.items()} if enabled else {}
        self.jobs: dict[str, object] = {}
        self.finished(None)

    def finished(self, folder: str | None) -> None:
        self.running.discard(folder)
        for part, read in list(self.todo.items()):
            if read not in self.running:
                self.jobs[part] = self.drawing.submit(report.parts, self.root, (part,))
                del self.todo[part]

    def results(self) -> dict:
        """{part: claims} of the jobs that succeeded. A failed part is left to
        ``report.build``, which computes it again (and raises its error there), with a
        warning that says why: a silent fallback once hid claims that could not be
        pickled, and with them the whole gain."""
        out = {}
        for part, job in self.jobs.items():
            try:
                out |= job.result()
            except Exception as err:  # computed again by report.build
                warnings.warn(
                    f"the report's part {part!r} failed in a worker process "
                    f"({type(err).__name__}: {err}); the report computes it again",
                    stacklevel=2,
                )
        return out


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m jcps.reproduce", description=__doc__)
    parser.add_argument("--profile", default="quick", help="quick (CPU) or paper (GPU)")
    parser.add_argument(
        "--results",
        default=None,
        help="results root (default build/PROFILE: the committed results/ are never written)",
    )
    parser.add_argument("--experiments", default=str(ROOT / "experiments"))
    parser.add_argument("--only", nargs="*", default=list(EXPERIMENTS), help="a subset")
    parser.add_argument(
        "--studies", action="store_true", help="also run experiments/studies/*.toml"
    )
    parser.add_argument(
        "--pubsve-impl", choices=("xla", "pallas"), help="as python -m jcps.sweep's"
    )
    return parser


def _experiments(args, root: Path) -> tuple[list, list[Path]]:
    """The experiments of the command line and their results folders (ConfigError
    for the first file that does not parse)."""
    exps, outs = [], []
    for name in args.only:
        exps.append(config.load(Path(args.experiments) / f"{name}.toml", profile=args.profile))
        outs.append(root / exps[-1].name)
    if args.studies:
        for path in sorted((Path(args.experiments) / "studies").glob("*.toml")):
            exps.append(config.load(path, profile=args.profile))
            outs.append(root / "studies" / exps[-1].name)
    if args.pubsve_impl:
        exps = [e.with_algorithm(pubsve_impl=args.pubsve_impl) for e in exps]
    return exps, outs


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    root = Path(args.results or f"build/{args.profile}")
    if not Path(args.experiments).is_dir():
        print(
            f"error: no experiments folder {args.experiments}: the paper's experiment files "
            "are the repository's experiments/*.toml (an installed package has none); run "
            "from a checkout of jcps or pass --experiments DIR",
            file=sys.stderr,
        )
        return 2
    try:  # validate every file before running any
        exps, outs = _experiments(args, root)
    except config.ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    # Every experiment's compilations go to one pool up front, so that later
    # experiments compile while earlier ones run (results do not depend on it).
    n_configs = sum(len(e.methods) * len(e.update_every) for e in exps)
    pool = ThreadPoolExecutor(max_workers=sweep.compile_workers(n_configs))
    # The longest compilations first (the arm's MJX programs: 46-53 s each in worker
    # processes on an H200 host, the others 11-23 s), so that they overlap the other
    # experiments' compilations and runs; the experiments still run and report in
    # their order.
    started = {}
    for i in sorted(range(len(exps)), key=lambda i: exps[i].env != "arm"):
        started[i] = sweep.start_experiment(exps[i], outs[i], resume=True, pool=pool)
    finishers = [started[i] for i in range(len(exps))]
    # Figures are drawn in worker processes as soon as the results they read are
    # final, while later experiments run (matplotlib holds the GIL; processes do not).
    # Fig. 1's toy fits are computed there too, on the CPU: in this process they
    # shared the GIL with the compile threads' tracing (likely the bulk of the 87 s
    # of set-up measured on an H100; docs/decisions.md, "GPU costs").
    running = {str(out.relative_to(root)) for out in outs}
    if "arm" not in running and (root / "arm" / "manifest.json").exists():
        illustrations.write_arm_throws(root / "arm")  # stored results, none run now
    toy = (illustrations.write_on_cpu, (root / "pubsve_toy",))
    drawing = _FigureJobs(root, running, compute={"pubsve_toy": toy})
    timing = {"set_up_s": time.perf_counter() - t0, "experiments_s": {}}
    # The report's parts that read one folder each, computed in the worker processes
    # once that folder is final, while later experiments run; not where studies run
    # now (the parts read them too).
    parts = _ReportParts(drawing, root, running, enabled=not args.studies)
    try:
        for exp, finish, out in zip(exps, finishers, outs, strict=True):
            t = time.perf_counter()
            finish()
            timing["experiments_s"][exp.name] = time.perf_counter() - t
            print(f"{exp.name}: {timing['experiments_s'][exp.name]:.1f} s", file=sys.stderr)
            if out == root / "arm":  # Fig. 4(a)'s learned throws
                illustrations.write_arm_throws(out)
            drawing.finished(str(out.relative_to(root)))
            parts.finished(str(out.relative_to(root)))
    except BaseException:
        drawing.cancel()
        raise
    finally:  # after a failure, drop the compilations not yet started
        pool.shutdown(wait=False, cancel_futures=True)
    t = time.perf_counter()
    precomputed = parts.results()
    made = drawing.wait()
    timing["figures_s"] = time.perf_counter() - t  # what was left after the last experiment
    print(f"total {time.perf_counter() - t0:.1f} s; figures:", *made, sep="\n  ")
    t = time.perf_counter()
    md, _ = report.write(root, precomputed=precomputed)
    timing["report_s"] = time.perf_counter() - t
    timing["wall_s"] = time.perf_counter() - t0
    # What this invocation took, for benchmarks.table (finished configurations that
    # --resume skipped cost nothing here: the manifests say which ran), and on which
    # code and machine.
    timing["provenance"] = provenance.run_record()
    results.save_json(root / "reproduce_timing.json", timing)
    print(f"report: {md}; wall {timing['wall_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
