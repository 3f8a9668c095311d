"""``jcps plot DIR [--metric M] [--out FILE]``: the learning curves of any results folder.

Left, a metric (default the test error) against episodes: the median over runs and
the band between the quartiles, one curve per configuration (method × context
selection × update_every × grid point); right, where the files hold them, the final
policies' errors per test context (median and quartiles). A folder whose sweep is
still running is drawn from the files written so far; the title and the command say
which are missing. Test errors are clipped at the folder's error floor (below it they
are rounding, as in the selection protocol), so they have a log scale; another metric
has one where all its values are positive. Plain NumPy and Matplotlib: no JAX.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from jcps.experiment import live, protocol, results
from jcps.views import (
    Folder,
    FolderError,
    configurations,
    describe,
    label,
    metrics,
    missing_note,
    read,
)

CLIPPED = {"test_error", "final_context_errors"}  # errors: clipped at the error floor


class Curve:
    """One configuration's band: x, and the quartiles of its values over runs."""

    def __init__(self, row: dict, name: str, x: np.ndarray, values: np.ndarray):
        self.row, self.label, self.x = row, name, np.asarray(x)
        with np.errstate(invalid="ignore"):  # a run's inf gives an inf quartile, not noise
            self.q25, self.median, self.q75 = np.percentile(values, [25, 50, 75], axis=0)

    @classmethod
    def from_quartiles(cls, row: dict, name: str, x, q25, median, q75) -> Curve:
        band = cls(row, name, x, np.stack([q25, median, q75]))
        band.q25, band.median, band.q75 = (np.asarray(q, float) for q in (q25, median, q75))
        return band


def curves(view: Folder, metric: str = "test_error", best: bool = False) -> list[Curve]:
    """Per configuration (``best``: only each method's pick by the selection protocol):
    ``metric`` against episodes (per-update metrics at the episode their update ends
    at). Raises FolderError naming an unknown metric."""
    known = metrics(view)
    if metric not in known:
        raise FolderError(f"no metric {metric!r} in {view.path}; its metrics: {', '.join(known)}")
    picks = _picks(view) if best else None
    out = []
    for row, arrays, g in configurations(view):
        if metric not in arrays or (picks is not None and _key(row) not in picks):
            continue  # a file without the metric (written by older code), or no pick
        values = np.asarray(arrays[metric][g], float)
        ep = np.asarray(arrays["episodes"])
        ep = ep[1:] if values.shape[1] == len(ep) - 1 else ep
        out.append(Curve(row, label(view, row), ep, _clip(view, metric, values)))
    return out


def live_curves(view: Folder, metric: str = "test_error") -> list[Curve]:
    """The configurations still computing in a streaming sweep (their files are
    missing): the test error's quartiles over the chunk of runs in flight, from the
    folder's ``live.jsonl`` (``jcps.experiment.live``); [] for other metrics."""
    if metric != "test_error" or not view.missing:
        return []
    missing, out = set(view.missing), []
    for (config, _), c in sorted(live.latest(live.read(view.path)).items()):
        if config not in missing:
            continue
        rec = c["record"]
        row = {"method": rec["method"], "update_every": rec["update_every"], **rec["point"]}
        name = f"{label(view, row)} (running: {c['runs']} runs)"
        q = [_clip(view, metric, c[k]) for k in ("q25", "median", "q75")]
        out.append(Curve.from_quartiles(row, name, c["episodes"], *q))
    return out


def context_curves(view: Folder, best: bool = False) -> tuple[list[Curve], str]:
    """Per configuration: the final errors per test context, and the x axis' name
    (the context for 1-D contexts, else the test context's index)."""
    picks = _picks(view) if best else None
    found = [
        (r, a, g)
        for r, a, g in configurations(view)
        if "final_context_errors" in a and (picks is None or _key(r) in picks)
    ]
    if not found:
        return [], ""
    x, xlabel = None, "test context (index)"
    if (view.path / "test_contexts.npz").exists():
        s = results.load_npz(view.path / "test_contexts.npz")["s"]
        if s.ndim == 2 and s.shape[1] == 1:
            x, xlabel = s[:, 0], "test context s"
    out = []
    for row, arrays, g in found:
        values = np.asarray(arrays["final_context_errors"][g], float)
        xs = x if x is not None and len(x) == values.shape[1] else np.arange(values.shape[1])
        out.append(Curve(row, label(view, row), xs, _clip(view, "final_context_errors", values)))
    return out, xlabel


def _key(row: dict) -> tuple:
    return tuple(sorted(row.items()))


def _picks(view: Folder) -> set[tuple]:
    """The configurations ``protocol.summarise`` picks, one per method (the selection
    protocol on the test error at chosen_at), as keys of ``config_rows``' rows."""
    rows = protocol.summarise(view.manifest, view.runs)
    keys = ["method", "update_every", *view.traced]
    return {_key({k: r[k] for k in keys}) for r in rows if r["best"]}


def _clip(view: Folder, metric: str, values: np.ndarray) -> np.ndarray:
    return np.maximum(values, view.floor) if metric in CLIPPED else values


def log_scale(bands: list[Curve]) -> bool:
    """A log axis where every finite value drawn is positive."""
    v = np.concatenate([np.r_[c.q25, c.median, c.q75] for c in bands] or [np.zeros(0)])
    v = v[np.isfinite(v)]
    return v.size > 0 and bool(np.all(v > 0))


def _panel(ax, bands: list[Curve], colors, xlabel: str, ylabel: str) -> None:
    for c, color in zip(bands, colors, strict=True):
        style = "--" if "(running" in c.label else "-"  # live.jsonl: still computing
        ax.plot(c.x, c.median, style, color=color, lw=1.2, label=c.label)
        ax.fill_between(c.x, c.q25, c.q75, color=color, alpha=0.2, lw=0)
    if log_scale(bands):
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, lw=0.4)


SHADES = ("Blues", "Oranges", "Greens", "Purples", "Reds", "Greys", "YlOrBr", "PuRd")


def _colors(bands: list[Curve]) -> list:
    """A hue per configuration name (method + selection), shades of it for its grid
    points: a method's curves read as one family."""
    groups = list(dict.fromkeys(c.row["method"] for c in bands))
    colors = []
    for c in bands:
        i = groups.index(c.row["method"])
        mine = [b for b in bands if b.row["method"] == c.row["method"]]
        if len(mine) == 1:
            colors.append(plt.get_cmap("tab10")(i % 10))
        else:
            shade = 0.45 + 0.5 * mine.index(c) / (len(mine) - 1)
            colors.append(plt.get_cmap(SHADES[i % len(SHADES)])(shade))
    return colors


def draw(
    folder: str | Path,
    metric: str = "test_error",
    out: str | Path | None = None,
    best: bool = False,
):
    """Draw the folder's curves (``best``: each method's pick only); returns (the PNG
    and PDF paths, the folder read)."""
    view = read(folder)
    running = [] if best else live_curves(view, metric)
    if not view.runs and not running:
        raise FolderError(f"{view.path}: no configuration file written yet ({missing_note(view)})")
    bands = (curves(view, metric, best) if view.runs else []) + running
    if not bands:  # --best where no configuration is finite: the protocol picks none
        raise FolderError(f"{view.path}: nothing to draw (no pick: no configuration is finite)")
    contexts, xlabel = context_curves(view, best)
    n_panels = 2 if contexts else 1
    fig, axes = plt.subplots(1, n_panels, figsize=(4.6 * n_panels + 1.8, 3.4), squeeze=False)
    fig.subplots_adjust(wspace=0.3)
    colors = _colors(bands)
    floor = f"; floor {view.floor:.2g}" if metric in CLIPPED else ""
    ylabel = f"{metric.replace('_', ' ')} (median, quartiles{floor})"
    _panel(axes[0, 0], bands, colors, "episodes", ylabel)
    if contexts:
        by_label = dict(zip((c.label for c in bands), colors, strict=True))
        ctx_colors = [by_label.get(c.label, "k") for c in contexts]
        _panel(axes[0, 1], contexts, ctx_colors, xlabel, "final test error per context")
    handles, labels = axes[0, 0].get_legend_handles_labels()  # every configuration
    axes[0, -1].legend(handles, labels, fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    title = describe(view)
    if best:
        title += f"; each method's pick (selection at episode {view.config['chosen_at']:,})"
    if note := missing_note(view):
        title += "\n" + note
    fig.suptitle(title, fontsize=7)
    stem = _stem(view.path, metric, out)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        paths.append(stem.with_name(f"{stem.name}.{ext}"))
        fig.savefig(paths[-1], dpi=130, bbox_inches="tight")
    plt.close(fig)
    return paths, view


def _stem(folder: Path, metric: str, out: str | Path | None) -> Path:
    """FILE without a .png/.pdf suffix (both are written), or DIR/plot_<metric>."""
    if out is None:
        return folder / f"plot_{metric}"
    out = Path(out)
    return out.with_suffix("") if out.suffix.lower() in (".png", ".pdf") else out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="jcps plot",
        description="Draw the learning curves (median and quartiles per configuration) "
        "and the final errors per test context of any results folder of python -m "
        "jcps.sweep, also one whose sweep is still running (also python -m jcps.views.plot).",
    )
    parser.add_argument("folder", help="a results folder (holds manifest.json)")
    parser.add_argument("--metric", default="test_error", help="what to draw (test_error)")
    parser.add_argument(
        "--out", help="FILE: writes FILE.png and FILE.pdf (default DIR/plot_<metric>)"
    )
    parser.add_argument(
        "--best",
        action="store_true",
        help="only each method's pick by the selection protocol (the test error at chosen_at)",
    )
    args = parser.parse_args(argv)
    try:
        paths, view = draw(args.folder, args.metric, args.out, args.best)
    except FolderError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if note := missing_note(view):
        print(note)
    for p in paths:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
