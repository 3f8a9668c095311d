"""Figures from stored results: ``python -m jcps.figures RESULTS_DIR [...] --out DIR``.

Reads only the results format (``jcps.experiment.results``); never imports JAX and never
reruns anything. Each figure is written as PNG and PDF; Fig. 4(a) is rendered by
MuJoCo (``jcps.paper.render``) and also written as a GIF, or drawn as a stick figure
where no OpenGL context can be made. Figures drawn from a reduced profile say so
in their title.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from jcps.experiment import names, results  # render first: it picks MUJOCO_GL before mujoco loads
from jcps.paper import render
from jcps.paper.results_folder import Experiment
from jcps.paper.stats import marks, wilcoxon_tables

COLORS = {
    "creps": "tab:blue",
    "acreps": "tab:orange",
    "creps+active": "tab:green",
    "creps+round_robin": "tab:purple",
    "ccmaes": "tab:red",
    "accmaes": "tab:brown",
    "accmaes_draw": "tab:pink",
    "creps+continuous": "tab:olive",
    "acreps+round_robin": "tab:cyan",
    "acreps+active": "tab:gray",
    "acreps+continuous": "gold",
}


plt.rcParams.update({"figure.dpi": 120, "savefig.bbox": "tight", "font.size": 9})


def _save(fig, out: Path, stem: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        p = out / f"{stem}.{ext}"
        fig.savefig(p)
        paths.append(p)
    plt.close(fig)
    return paths


def _scale_note(manifest: dict) -> str:
    """The scale and the hardware, for every figure's title."""
    cfg = manifest["config"]
    note = f"{cfg['n_runs']} runs × {cfg['n_episodes']:,} episodes"
    kinds = [c.get("device") for c in manifest.get("configurations", {}).values()]
    counts = {k: kinds.count(k) for k in dict.fromkeys(kinds) if k}
    if not cfg.get("paper_scale", cfg.get("profile") == "paper"):
        note += f" — reduced '{cfg['profile']}' profile, not the paper's scale"
    elif len(counts) > 1:  # resumed on other hardware: say which ran where
        note += " — configurations run on " + ", ".join(f"{k} ({n})" for k, n in counts.items())
    elif manifest.get("device", {}).get("platform") == "cpu":
        note += " — the paper's scale, run on the CPU"
    else:
        note += f" — {manifest.get('device', {}).get('kind', 'GPU')}"
    if "files" in manifest:  # read by results.load_runs: the files, by name
        if missing := results.files_note(manifest["files"]):
            note += f"\nincomplete grid: {missing}"
    else:
        expected = len(cfg["methods"]) * len(cfg["grid"]["update_every"])
        done = len(manifest.get("configurations", {}))
        if done < expected:
            note += f"\nincomplete grid: {done} of {expected} (method, update_every) configurations"
    return note + "\n" + _provenance_note(manifest)


def _provenance_note(manifest: dict) -> str:
    """Simulator, solver versions and commit, from the manifest (never assumed)."""
    p = results.provenance(manifest)
    parts = []
    if p["simulator"]:
        parts.append(f"simulator {p['simulator']}")
    parts.append("solvers " + "; ".join(p["solvers"]))
    parts.append(results.commit_note(p, width=8))
    if p.get("stale"):
        parts.append(f"STALE: {len(p['stale'])} configurations predate the current solvers")
    return ", ".join(parts)


def landscape(folder: Path, out: Path, stem: str) -> list[Path]:
    """Fig. 2(a): the contextual objective over (s, a) with the optimal policy."""
    data = results.load_npz(Path(folder) / "landscape.npz")
    fig, ax = plt.subplots(figsize=(4.2, 3.4))
    mesh = ax.pcolormesh(data["s"], data["a"], data["reward"].T, shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="reward r(a, s)")
    ax.plot(data["s"], data["a_best"], color="white", lw=1.5, label="optimal policy π*(s)")
    ax.set_xlabel("context s")
    ax.set_ylabel("action a")
    ax.legend(loc="lower left", fontsize=7, framealpha=0.8)
    ax.set_title("Contextual Rastrigin")
    return _save(fig, out, stem)


def learning_curves(
    folder: Path,
    out: Path,
    stem: str,
    title: str,
    best_run: bool = False,
    logy: bool = True,
    also: tuple[tuple[str, str], ...] = (),
) -> list[Path]:
    """Quartiles (25/50/75 %) of the test error over runs, best configuration per method;
    ``also``: (sibling folder, method) pairs drawn beside them (the same task and seeds)."""
    manifest, runs = results.load_runs(folder)
    fig, ax = plt.subplots(figsize=(4.6, 3.2))
    floor = manifest["error_floor"]  # below it the errors are float rounding
    drawn = [(manifest, runs, m) for m in manifest["config"]["methods"]]
    for sibling, method in also:
        if (Path(folder).parent / sibling / "manifest.json").exists():
            drawn.append((*results.load_runs(Path(folder).parent / sibling), method))
    for manifest_m, runs_m, method in drawn:
        _draw_pick(ax, manifest_m, runs_m, method, floor, best_run, logy)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("episodes")
    note = f"\n(floored at {floor:.1g}: rounding)" if logy else ""
    ax.set_ylabel("test error  V(s) − r(π(s), s)" + note, fontsize=8)
    chosen = manifest["config"]["chosen_at"]
    title += f"\neach method's pick at episode {chosen:,} (CI ties broken by log-area)"
    ax.set_title(f"{title}\n{_scale_note(manifest)}", fontsize=7)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both", lw=0.4)
    return _save(fig, out, stem)


def _draw_pick(ax, manifest, runs, method, floor, best_run: bool, logy: bool) -> None:
    """One method's pick (the selection protocol's) as quartile curves."""
    rows = results.summarise(manifest, runs)
    traced = [k for k in manifest["config"]["grid"] if k != "update_every"]
    if not any(r["method"] == method for r in rows):
        return
    best = results.best_configuration(rows, method)
    arr = runs[(method, best["update_every"])]
    g = next(
        i
        for i in range(arr["test_error"].shape[0])
        if all(float(arr[k][i]) == best[k] for k in traced)
    )
    err = arr["test_error"][g]
    ep = arr["episodes"]
    q25, q50, q75 = np.percentile(err, [25, 50, 75], axis=0)
    if logy:  # float32 errors of converged policies are rounding noise around 0
        q25, q50, q75 = (np.maximum(q, floor) for q in (q25, q50, q75))
    conf = ", ".join(
        [f"update every {best['update_every']}"]
        + [f"{'ε' if k == 'epsilon' else k} = {best[k]:g}" for k in traced]
    )
    c = COLORS.get(method)
    ax.plot(ep, q50, color=c, lw=1.6, label=f"{names.label(method)} ({conf})")
    ax.plot(ep, q25, color=c, lw=0.8)
    ax.plot(ep, q75, color=c, lw=0.8)
    ax.fill_between(ep, q25, q75, color=c, alpha=0.15, lw=0)
    if best_run:
        i_best = int(np.argmin(err[:, -1]))
        ax.plot(
            ep,
            np.maximum(err[i_best], floor) if logy else err[i_best],
            color=c,
            lw=1.0,
            ls="--",
        )


def pubsve_toy(folder: Path, out: Path, stem: str) -> list[Path]:
    """Fig. 1: four incremental PUBSVE iterations on 1-D toy data."""
    d = results.load_npz(Path(folder) / "iterations.npz")
    n = int(d["n_iterations"])
    fig, axes = plt.subplots(1, n, figsize=(2.3 * n, 2.4), sharey=True)
    for k, ax in enumerate(np.atleast_1d(axes)):
        ax.fill_between(d["grid"], d["V"] - 1.5, d["V"], color="0.93", lw=0)
        ax.plot(
            d[f"k{k}_forgotten_s"],
            d[f"k{k}_forgotten_r"],
            "x",
            color="0.6",
            ms=3,
            label="forgotten samples",
        )
        ax.plot(
            d[f"k{k}_carried_s"],
            d[f"k{k}_carried_r"],
            "o",
            mfc="none",
            mec="k",
            ms=8,
            label="retained support vectors",
        )
        ax.plot(d[f"k{k}_new_s"], d[f"k{k}_new_r"], ".", color="k", ms=5, label="new samples")
        ax.plot(d["grid"], d[f"k{k}_upper"], "-", color="tab:red", lw=1.3, label="PUBSVE V̂")
        ax.plot(d["grid"], d[f"k{k}_level"], "--", color="tab:blue", lw=1.2, label="SVR r̃")
        ax.set_title(f"iteration {k + 1}")
        ax.set_xlabel("context s")
    np.atleast_1d(axes)[0].set_ylabel("reward")
    np.atleast_1d(axes)[-1].legend(fontsize=6, loc="lower right")
    return _save(fig, out, stem)


def terrain(folder: Path, out: Path, stem: str) -> list[Path]:
    """Fig. 3(a): the terrain with the best shots at a few targets."""
    d = results.load_npz(Path(folder) / "terrain.npz")
    fig, ax = plt.subplots(figsize=(4.6, 2.4))
    t = d["terrain"]
    ax.fill_between(t[:, 0], t[:, 1], -1.0, color="0.8", lw=0)
    ax.plot(t[:, 0], t[:, 1], color="0.3", lw=1)
    for i, s in enumerate(d["targets"]):
        keep = d["x"] <= d["hits"][i]
        theta, v = d["actions"][i]
        ax.plot(
            d["x"][keep],
            d["shots"][i][keep],
            lw=1,
            label=f"s = {s:.1f}: θ = {theta:.2f}, v = {v:.2f}",
        )
        ax.plot([s], [np.interp(s, t[:, 0], t[:, 1])], "kv", ms=4)
    ax.set_xlim(0, 12)
    ax.set_ylim(-1, 6)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("height [m]")
    ax.legend(fontsize=6, loc="upper right")
    ax.set_title("Catapult: terrain and the best shot per target", fontsize=8)
    return _save(fig, out, stem)


def wilcoxon_table(folder: Path, out: Path, stem: str) -> list[Path]:
    """Fig. 3(b): paired Wilcoxon signed-rank tests (same seeds) of aC-REPS against
    C-REPS per configuration: + better, o n.s., − worse. The figure shows the test on
    the final error; the CSV also holds it at chosen_at and over the last 2,000
    episodes (``jcps.paper.stats.wilcoxon_tables``)."""
    exp = Experiment(folder)
    tables = wilcoxon_tables(exp)
    ues = exp.cfg["grid"]["update_every"]
    eps = exp.cfg["grid"]["epsilon"]
    table = np.full((len(ues), len(eps)), "", dtype=object)
    for r in tables["final"]:
        table[ues.index(r["update_every"]), eps.index(r["epsilon"])] = r["result"]
    rows = [{"at": name, **r} for name, t in tables.items() for r in t]
    results.save_csv(Path(out) / f"{stem}.csv", rows)
    fig, ax = plt.subplots(figsize=(3.4, 1.4))
    ax.axis("off")
    tab = ax.table(
        cellText=table.tolist(),
        rowLabels=[f"update every {u}" for u in ues],
        colLabels=[f"ε = {e:g}" for e in eps],
        loc="center",
        cellLoc="center",
    )
    tab.scale(1, 1.3)
    others = ", ".join(
        f"{name.replace('_', ' ')}: "
        + " / ".join(marks([r for r in tables[name] if r["update_every"] == ue]) for ue in ues)
        for name in ("chosen_at", "last_2000")
    )
    ax.set_title(
        f"aC-REPS vs C-REPS (Wilcoxon, p < 0.05) at the final episode\n({others})\n"
        f"{_scale_note(exp.manifest)}",
        fontsize=7,
    )
    return [*_save(fig, out, stem), Path(out) / f"{stem}.csv"]


def active_selection(folder: Path, out: Path, stem: str) -> list[Path]:
    """Fig. 5: (a) mean ± standard error of the test error over runs, (b) the final
    error per test context, for every context-selection strategy."""
    manifest, runs = results.load_runs(folder)
    ctx = results.load_npz(Path(folder) / "test_contexts.npz")["s"][:, 0]
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(8.2, 3.0))
    finals = {}
    for (method, _ue), arr in runs.items():
        err, ep = arr["test_error"][0], arr["episodes"]
        n = err.shape[0]
        m, se = err.mean(0), err.std(0, ddof=1) / np.sqrt(n)
        c, label = COLORS.get(method), names.label(method)
        ax_a.plot(ep, m, color=c, label=label)
        ax_a.fill_between(ep, m - se, m + se, color=c, alpha=0.25, lw=0)
        fe = arr["final_context_errors"][0]
        fm, fse = fe.mean(0), fe.std(0, ddof=1) / np.sqrt(n)
        ax_b.plot(ctx, fm, color=c, label=label)
        ax_b.fill_between(ctx, fm - fse, fm + fse, color=c, alpha=0.25, lw=0)
        finals[method] = err[:, -1]
    note = ""
    if {"creps+active", "creps+round_robin"} <= set(finals):
        a, b = finals["creps+active"], finals["creps+round_robin"]
        p = stats.wilcoxon(a, b).pvalue
        note = f"; final: active {a.mean():.3f} vs round robin {b.mean():.3f}, Wilcoxon p = {p:.2g}"
    ax_a.set_xlabel("episodes")
    ax_a.set_ylabel("test error (mean ± s.e.)")
    ax_a.legend(fontsize=7)
    ax_a.grid(alpha=0.3, lw=0.4)
    ax_b.set_xlabel("test context s")
    ax_b.set_ylabel("final test error (mean ± s.e.)")
    ax_b.axvspan(5, 7, color="0.9", lw=0, label="behind the hill")
    ax_b.legend(fontsize=7)
    ax_b.grid(alpha=0.3, lw=0.4)
    fig.suptitle(
        f"Catapult: active context selection vs round robin\n{_scale_note(manifest)}{note}",
        fontsize=8,
    )
    return _save(fig, out, stem)


SELECTION_COLORS = {
    "uniform": "tab:blue",
    "round_robin": "tab:purple",
    "active": "tab:green",
    "continuous": "tab:red",
}


def selection_comparison(folder: Path, out: Path, stem: str, title: str) -> list[Path]:
    """Issue 20: one column per learning method; top, the mean ± s.e. test error of
    every context selection; bottom, the final error per test context (1-D contexts)
    or the final errors' distribution (more)."""
    manifest, runs = results.load_runs(folder)
    ctx = results.load_npz(Path(folder) / "test_contexts.npz")["s"]
    bases = sorted({m.partition("+")[0] for m, _ in runs})
    fig, axes = plt.subplots(2, len(bases), figsize=(4.2 * len(bases), 5.4), squeeze=False)
    for col, base in enumerate(bases):
        top, bottom = axes[0, col], axes[1, col]
        finals = []
        for (method, _ue), arr in sorted(runs.items()):
            name, _, chosen = method.partition("+")
            if name != base:
                continue
            chosen = chosen or "uniform"
            err, ep = arr["test_error"][0], arr["episodes"]
            n, c = err.shape[0], SELECTION_COLORS.get(chosen)
            m, se = err.mean(0), err.std(0, ddof=1) / np.sqrt(n)
            label = chosen.replace("_", " ")
            top.plot(ep, m, color=c, lw=1.2, label=label)
            top.fill_between(ep, m - se, m + se, color=c, alpha=0.2, lw=0)
            fe = arr["final_context_errors"][0]
            if ctx.shape[1] == 1:
                fm, fse = fe.mean(0), fe.std(0, ddof=1) / np.sqrt(n)
                bottom.plot(ctx[:, 0], fm, color=c, lw=1.2, label=label)
                bottom.fill_between(ctx[:, 0], fm - fse, fm + fse, color=c, alpha=0.2, lw=0)
            else:
                finals.append((label, err[:, -1], c))
        if finals:  # M > 1: the final errors of the runs, sorted (a run's fate)
            for label, f, c in finals:
                bottom.plot(np.sort(f)[::-1], color=c, lw=1.2, label=label)
            bottom.set_yscale("log")
            bottom.set_xlabel("runs, sorted by final error")
            bottom.set_ylabel("final test error")
        else:
            bottom.set_xlabel("test context s")
            bottom.set_ylabel("final test error (mean ± s.e.)")
        top.set_title(names.label(base), fontsize=8)
        top.set_xlabel("episodes")
        top.set_ylabel("test error (mean ± s.e.)")
        top.set_yscale("log")
        for ax in (top, bottom):
            ax.grid(alpha=0.3, lw=0.4, which="both")
            ax.legend(fontsize=7)
    fig.suptitle(f"{title}\n{_scale_note(manifest)}", fontsize=8)
    fig.tight_layout()
    return _save(fig, out, stem)


def _throw_rows(folder: Path, d: dict) -> tuple[list | None, str]:
    """Fig. 4(a)'s rows for ``render.render_fig4a`` and the title, or (None, reason)."""
    try:
        [initial] = render.throws_from_arrays(d)
    except KeyError:
        return None, "arm_throw.npz predates the stored joint positions (rerun the arm sweep)"
    rows = [("initial throw", initial, [])]
    title = "6-DOF arm (MuJoCo model of jcps, rendered offscreen): the initial throw"
    path = Path(folder) / "arm_learned_throw.npz"
    if path.exists():
        stored = results.load_npz(path)
        learned = render.throws_from_arrays(stored)
        best = json.loads(str(stored["run"]))
        label = names.label(best["method"])
        grid = ", ".join(
            f"{'ε' if k == 'epsilon' else k} = {v:g}"
            for k, v in best.items()
            if k not in ("method", "update_every", "run", "final_test_error")
        )
        rows.append((f"learned ({label})", learned[0], learned[1:]))
        title += (
            f" and the learned policy at {len(learned)} targets (blue; landing points dark"
            f" red): {label}, update every {best['update_every']}, {grid}, its best run"
            f" (final test error {best['final_test_error']:.3f} m)"
        )
        if (Path(folder) / "manifest.json").exists():
            title += "\n" + _scale_note(results.read_manifest(Path(folder) / "manifest.json"))
    return rows, title


def arm_throw(
    folder: Path, out: Path, stem: str, frame_size: tuple[int, int] = render.FRAME_SIZE
) -> list[Path]:
    """Fig. 4(a): the arm rendered by MuJoCo along the initial throw and, where
    ``arm_learned_throw.npz`` exists, the best learned throw: a still (PNG, PDF)
    and an animation (GIF). Where rendering is impossible (no OpenGL context, an
    old ``arm_throw.npz``), a warning says why and ``arm_sticks`` draws it.
    ``frame_size``: (height, width) of one rendered frame in pixels."""
    d = results.load_npz(Path(folder) / "arm_throw.npz")
    rows, title = _throw_rows(folder, d)
    images, reason = None, title
    if rows is not None:
        try:  # a figure step must never fail because of OpenGL
            images, reason = render.render_fig4a(rows, frame_size)
        except Exception as err:  # any failure of any GL backend means: fall back
            reason = f"{type(err).__name__}: {err}"
        if images is None:
            reason = (
                f"{reason.rstrip('.')}. Offscreen rendering needs an OpenGL context: set"
                " MUJOCO_GL=egl (or osmesa) before mujoco is imported"
            )
    if images is None:
        warnings.warn(f"Fig. 4(a) not rendered: {reason}; drawing the arm as sticks", stacklevel=2)
        return arm_sticks(d, out, stem)
    gif = render.write_gif(images.frames, Path(out) / f"{stem}.gif")
    return [*_save(render.still_figure(images, title), out, stem), gif]


def arm_sticks(d: dict, out: Path, stem: str) -> list[Path]:
    """Fig. 4(a) without OpenGL: the arm's geometry along the initial throw as
    sticks, side and top views."""
    frames, k_rel, flight = d["frames"], int(d["release_step"]), d["flight"]
    lo, hi = d["context_low"], d["context_high"]
    fig, (side, top) = plt.subplots(1, 2, figsize=(7.0, 3.0), width_ratios=[1.4, 1])
    for k in range(0, len(frames), 5):
        f = frames[k]
        shade = str(0.75 - 0.6 * k / (len(frames) - 1))
        side.plot(f[:-1, 1], f[:-1, 2], "-o", color=shade, ms=2, lw=1.2)
        top.plot(f[:-1, 0], f[:-1, 1], "-", color=shade, lw=0.8)
    f = frames[k_rel]
    side.plot(f[:-1, 1], f[:-1, 2], "-o", color="C0", ms=2.5, lw=1.8, label="release, 140 ms")
    side.plot(
        frames[: k_rel + 1, -1, 1],
        frames[: k_rel + 1, -1, 2],
        color="C3",
        lw=1,
        label="ball in the hand",
    )
    side.plot(flight[:, 1], flight[:, 2], "--", color="C3", lw=1, label="ball flight")
    side.plot([0, 0], [0, frames[0, 0, 2]], color="0.3", lw=3)  # pedestal
    side.axhline(0, color="0.4", lw=0.8)
    side.axvspan(lo[1], hi[1], ymax=0.04, color="C2", alpha=0.5, label="target area")
    side.set_xlabel("y [m] (forward)")
    side.set_ylabel("z [m]")
    side.set_aspect("equal")
    side.legend(fontsize=6, loc="upper right")
    top.add_patch(
        plt.Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], color="C2", alpha=0.3, lw=0)
    )
    top.plot(flight[:, 0], flight[:, 1], "--", color="C3", lw=1)
    top.plot(*d["landing"], "kx", ms=6)
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_aspect("equal")
    fig.suptitle("6-DOF arm (MuJoCo model of jcps): the initial throw, every 20 ms", fontsize=8)
    return _save(fig, out, stem)


# The paper's figures: (results folder, the file it needs, drawer, file stem). Each
# drawer is draw(folder, out, stem) -> [paths]; a figure whose file is missing is skipped.
FIGURES = (
    ("pubsve_toy", "iterations.npz", pubsve_toy, "fig1_pubsve_incremental"),
    ("rastrigin", "landscape.npz", landscape, "fig2a_rastrigin_landscape"),
    (
        "rastrigin",
        "manifest.json",
        functools.partial(learning_curves, title="Contextual Rastrigin"),
        "fig2b_rastrigin_learning_curves",
    ),
    ("catapult", "terrain.npz", terrain, "fig3a_catapult_terrain"),
    ("catapult", "manifest.json", wilcoxon_table, "fig3b_catapult_wilcoxon"),
    (
        "catapult",
        "manifest.json",
        functools.partial(learning_curves, title="Catapult"),
        "fig3c_catapult_learning_curves",
    ),
    ("arm", "arm_throw.npz", arm_throw, "fig4a_arm_throw"),
    (
        "arm",
        "manifest.json",
        functools.partial(learning_curves, title="Ball throwing (6-DOF arm)", best_run=True),
        "fig4b_arm_learning_curves",
    ),
    ("catapult_active", "manifest.json", active_selection, "fig5_catapult_active_selection"),
    # The outlook (issue 19): C-CMA-ES and aC-CMA-ES beside the REPS picks, same seeds.
    (
        "rastrigin_cmaes",
        "manifest.json",
        functools.partial(
            learning_curves,
            title="Contextual Rastrigin: C-CMA-ES and aC-CMA-ES",
            also=(("rastrigin", "creps"), ("rastrigin", "acreps")),
        ),
        "outlook_rastrigin_cmaes_learning_curves",
    ),
    (
        "catapult_cmaes",
        "manifest.json",
        functools.partial(
            learning_curves,
            title="Catapult: C-CMA-ES and aC-CMA-ES",
            also=(("catapult", "creps"), ("catapult", "acreps")),
        ),
        "outlook_catapult_cmaes_learning_curves",
    ),
    # Issue 20: continuous context selection against D-UCB, round robin and uniform.
    (
        "catapult_continuous",
        "manifest.json",
        functools.partial(
            selection_comparison, title="Catapult: context selection (Fig. 5's protocol)"
        ),
        "outlook_catapult_continuous_selection",
    ),
    (
        "rastrigin2d_continuous",
        "manifest.json",
        functools.partial(
            selection_comparison, title="Contextual Rastrigin, M = 2: context selection"
        ),
        "outlook_rastrigin2d_continuous_selection",
    ),
)


def draw_all(results_root: Path, out: Path) -> list[Path]:
    """Every figure of ``FIGURES`` whose results exist under ``results_root``."""
    return [p for i in range(len(FIGURES)) for p in draw_entry(results_root, out, i)]


def draw_entry(results_root: Path, out: Path, index: int) -> list[Path]:
    """The figure ``FIGURES[index]`` if its results exist (a worker process's job)."""
    folder, needed, draw, stem = FIGURES[index]
    path = Path(results_root) / folder
    return draw(path, out, stem) if (path / needed).exists() else []


def entry_folders(index: int) -> set[str]:
    """The results folders ``FIGURES[index]`` reads: its own and those it draws beside."""
    folder, _, draw, _ = FIGURES[index]
    also = getattr(draw, "keywords", {}).get("also", ())
    return {folder} | {f for f, _ in also}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m jcps.figures",
        description="Draw every figure from stored results (no recomputation).",
    )
    parser.add_argument("results", nargs="?", default="results", help="root of results folders")
    parser.add_argument("--out", default=None, help="figure folder (default RESULTS/figures)")
    args = parser.parse_args(argv)
    out = Path(args.out) if args.out else Path(args.results) / "figures"
    made = draw_all(Path(args.results), out)
    if not made:
        print(f"no results found under {args.results}", file=sys.stderr)
        return 1
    for p in made:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
