"""The reproduction report: every claim of the paper, tested on the stored results.

``python -m jcps.report RESULTS_DIR`` reads the results folders of one profile
(``rastrigin``, ``catapult``, ``arm``, ``catapult_active``, ``pubsve_toy`` and, where
present, the studies in ``RESULTS_DIR/studies``) and writes ``RESULTS_DIR/report.md``
and ``RESULTS_DIR/report.json``: one row per claim of the paper with the paper's
words, the statistic, its test (p-value or bootstrap fraction, n), the configuration,
the data's provenance and a verdict. Verdicts come from the rules in this file (each
``_verdict_*`` function says its rule); no number of the report is typed by hand.

Tests are paired wherever the compared runs share seeds (every configuration of a
sweep uses the same seed keys): Wilcoxon's signed-rank test, two-sided, p < 0.05.
A p-value at or above 0.05 is reported as "no detectable difference", whatever the
direction of the means.

Plain NumPy and SciPy: the report never imports JAX, and takes seconds.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from jcps import methods, results

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_TESTED = (
    "reproduced",
    "partly",
    "not reproduced",
    "not tested",
)
ALPHA = 0.05
LAST_WINDOW = 2000  # episodes of the "mean over the last 2,000 episodes" test
# The paper's best configurations (update_every, ε), SPEC §8.
PAPER_BEST = {
    "rastrigin": {"creps": (200, 1.0), "acreps": (100, 2.0)},
    "catapult": {"creps": (200, 0.5), "acreps": (200, 0.2)},
    "arm": {"creps": (200, 2.0), "acreps": (50, 2.0)},
}
# Fig. 5(b): regions of the catapult's targets; [5, 7] lies behind the hill.
REGIONS = {"[2, 5)": (2, 5, "[)"), "[5, 7]": (5, 7, "[]"), "(7, 9.5)": (7, 9.5, "()")}
REGIONS["[9.5, 10]"] = (9.5, 10, "[]")
CONVERGED, DIVERGED = 1e-2, 0.1  # Fig. 2: a run "finds a good solution", then "diverges"


# --- statistics -------------------------------------------------------------------


def wilcoxon(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided paired Wilcoxon signed-rank p-value (1.0 where all pairs are equal)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if not np.any(x != y):
        return 1.0
    return float(stats.wilcoxon(x, y).pvalue)


def mark(p: float, x: np.ndarray, y: np.ndarray) -> str:
    """Fig. 3(b)'s mark for x (aC-REPS) against y (C-REPS): + better, o n.s., − worse."""
    diff = float(np.median(np.asarray(x) - np.asarray(y)))
    if p >= ALPHA or diff == 0:
        return "o"
    return "+" if diff < 0 else "−"


def run_log_auc(
    err: np.ndarray, episodes: np.ndarray, upto: int, floor: float = results.LOG_FLOOR
) -> np.ndarray:
    """Per run: the area under its log10 error curve over [0, upto], per episode
    (errors clipped at ``floor``, below which they are rounding)."""
    i = results.chosen_index(episodes, upto)
    y = np.log10(np.maximum(err[:, : i + 1], floor))
    ep = episodes[: i + 1].astype(float)
    if len(ep) < 2:
        return y[:, 0]
    return np.sum((y[:, 1:] + y[:, :-1]) * np.diff(ep), axis=1) / 2 / (ep[-1] - ep[0])


def first_below(curve: np.ndarray, episodes: np.ndarray, level: float) -> int | None:
    """The first episode at which ``curve`` is below ``level`` (None: never)."""
    hit = np.flatnonzero(curve < level)
    return int(episodes[hit[0]]) if hit.size else None


def diverged(err: np.ndarray) -> np.ndarray:
    """Per run: it reached ``CONVERGED`` and later rose above ``DIVERGED``."""
    reached = np.cumsum(err < CONVERGED, axis=1) > 0
    return np.any(reached[:, :-1] & (err[:, 1:] > DIVERGED), axis=1)


def window_mean(err: np.ndarray, episodes: np.ndarray, window: int = LAST_WINDOW):
    """Per run: the mean error over the evaluations of the last ``window`` episodes."""
    keep = episodes > episodes[-1] - window
    return err[:, keep].mean(axis=1)


def fmt(x, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, str):
        return x
    return f"{x:.{digits}g}"


def fmt_p(p: float) -> str:
    return f"p = {p:.2g}" if p >= 1e-4 else "p < 1e-4"


# --- results and provenance ---------------------------------------------------------


class Experiment:
    """One results folder: its manifest, arrays and the selection protocol's picks."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.manifest, self.runs = results.load_runs(self.folder)
        self.cfg = self.manifest["config"]
        self.rows = results.summarise(self.manifest, self.runs)
        self.traced = [k for k in self.cfg["grid"] if k != "update_every"]
        self.floor = self.manifest["error_floor"]  # errors below it are rounding

    def curve(self, row: dict) -> tuple[np.ndarray, np.ndarray]:
        """(test errors [R, T], episodes [T]) of one summary row."""
        arr = self.runs[(row["method"], row["update_every"])]
        return arr["test_error"][self.index(row)], arr["episodes"]

    def array(self, row: dict, name: str) -> np.ndarray:
        return self.runs[(row["method"], row["update_every"])][name][self.index(row)]

    def index(self, row: dict) -> int:
        arr = self.runs[(row["method"], row["update_every"])]
        match = np.ones(arr["test_error"].shape[0], bool)
        for k in self.traced:
            match &= np.asarray(arr[k]) == row[k]
        return int(np.flatnonzero(match)[0])

    def missing(self) -> str | None:
        """Why the grid cannot be tested (a method without results, or results that
        predate the current solvers: ``python -m jcps.sweep --verify``), or None."""
        stale = self.provenance().get("stale")
        if stale:
            return f"stale results (computed with older solvers): {', '.join(stale)}"
        absent = [m for m in ("creps", "acreps") if self.best(m) is None]
        if absent:
            done = self.provenance()["configurations"]
            return f"no {' or '.join(absent)} results yet ({done} configurations done)"
        return None

    def best(self, method: str) -> dict | None:
        return next((r for r in self.rows if r["method"] == method and r["best"]), None)

    def method_rows(self, method: str) -> list[dict]:
        return [r for r in self.rows if r["method"] == method]

    def describe(self, row: dict) -> str:
        parts = [f"update every {row['update_every']}"]
        parts += [f"{'ε' if k == 'epsilon' else k} = {row[k]:g}" for k in self.traced]
        return f"{row['method']} (" + ", ".join(parts) + ")"

    def provenance(self) -> dict:
        return results.provenance(self.manifest)


MIN_PAIRS = 6  # with fewer pairs the smallest two-sided Wilcoxon p is above 0.05


def claim(figure, key, paper, statistic, test, n, configuration, source, verdict, rule, pairs=None):
    """One row of the report; with ``pairs`` < ``MIN_PAIRS`` a paired test cannot
    reach p < 0.05 whatever the data, so the verdict is "not tested" (underpowered)."""
    if pairs is not None and pairs < MIN_PAIRS:
        verdict = NOT_TESTED
        rule = (
            f"underpowered: with {pairs} paired runs the smallest two-sided Wilcoxon p "
            f"is {2 / 2**pairs:.3g} ≥ {ALPHA}. " + rule
        )
    return {
        "figure": figure,
        "id": key,
        "paper": paper,
        "statistic": statistic,
        "test": test,
        "n": n,
        "configuration": configuration,
        "source": source,
        "verdict": verdict,
        "rule": rule,
    }


def not_tested(figure, key, paper, why):
    return claim(figure, key, paper, "–", "–", 0, "–", "–", NOT_TESTED, why)


# --- verdict rules --------------------------------------------------------------


def _verdict_upper_bound(worst_relative: float) -> str:
    """Reproduced if V̂(s_i) ≥ r_i − 1e-3·range(r) on every training sample."""
    return REPRODUCED if worst_relative >= -1e-3 else NOT_REPRODUCED


def _verdict_same_optimum(med_a: float, med_c: float, initial: float) -> str:
    """Reproduced if both final medians are at most 1e-3 times the initial median
    error (both at the optimum; errors below the rounding floor count as the floor);
    partly if one is."""
    ok = [m <= 1e-3 * initial for m in (med_a, med_c)]
    return REPRODUCED if all(ok) else PARTLY if any(ok) else NOT_REPRODUCED


def _verdict_better(p: float, diff: float, boot: float | None = None) -> str:
    """Reproduced if the paired test is significant in the paper's direction (diff < 0)
    and, where a bootstrap over the whole selection is given, ≥ 95 % of its replicates
    agree; partly if only one of the two holds; not reproduced otherwise."""
    sig = p < ALPHA and diff < 0
    if boot is None:
        return REPRODUCED if sig else NOT_REPRODUCED
    robust = boot >= 0.95
    return REPRODUCED if sig and robust else PARTLY if sig or robust else NOT_REPRODUCED


def _verdict_hill(p: float, diff: float, extra_gain: float, p_extra: float) -> str:
    """Reproduced if active selection is significantly better inside [5, 7] (paired,
    median difference < 0) and its gain there is significantly larger than outside
    ("primarily"); partly if only the first holds; not reproduced otherwise."""
    better = p < ALPHA and diff < 0
    primarily = p_extra < ALPHA and extra_gain > 0
    return REPRODUCED if better and primarily else PARTLY if better else NOT_REPRODUCED


def _verdict_equal(p: float) -> str:
    """ "About equal": reproduced if the paired test finds no difference (p ≥ 0.05);
    this is the absence of evidence of a difference, not a proof of equality."""
    return REPRODUCED if p >= ALPHA else NOT_REPRODUCED


def _verdict_diverge(fast_max: float, any_max: float, acreps_frac: float) -> str:
    """Reproduced if a fast C-REPS configuration (its median reaches 1e-2 no later than
    aC-REPS's pick) has ≥ 10 % diverging runs and aC-REPS's pick < 10 %; partly if
    any C-REPS configuration has ≥ 10 %; not reproduced otherwise."""
    if fast_max >= 0.1 and acreps_frac < 0.1:
        return REPRODUCED
    return PARTLY if any_max >= 0.1 else NOT_REPRODUCED


def _verdict_tables(n_good: int) -> str:
    """A table is good if it has no "−" and "+" in at least half its cells (the
    paper's table: "+" and "o" only, mostly "+"), with the paper's uncorrected marks:
    reproduced if all three (final, chosen-at, last 2,000) are, partly if one or two.
    The statistic also counts "−" after Holm's correction over the table's cells."""
    return REPRODUCED if n_good == 3 else PARTLY if n_good else NOT_REPRODUCED


def _verdict_stall(n_c: int, n_a: int, p: float) -> str:
    """Reproduced if ≥ 2 C-REPS runs stall, no aC-REPS run does and the paired exact
    McNemar test (one-sided: runs share seeds) gives p < 0.05; partly if C-REPS
    stalls more often; else not."""
    if n_c >= 2 and n_a == 0 and p < ALPHA:
        return REPRODUCED
    return PARTLY if n_c > n_a else NOT_REPRODUCED


def _verdict_best(is_pick: bool, is_tied: bool) -> str:
    """Reproduced if the paper's configuration is the pick, partly if it is tied with
    the pick (its CI overlaps the best), not reproduced otherwise."""
    return REPRODUCED if is_pick else PARTLY if is_tied else NOT_REPRODUCED


def _verdict_arm(n_ok: int) -> str:
    """Three tests (faster: per-run log-area; better final median; smaller spread:
    the bootstrap CI of the IQR difference below 0): all three reproduced, one or
    two partly, none not reproduced."""
    return REPRODUCED if n_ok == 3 else PARTLY if n_ok else NOT_REPRODUCED


# --- claims --------------------------------------------------------------------------


def fig1_claims(root: Path) -> list[dict]:
    paper = "V̂ is an upper boundary: V̂(s_i) ≥ r_i on its training data (§3.2)"
    f = root / "pubsve_toy" / "iterations.npz"
    if not f.exists():
        return [not_tested("Fig. 1", "fig1_upper_bound", paper, f"{f} is missing")]
    d = results.load_npz(f)
    worst, n = np.inf, 0
    for k in range(int(d["n_iterations"])):
        s = np.concatenate([d[f"k{k}_carried_s"], d[f"k{k}_new_s"]])
        r = np.concatenate([d[f"k{k}_carried_r"], d[f"k{k}_new_r"]])
        if f"k{k}_upper_train" in d:
            v = d[f"k{k}_upper_train"]
        else:  # older folders: V̂ on the plotting grid, interpolated
            v = np.interp(s, d["grid"], d[f"k{k}_upper"])
        worst = min(worst, float(np.min(v - r) / (np.ptp(r) or 1.0)))
        n += len(r)
    return [
        claim(
            "Fig. 1",
            "fig1_upper_bound",
            paper,
            f"min (V̂(s_i) − r_i) / range(r) = {worst:.2e} over {int(d['n_iterations'])} "
            "incremental fits",
            "bound check",
            n,
            "H = 100, γ = 10·d̄",
            "pubsve_toy",
            _verdict_upper_bound(worst),
            _verdict_upper_bound.__doc__,
        )
    ]


def _per_run_auc(exp: Experiment, row: dict) -> np.ndarray:
    err, ep = exp.curve(row)
    return run_log_auc(err, ep, exp.cfg["chosen_at"], exp.floor)


def _boot_faster(exp: Experiment, n_outer: int = 200, n_inner: int = 200) -> float:
    """Bootstrap over runs of the whole protocol: the fraction of replicates in which
    the median paired difference of per-run log-areas (aC-REPS's pick minus C-REPS's)
    is below 0."""
    rng = np.random.default_rng(results.BOOT_SEED)
    chosen_at = exp.cfg["chosen_at"]
    by_method = {m: [exp.curve(r) for r in exp.method_rows(m)] for m in ("creps", "acreps")}
    R = by_method["creps"][0][0].shape[0]
    wins = 0
    for _ in range(n_outer):
        idx = rng.integers(0, R, R)
        auc = {}
        for m, curves in by_method.items():
            sub = [(e[idx], ep) for e, ep in curves]
            pick = results.select(sub, chosen_at, n_inner, rng, exp.floor)["pick"]
            auc[m] = run_log_auc(*sub[pick], chosen_at, exp.floor)
        wins += np.median(auc["acreps"] - auc["creps"]) < 0  # paired, as the main test
    return wins / n_outer


def faster_claim(exp: Experiment, figure: str, key: str, paper: str, boot: bool) -> dict:
    """aC-REPS's pick against C-REPS's: per-run area under the log error up to chosen_at."""
    a, c = exp.best("acreps"), exp.best("creps")
    x, y = _per_run_auc(exp, a), _per_run_auc(exp, c)
    p, diff = wilcoxon(x, y), float(np.median(x - y))
    frac = _boot_faster(exp) if boot else None
    ea, ep_a = exp.curve(a)
    ec, ep_c = exp.curve(c)
    lvl = CONVERGED if exp.cfg["env"] == "rastrigin" else None
    stat = (
        f"median per-run log10-area up to {exp.cfg['chosen_at']:,}: aC-REPS {np.median(x):.3g}, "
        f"C-REPS {np.median(y):.3g} (median paired difference {diff:.3g})"
    )
    if lvl is not None:
        stat += (
            f"; median below {lvl:g} after {fmt(first_below(np.median(ea, 0), ep_a, lvl))} vs "
            f"{fmt(first_below(np.median(ec, 0), ep_c, lvl))} episodes"
        )
    test = f"Wilcoxon {fmt_p(p)}"
    if frac is not None:
        test += f"; bootstrap of the selection: aC-REPS faster in {frac:.0%} of 200"
    return claim(
        figure,
        key,
        paper,
        stat,
        test,
        len(x),
        f"{exp.describe(a)} vs {exp.describe(c)}",
        exp.folder.name,
        _verdict_better(p, diff, frac),
        _verdict_better.__doc__,
        pairs=len(x),
    )


def best_claims(exp: Experiment, figure: str) -> list[dict]:
    out = []
    stability = {}
    for method in ("creps", "acreps"):
        rows = exp.method_rows(method)
        curves = [exp.curve(r) for r in rows]
        stability[method] = results.pick_stability(curves, exp.cfg["chosen_at"], floor=exp.floor)
        pick = exp.best(method)
        ue, eps = PAPER_BEST[exp.cfg["env"]][method]
        paper_row = next(
            (r for r in rows if r["update_every"] == ue and r.get("epsilon") == eps), None
        )
        label = methods.label(method)
        words = f"the best {label} configuration is update every {ue}, ε = {eps:g}"
        if paper_row is None:
            why = "not run yet" if ue in exp.cfg["grid"]["update_every"] else "not in the grid"
            out.append(not_tested(figure, f"best_{exp.cfg['env']}_{method}", words, why))
            continue
        tied = [exp.describe(r).split(" (")[1].rstrip(")") for r in rows if r["tied"]]
        verdict, rule = _verdict_best(paper_row is pick, paper_row["tied"]), _verdict_best.__doc__
        if pick["n_runs"] < MIN_PAIRS:  # gated as the paired tests are
            verdict = NOT_TESTED
            rule = (
                f"underpowered: {pick['n_runs']} runs a configuration, fewer than {MIN_PAIRS} "
                "(the paired tests' floor): a bootstrap interval of the median of so few "
                "runs spans nearly all of them, and a rerun can pick another. " + rule
            )
        out.append(
            claim(
                figure,
                f"best_{exp.cfg['env']}_{method}",
                words,
                f"pick: {exp.describe(pick)}, median {pick['chosen_median']:.3g} at "
                f"{pick['chosen_at']:,}; the paper's: median {paper_row['chosen_median']:.3g} "
                f"[{paper_row['chosen_ci_low']:.3g}, {paper_row['chosen_ci_high']:.3g}]; "
                f"{len(tied)} of {len(rows)} configurations tied "
                f"({exp.provenance()['configurations']} (method, update_every) done)",
                f"95 % bootstrap CI overlap, ties by log-area; the pick wins "
                f"{stability[method]:.0%} of 200 bootstrap replicates",
                pick["n_runs"],
                exp.describe(pick),
                exp.folder.name,
                verdict,
                rule,
            )
        )
    return out


def fig2_claims(root: Path, studies: Path | None) -> list[dict]:
    words = {
        "same": "both methods reach a similar optimum (§4.1)",
        "fast": "aC-REPS is much faster in the beginning (§4.1)",
        "div": "configurations of C-REPS that reach the optimum similarly fast are "
        "unstable: the algorithm diverges after finding a good solution (§4.1)",
    }
    if not (root / "rastrigin" / "manifest.json").exists():
        return [
            not_tested("Fig. 2", f"fig2_{k}", w, "no rastrigin results") for k, w in words.items()
        ]
    exp = Experiment(root / "rastrigin")
    missing = exp.missing()
    if missing:
        return [not_tested("Fig. 2", f"fig2_{k}", w, missing) for k, w in words.items()]
    a, c = exp.best("acreps"), exp.best("creps")
    ea, _ = exp.curve(a)
    ec, _ = exp.curve(c)
    initial = float(np.median(np.concatenate([ea[:, 0], ec[:, 0]])))
    fa, fc = np.maximum(ea[:, -1], exp.floor), np.maximum(ec[:, -1], exp.floor)
    ma, mc = float(np.median(fa)), float(np.median(fc))
    p_same = wilcoxon(fa, fc)
    out = [
        claim(
            "Fig. 2",
            "fig2_same",
            words["same"],
            f"final median error aC-REPS {ma:.2g}, C-REPS {mc:.2g} (initial {initial:.3g}; "
            f"errors below the rounding floor {exp.floor:.2g} count as the floor)",
            f"Wilcoxon {fmt_p(p_same)}",
            ea.shape[0],
            f"{exp.describe(a)} vs {exp.describe(c)}",
            "rastrigin",
            _verdict_same_optimum(ma, mc, initial),
            _verdict_same_optimum.__doc__,
        ),
        faster_claim(exp, "Fig. 2", "fig2_fast", words["fast"], boot=True),
        divergence_claim(exp, words["div"], studies),
    ]
    return out + best_claims(exp, "Fig. 2")


def divergence_table(exp: Experiment) -> list[dict]:
    """Per configuration: runs that reached 1e-2 and later rose above 0.1."""
    a = exp.best("acreps")
    t_a = None
    if a is not None:  # a study may hold C-REPS alone (or be half finished)
        ea, ep_a = exp.curve(a)
        t_a = first_below(np.median(ea, 0), ep_a, CONVERGED)
    rows = []
    for r in exp.rows:
        err, ep = exp.curve(r)
        t = first_below(np.median(err, 0), ep, CONVERGED)
        rows.append(
            {
                "configuration": exp.describe(r),
                "method": r["method"],
                **{k: r[k] for k in exp.traced},
                "update_every": r["update_every"],
                "reach_1e-2_at": t,
                "fast": t is not None and t_a is not None and t <= t_a,
                "diverged": int(diverged(err).sum()),
                "n_runs": int(err.shape[0]),
            }
        )
    return rows


def divergence_summary(exp: Experiment) -> tuple[str, str, int]:
    """The divergence statistic of one grid, its verdict and its C-REPS run count."""
    rows = divergence_table(exp)
    frac = lambda rs: max((r["diverged"] / r["n_runs"] for r in rs), default=0.0)  # noqa: E731
    cr = [r for r in rows if r["method"] == "creps"]
    fast = [r for r in cr if r["fast"]]
    a = exp.describe(exp.best("acreps"))
    a_frac = next(r["diverged"] / r["n_runs"] for r in rows if r["configuration"] == a)
    ridge = exp.cfg.get("hyper", {}).get("ridge", exp.cfg["grid"].get("ridge", ["?"])[0])
    n_cr, n_ar = (
        sum(r["n_runs"] for r in cr),
        sum(r["n_runs"] for r in rows) - sum(r["n_runs"] for r in cr),
    )
    div_a = sum(r["diverged"] for r in rows if r["method"] == "acreps")
    stat = (
        f"ridge {ridge:g}: {len(fast)} C-REPS configurations as fast as aC-REPS's pick, "
        f"up to {frac(fast):.0%} of their runs diverge; all C-REPS "
        f"{sum(r['diverged'] for r in cr)}/{n_cr} runs, all aC-REPS {div_a}/{n_ar}, "
        f"aC-REPS's pick {a_frac:.0%}"
    )
    return stat, _verdict_diverge(frac(fast), frac(cr), a_frac), n_cr


def divergence_claim(exp: Experiment, paper: str, studies: Path | None) -> dict:
    """At the Rastrigin's own ridge (1e-10) and, where the study exists, at the authors'
    library's 1e-4: reproduced only if at both ridges, not reproduced if at neither,
    partly otherwise (a finding that holds at one ridge of two depends on the ridge;
    taking the better of the two would give the claim two chances)."""
    stat, verdict, n = divergence_summary(exp)
    source, with_study = "rastrigin", False
    if studies is not None and (studies / "rastrigin_ridge" / "manifest.json").exists():
        st = Experiment(studies / "rastrigin_ridge")
        if not st.missing():
            st_stat, st_verdict, st_n = divergence_summary(st)
            stat += f"; study rastrigin_ridge, {st_stat}"
            n += st_n
            source += ", studies/rastrigin_ridge"
            with_study = True
            verdict = _both_ridges(verdict, st_verdict)
    return claim(
        "Fig. 2",
        "fig2_diverge",
        paper,
        stat,
        f"count of runs that reach {CONVERGED:g} and later exceed {DIVERGED:g}",
        n,
        "every C-REPS configuration, at each ridge",
        source,
        verdict,
        _verdict_diverge.__doc__ + (" " + _both_ridges.__doc__ if with_study else ""),
    )


def _both_ridges(here: str, study: str) -> str:
    """With the study, each ridge (1e-10 here, 1e-4 in the study) is judged so: the
    verdict is that where both agree, partly where they differ."""
    return here if here == study else PARTLY


def wilcoxon_tables(
    exp: Experiment, method: str = "acreps", baseline: str = "creps"
) -> dict[str, list[dict]]:
    """Fig. 3(b)'s test of ``method`` against ``baseline`` at every grid cell: at the
    final episode, at chosen_at and over the last 2,000 episodes."""
    tables = {"final": [], "chosen_at": [], "last_2000": []}
    for r in exp.method_rows(method):
        other = next(
            (
                c
                for c in exp.method_rows(baseline)
                if c["update_every"] == r["update_every"] and all(c[k] == r[k] for k in exp.traced)
            ),
            None,
        )
        if other is None:
            continue
        ea, ep = exp.curve(r)
        ec, _ = exp.curve(other)
        i = results.chosen_index(ep, exp.cfg["chosen_at"])
        for name, (x, y) in {
            "final": (ea[:, -1], ec[:, -1]),
            "chosen_at": (ea[:, i], ec[:, i]),
            "last_2000": (window_mean(ea, ep), window_mean(ec, ep)),
        }.items():
            p = wilcoxon(x, y)
            tables[name].append(
                {
                    "update_every": r["update_every"],
                    **{k: r[k] for k in exp.traced},
                    "p_value": p,
                    "result": mark(p, x, y),
                    f"{method}_median": float(np.median(x)),
                    f"{baseline}_median": float(np.median(y)),
                    "episode": int(ep[-1] if name == "final" else ep[i])
                    if name != "last_2000"
                    else f"{int(ep[-1]) - LAST_WINDOW}-{int(ep[-1])}",
                }
            )
    return tables


def holm_worse(table: list[dict]) -> int:
    """Cells where aC-REPS is significantly worse after Holm's correction over the
    table (15 uncorrected tests at 0.05 give one false mark in about a third of
    tables where nothing differs)."""
    p = np.array([r["p_value"] for r in table])
    order = np.argsort(p)
    m = len(p)
    adjusted = np.maximum.accumulate((m - np.arange(m)) * p[order])
    significant = np.zeros(m, bool)
    significant[order] = adjusted < ALPHA
    return int(sum(s and r["result"] == "−" for s, r in zip(significant, table, strict=True)))


def marks(table: list[dict]) -> str:
    return "".join(r["result"] for r in table)


def _good_table(table: list[dict]) -> bool:
    m = [r["result"] for r in table]
    return bool(m) and "−" not in m and 2 * m.count("+") >= len(m)


def replicate_marks(exp: Experiment, studies: Path | None) -> str | None:
    """The same seeds and settings rerun in another sweep (the catapult_ridge study
    holds ridge 1e-4, σ0 = 2 at update every 200 in another batch of runs): where float32
    rounding differs with the batch shape, runs diverge from the first update and a mark
    near p = 0.05 can flip. Returns the two sets of marks side by side, and says where
    the rerun's arrays are bit-identical to the experiment's (then the matching marks
    are no independent check: at C-REPS solver version 4 on the CPU, 1,800 runs in one
    call gave the same arrays as 250)."""
    if studies is None or not (studies / "catapult_ridge" / "manifest.json").exists():
        return None
    hyper = exp.cfg.get("hyper", {})
    rep = Experiment(studies / "catapult_ridge")
    same = [
        r
        for r in rep.method_rows("acreps")
        if r["ridge"] == hyper.get("ridge")
        and r["ridge_constant"] == 1.0
        and r["sigma0"] == hyper.get("sigma0")
    ]
    if not same:
        return None
    eps = sorted(r["epsilon"] for r in same)
    mine, theirs = wilcoxon_tables(exp), wilcoxon_tables(rep)
    out = []
    for name in mine:
        pick = lambda t, keep: "".join(  # noqa: E731
            r["result"]
            for r in sorted(t, key=lambda r: r["epsilon"])
            if r["update_every"] == 200 and r["epsilon"] in eps and keep(r)
        )
        a = pick(mine[name], lambda r: True)
        b = pick(
            theirs[name],
            lambda r: (
                r["ridge"] == hyper.get("ridge")
                and r["ridge_constant"] == 1.0
                and r["sigma0"] == hyper.get("sigma0")
            ),
        )
        out.append(f"{name} `{a}` vs `{b}`")
    eps_text = ", ".join(f"{e:g}" for e in eps)
    exp_eps = {r["epsilon"] for r in exp.rows if r["update_every"] == 200}
    pairs = [
        (exp.array(r, "test_error"), rep.array(r, "test_error"))
        for r in [*same, *(r | {"method": "creps"} for r in same)]
        if (r["method"], 200) in exp.runs and (r["method"], 200) in rep.runs
        and r["epsilon"] in exp_eps
    ]  # fmt: skip
    identical = bool(pairs) and all(np.array_equal(a, b, equal_nan=True) for a, b in pairs)
    how = (
        "bit-identical arrays, so the same marks are no independent check"
        if identical
        else "same seeds"
    )
    return (
        f"rerun of update every 200, ε ∈ {{{eps_text}}} in another batch shape "
        f"(study catapult_ridge, {how}): " + "; ".join(out)
    )


def fig3_claims(root: Path, studies: Path | None = None) -> list[dict]:
    words_b = "aC-REPS is more robust with respect to the configuration: Wilcoxon "
    words_b += "signed-rank tests (Fig. 3b) show it better or not significantly different"
    words_c = "the best C-REPS configuration has some runs that do not improve beyond "
    words_c += "a moderate level; aC-REPS does not exhibit this problem (§4.2, Fig. 3c)"
    if not (root / "catapult" / "manifest.json").exists():
        return [
            not_tested("Fig. 3b", "fig3b_wilcoxon", words_b, "no catapult results"),
            not_tested("Fig. 3c", "fig3c_stall", words_c, "no catapult results"),
        ]
    exp = Experiment(root / "catapult")
    missing = exp.missing()
    if missing:
        return [
            not_tested("Fig. 3b", "fig3b_wilcoxon", words_b, missing),
            not_tested("Fig. 3c", "fig3c_stall", words_c, missing),
        ]
    tables = wilcoxon_tables(exp)
    n_good = sum(_good_table(t) for t in tables.values())
    counts = {name: {s: marks(t).count(s) for s in "+o−"} for name, t in tables.items()}
    stat = "; ".join(
        f"{name}: {c['+']} +, {c['o']} o, {c['−']} − ({holm_worse(tables[name])} − after Holm)"
        for name, c in counts.items()
    )
    n_cells = len(tables["final"])
    replicate = replicate_marks(exp, studies)
    if replicate:
        stat += "; " + replicate
    out = [
        claim(
            "Fig. 3b",
            "fig3b_wilcoxon",
            words_b,
            stat,
            "paired Wilcoxon per configuration, p < 0.05",
            n_cells,
            "every (update_every, ε)",
            "catapult",
            _verdict_tables(n_good),
            _verdict_tables.__doc__,
        )
    ]
    a, c = exp.best("acreps"), exp.best("creps")
    ea, _ = exp.curve(a)
    ec, _ = exp.curve(c)
    level = 2 * float(np.median(np.concatenate([ea[:, -1], ec[:, -1]])))
    stall_a, stall_c = ea[:, -1] > level, ec[:, -1] > level
    n_a, n_c = int(stall_a.sum()), int(stall_c.sum())
    R = ea.shape[0]
    only_c, only_a = int(np.sum(stall_c & ~stall_a)), int(np.sum(stall_a & ~stall_c))
    p = (
        float(stats.binomtest(only_c, only_c + only_a, 0.5, "greater").pvalue)
        if only_c + only_a
        else 1.0
    )
    out.append(
        claim(
            "Fig. 3c",
            "fig3c_stall",
            words_c,
            f"runs whose final error exceeds twice the pooled median ({level:.3g}): "
            f"C-REPS {n_c} of {R}, aC-REPS {n_a} of {R}",
            f"exact McNemar (one-sided, {only_c} C-REPS-only vs {only_a} aC-REPS-only) {fmt_p(p)}",
            2 * R,
            f"{exp.describe(a)} vs {exp.describe(c)}",
            "catapult",
            _verdict_stall(n_c, n_a, p),
            _verdict_stall.__doc__,
            pairs=R,
        )
    )
    return out + best_claims(exp, "Fig. 3")


def fig4_claims(root: Path) -> list[dict]:
    words = "aC-REPS learns good policies fast and reliably; C-REPS is slower and less "
    words += "reliable (§4.3, Fig. 4b)"
    if not (root / "arm" / "manifest.json").exists():
        return [not_tested("Fig. 4", "fig4_arm", words, "no arm results")]
    exp = Experiment(root / "arm")
    missing = exp.missing()
    if missing:
        return [not_tested("Fig. 4", "fig4_arm", words, missing)] + [
            not_tested("Fig. 4", f"best_arm_{m}", f"the best {label} configuration", missing)
            for m, label in (("creps", "C-REPS"), ("acreps", "aC-REPS"))
        ]
    a, c = exp.best("acreps"), exp.best("creps")
    x, y = _per_run_auc(exp, a), _per_run_auc(exp, c)
    p_auc = wilcoxon(x, y)
    ea, _ = exp.curve(a)
    ec, _ = exp.curve(c)
    p_final = wilcoxon(ea[:, -1], ec[:, -1])
    rng = np.random.default_rng(results.BOOT_SEED)
    idx = rng.integers(0, ea.shape[0], (2000, ea.shape[0]))
    iqr = lambda v: np.subtract(*np.percentile(v, [75, 25], axis=-1))  # noqa: E731
    d_iqr = iqr(ea[idx, -1]) - iqr(ec[idx, -1])
    lo, hi = np.percentile(d_iqr, [2.5, 97.5])
    ok = [
        p_auc < ALPHA and np.median(x - y) < 0,
        p_final < ALPHA and np.median(ea[:, -1] - ec[:, -1]) < 0,
        hi < 0,
    ]
    return [
        claim(
            "Fig. 4",
            "fig4_arm",
            words,
            f"median final landing error aC-REPS {np.median(ea[:, -1]):.3g} m, C-REPS "
            f"{np.median(ec[:, -1]):.3g} m; per-run log-area up to {exp.cfg['chosen_at']:,}: "
            f"{np.median(x):.3g} vs {np.median(y):.3g}; IQR of the final error "
            f"{iqr(ea[:, -1]):.3g} vs {iqr(ec[:, -1]):.3g} m",
            f"Wilcoxon log-area {fmt_p(p_auc)}, final {fmt_p(p_final)}; bootstrap 95 % CI of "
            f"the IQR difference [{lo:.3g}, {hi:.3g}]",
            ea.shape[0],
            f"{exp.describe(a)} vs {exp.describe(c)}",
            "arm",
            _verdict_arm(sum(ok)),
            _verdict_arm.__doc__,
            pairs=ea.shape[0],
        ),
        *best_claims(exp, "Fig. 4"),
    ]


def region_errors(folder: Path, arr: dict) -> dict[str, np.ndarray]:
    """Per run: the mean final error over the test contexts of each region."""
    s = results.load_npz(folder / "test_contexts.npz")["s"][:, 0]
    fe = arr["final_context_errors"][0]
    out = {}
    for name, (lo, hi, kind) in REGIONS.items():
        inside = (s >= lo if kind[0] == "[" else s > lo) & (s <= hi if kind[1] == "]" else s < hi)
        out[name] = fe[:, inside].mean(axis=1)
    return out


def active_comparison(folder: Path) -> dict | None:
    """Fig. 5's statistics for one results folder (active vs round robin)."""
    if not (folder / "manifest.json").exists():
        return None
    manifest, runs = results.load_runs(folder)
    act = next((v for (m, _), v in runs.items() if m.endswith("+active")), None)
    rr = next((v for (m, _), v in runs.items() if m.endswith("+round_robin")), None)
    if act is None or rr is None:
        return None
    out = {"n": int(act["test_error"].shape[1]), "points": []}
    traced = [k for k in manifest["config"]["grid"] if k != "update_every"]
    for g in range(act["test_error"].shape[0]):
        ea, er, ep = act["test_error"][g], rr["test_error"][g], act["episodes"]
        early = results.chosen_index(ep, 1000)
        point = {k: float(act[k][g]) for k in traced}
        point["early"] = (float(ea[:, early].mean()), float(er[:, early].mean()))
        point["early_p"] = wilcoxon(ea[:, early], er[:, early])
        point["early_episode"] = int(ep[early])
        point["final"] = (float(ea[:, -1].mean()), float(er[:, -1].mean()))
        point["final_se"] = (
            float(ea[:, -1].std(ddof=1) / np.sqrt(len(ea))),
            float(er[:, -1].std(ddof=1) / np.sqrt(len(er))),
        )
        point["final_p"] = wilcoxon(ea[:, -1], er[:, -1])
        point["final_diff"] = float(np.median(ea[:, -1] - er[:, -1]))
        wa, wr = window_mean(ea, ep), window_mean(er, ep)
        point["last_2000"] = (float(wa.mean()), float(wr.mean()))
        point["last_2000_p"] = wilcoxon(wa, wr)
        sub = {k: v[g : g + 1] for k, v in act.items() if k == "final_context_errors"}
        reg_a = region_errors(folder, sub)
        reg_r = region_errors(
            folder, {"final_context_errors": rr["final_context_errors"][g : g + 1]}
        )
        # "primarily behind the hill": the gain inside [5, 7] against the gain outside
        s_ctx = results.load_npz(folder / "test_contexts.npz")["s"][:, 0]
        hill = (s_ctx >= 5) & (s_ctx <= 7)
        fa, fr = act["final_context_errors"][g], rr["final_context_errors"][g]
        gain_in = fr[:, hill].mean(1) - fa[:, hill].mean(1)
        gain_out = fr[:, ~hill].mean(1) - fa[:, ~hill].mean(1)
        point["hill_diff"] = float(np.median(-gain_in))
        point["primarily"] = (float(np.median(gain_in - gain_out)), wilcoxon(gain_in, gain_out))
        point["regions"] = {
            name: (
                float(reg_a[name].mean()),
                float(reg_r[name].mean()),
                wilcoxon(reg_a[name], reg_r[name]),
            )
            for name in REGIONS
        }
        if "rho_positive" in act:
            rho = act["rho_positive"][g].mean(axis=0)  # [U]
            point["rho_positive"] = [float(v) for v in rho[:5]] + [float(rho[2:].mean())]
            counts = act["arm_counts"][g].sum(axis=(0, 1))  # [K]
            point["arm_share"] = (counts / counts.sum()).tolist()
        out["points"].append(point)
    out["provenance"] = results.provenance(manifest)
    return out


def fig5_claims(root: Path, studies: Path | None) -> list[dict]:
    words = {
        "early": "initially, both approaches perform about equal (§5)",
        "long": "in the long run, active context selection learns slightly better policies",
        "hill": "these policies are better primarily in the more difficult contexts "
        "behind the hill (s ∈ [5, 7])",
    }
    comp = active_comparison(root / "catapult_active")
    if comp is None:
        return [
            not_tested("Fig. 5", f"fig5_{k}", w, "no catapult_active results")
            for k, w in words.items()
        ]
    pt, n = comp["points"][0], comp["n"]
    cfg = "C-REPS (update every 200, ε = 2), D-UCB (γ = 0.99, B = 10, ξ = 1e-4) vs round robin"
    hill = pt["regions"]["[5, 7]"]
    return [
        claim(
            "Fig. 5",
            "fig5_early",
            words["early"],
            f"mean error at {pt['early_episode']:,} episodes: active {pt['early'][0]:.3f}, "
            f"round robin {pt['early'][1]:.3f}",
            f"Wilcoxon {fmt_p(pt['early_p'])}",
            n,
            cfg,
            "catapult_active",
            _verdict_equal(pt["early_p"]),
            _verdict_equal.__doc__,
            pairs=n,
        ),
        claim(
            "Fig. 5",
            "fig5_long",
            words["long"],
            f"final mean error active {pt['final'][0]:.3f} ± {pt['final_se'][0]:.3f}, round "
            f"robin {pt['final'][1]:.3f} ± {pt['final_se'][1]:.3f}; last 2,000 episodes "
            f"{pt['last_2000'][0]:.3f} vs {pt['last_2000'][1]:.3f} ({fmt_p(pt['last_2000_p'])})",
            f"Wilcoxon {fmt_p(pt['final_p'])}",
            n,
            cfg,
            "catapult_active",
            _verdict_better(pt["final_p"], pt["final_diff"]),
            _verdict_better.__doc__,
            pairs=n,
        ),
        claim(
            "Fig. 5",
            "fig5_hill",
            words["hill"],
            f"final error over s ∈ [5, 7]: active {hill[0]:.3f}, round robin {hill[1]:.3f}; "
            + ", ".join(
                f"{k}: {v[0]:.3f} vs {v[1]:.3f} ({fmt_p(v[2])})"
                for k, v in pt["regions"].items()
                if k != "[5, 7]"
            ),
            f"Wilcoxon {fmt_p(hill[2])}; primarily there: the gain inside [5, 7] minus "
            f"the gain outside, median {pt['primarily'][0]:.3f} ({fmt_p(pt['primarily'][1])})",
            n,
            cfg,
            "catapult_active",
            _verdict_hill(hill[2], pt["hill_diff"], *pt["primarily"]),
            _verdict_hill.__doc__,
            pairs=n,
        ),
    ]


# --- studies ------------------------------------------------------------------------


FIG5_STUDIES = {
    "catapult_active": "the paper's protocol (monotonic progress over V̂)",
    "fig5_one_step": "1-step progress (r − the last reward in the context)",
    "fig5_best_reward": "monotonic progress over the best reward so far (no PUBSVE)",
    "fig5_penalty01": "velocity penalty 0.1 (the authors' library)",
    "fig5_gamma": "PUBSVE kernel width γ (0: the rule 10·d̄)",
    "fig5_bonus": "D-UCB's reward bound B (its exploration bonus ∝ B)",
}


def fig5_study_rows(root: Path, studies: Path | None) -> list[dict]:
    rows = []
    for name, what in FIG5_STUDIES.items():
        folder = root / name if name == "catapult_active" else (studies or root) / name
        comp = active_comparison(folder)
        if comp is None:
            continue
        for pt in comp["points"]:
            extra = {k: v for k, v in pt.items() if k in ("gamma", "ducb_B")}
            label = {"gamma": "γ", "ducb_B": "B"}
            rows.append(
                {
                    "study": name,
                    "variant": what + "".join(f", {label[k]} = {v:g}" for k, v in extra.items()),
                    "n": comp["n"],
                    "final_active": pt["final"][0],
                    "final_round_robin": pt["final"][1],
                    "final_p": pt["final_p"],
                    "hill_active": pt["regions"]["[5, 7]"][0],
                    "hill_round_robin": pt["regions"]["[5, 7]"][1],
                    "hill_p": pt["regions"]["[5, 7]"][2],
                    "rho_positive": pt.get("rho_positive"),
                    "arm_share": pt.get("arm_share"),
                    "source": results.provenance_line(comp["provenance"]),
                    # runs per call of the round robin's sweep (its rounding; docs/sweeps.md)
                    "round_robin_batch": _batch_of(folder, "creps+round_robin__ue200.npz"),
                }
            )
    return rows


def _batch_of(folder: Path, name: str) -> int | None:
    entry = results.load_json(folder / "manifest.json").get("configurations", {}).get(name, {})
    return entry.get("n_runs_total")


def _fig5_round_robin_note(rows: list[dict]) -> str | None:
    """Where one round-robin configuration (every variant but the velocity penalty
    leaves it unchanged) reads differently between rows, say why: its sweeps ran other
    batches of runs."""
    same = [r for r in rows if r["study"] != "fig5_penalty01"]
    by_value: dict[str, set] = {}
    for r in same:
        by_value.setdefault(f"{r['final_round_robin']:.3f}", set()).add(r["round_robin_batch"])
    batches = list(by_value.values())
    # only where the values split along the batch sizes (recorded, and different)
    if (
        len(by_value) < 2
        or None in set().union(*batches)
        or any(a & b for i, a in enumerate(batches) for b in batches[i + 1 :])
    ):
        return None
    reads = "; ".join(
        f"{v} in sweeps of {', '.join(str(b) for b in sorted(bs))} runs a call"
        for v, bs in by_value.items()
    )
    return (
        "The round robin is the same configuration and seeds in every row but the velocity "
        f"penalty's. Its final error reads {reads}: float32 rounding differs with the batch "
        "shape and grows into other runs (docs/sweeps.md), so a difference of that size "
        "between two rows is the spread of a rerun, and the p-values of rows with the same "
        "active runs move with it."
    )


def ridge_study_rows(studies: Path | None) -> list[dict]:
    """Catapult at update every 200: medians at 7,400 and 15,000 and the three tables,
    per (ridge, ridge_constant, σ0)."""
    if studies is None or not (studies / "catapult_ridge" / "manifest.json").exists():
        return []
    exp = Experiment(studies / "catapult_ridge")
    tables = wilcoxon_tables(exp)
    out = []
    keys = sorted({(r["ridge"], r["ridge_constant"], r["sigma0"]) for r in exp.rows})
    point = lambda r: (r["ridge"], r["ridge_constant"], r["sigma0"])  # noqa: E731
    for ridge, rc, s0 in keys:
        row = {"ridge": ridge, "ridge_constant": rc, "sigma0": s0}
        for method in ("creps", "acreps"):
            for r in exp.method_rows(method):
                if point(r) != (ridge, rc, s0):
                    continue
                row[f"{method}_eps{r['epsilon']:g}"] = (r["chosen_median"], r["final_median"])
        for name, t in tables.items():
            mine = [r for r in t if point(r) == (ridge, rc, s0)]
            row[name] = marks(sorted(mine, key=lambda r: r["epsilon"]))
        out.append(row)
    return out


def arm_study_rows(studies: Path | None) -> list[dict]:
    if studies is None or not (studies / "arm_sigma" / "manifest.json").exists():
        return []
    exp = Experiment(studies / "arm_sigma")
    out = []
    for r in exp.rows:
        ess, tr = exp.array(r, "ess"), exp.array(r, "trace_sigma")
        out.append(
            {
                "method": r["method"],
                "epsilon": r["epsilon"],
                "sigma0": r["sigma0"],
                "median_7500": r["chosen_median"],
                "q25": r["chosen_q25"],
                "q75": r["chosen_q75"],
                "ess_first": float(np.median(ess[:, 0])),
                "ess_median": float(np.median(ess)),
                "trace_sigma_final": float(np.median(tr[:, -1])),
                "best_for_sigma0": False,
            }
        )
    for m in ("creps", "acreps"):
        for s0 in {r["sigma0"] for r in out}:
            mine = [r for r in out if r["method"] == m and r["sigma0"] == s0]
            min(mine, key=lambda r: r["median_7500"])["best_for_sigma0"] = True
    return out


# --- writing ------------------------------------------------------------------------


def build(root: Path, studies: Path | None = None) -> dict:
    """Every claim, table and provenance of one results root, as plain data."""
    root = Path(root)
    if studies is None and (root / "studies").is_dir():
        studies = root / "studies"
    claims = fig1_claims(root) + fig2_claims(root, studies) + fig3_claims(root, studies)
    claims += fig4_claims(root) + fig5_claims(root, studies)
    from jcps import report_outlook, report_selection  # they build on this module

    claims += report_outlook.claims(root) + report_selection.claims(root)
    sources = {}
    outlook = [f"{env}_cmaes" for env in report_outlook.ENVS] + list(report_selection.FOLDERS)
    for name in ("rastrigin", "catapult", "arm", "catapult_active", *outlook):
        if (root / name / "manifest.json").exists():
            sources[name] = results.provenance(results.load_json(root / name / "manifest.json"))
    if studies is not None:
        for f in sorted(studies.glob("*/manifest.json")):
            sources[f"studies/{f.parent.name}"] = results.provenance(results.load_json(f))
    tables = {}
    if (root / "catapult" / "manifest.json").exists():
        tables["catapult_wilcoxon"] = wilcoxon_tables(Experiment(root / "catapult"))
    if (root / "rastrigin" / "manifest.json").exists():
        tables["rastrigin_divergence"] = divergence_table(Experiment(root / "rastrigin"))
    for name in ("rastrigin", "catapult", "arm"):
        if (root / name / "manifest.json").exists():
            tables[f"{name}_selection"] = Experiment(root / name).rows
    tables["fig5_studies"] = fig5_study_rows(root, studies)
    tables["catapult_ridge"] = ridge_study_rows(studies)
    tables["arm_sigma"] = arm_study_rows(studies)
    tables["outlook"] = report_outlook.tables(root)
    tables["continuous_selection"] = report_selection.tables(root)
    return {"root": str(root), "claims": claims, "sources": sources, "tables": tables}


def _md_table(header: list[str], rows: list[list]) -> list[str]:
    esc = lambda x: str(x).replace("|", "\\|").replace("\n", " ")  # noqa: E731
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]


def markdown(rep: dict) -> str:
    """The report as Markdown: the claim table first, then the evidence."""
    return "\n".join(_md_claims(rep) + _md_tables(rep["tables"])) + "\n"


def _md_claims(rep: dict) -> list[str]:
    """The claim table, the rules and the provenance."""
    lines = [
        f"# Reproduction report: {rep['root']}",
        "",
        "Generated by `python -m jcps.report` from the stored arrays; every number below is "
        "computed, none typed. Tests are paired (the runs of a sweep share seeds): "
        "Wilcoxon signed-rank, two-sided, p < 0.05; p ≥ 0.05 is no detectable difference. "
        "Each verdict's rule is in the section below the table and in `jcps/report.py`.",
        "",
        "## Claims",
        "",
    ]
    lines += _md_table(
        ["figure", "claim (the paper's words)", "statistic", "test", "n", "verdict"],
        [
            [
                f'<a id="{c["id"]}"></a>{c["figure"]}',
                c["paper"],
                c["statistic"],
                c["test"],
                c["n"],
                f"**{c['verdict']}**",
            ]
            for c in rep["claims"]
        ],
    )
    lines += ["", "## Configurations and rules", ""]
    lines += _md_table(
        ["id", "configuration", "source", "rule"],
        [
            [c["id"], c["configuration"], c["source"], " ".join(c["rule"].split())]
            for c in rep["claims"]
        ],
    )
    lines += ["", "## Provenance", ""]
    lines += _md_table(
        ["results", "where they come from"],
        [[k, results.provenance_line(v)] for k, v in rep["sources"].items()],
    )
    return lines


def _md_tables(t: dict) -> list[str]:
    """The evidence tables that the report has."""
    from jcps import report_outlook, report_selection

    out = _md_wilcoxon(t) + _md_selection(t) + _md_fig5(t) + _md_studies(t)
    out += report_outlook.markdown(t.get("outlook", {}))
    return out + report_selection.markdown(t.get("continuous_selection", {}))


def _md_wilcoxon(t: dict) -> list[str]:
    lines = []
    if "catapult_wilcoxon" in t:
        lines += ["", "## Fig. 3(b): the Wilcoxon tables (aC-REPS vs C-REPS)", ""]
        for name, table in t["catapult_wilcoxon"].items():
            ues = sorted({r["update_every"] for r in table})
            lines.append(
                f"**{name}**: "
                + "; ".join(
                    f"update every {ue}: `{marks([r for r in table if r['update_every'] == ue])}`"
                    for ue in ues
                )
                + " (ε ascending)"
            )
            lines.append("")
    return lines


def _md_selection(t: dict) -> list[str]:
    lines = []
    for name in ("rastrigin", "catapult", "arm"):
        rows = t.get(f"{name}_selection")
        if not rows:
            continue
        lines += ["", f"## {name}: the selection protocol", ""]
        lines += _md_table(
            [
                "method",
                "update_every",
                "ε",
                "episode",
                "median",
                "95 % CI",
                "log-area",
                "tied",
                "pick",
            ],
            [
                [
                    r["method"],
                    r["update_every"],
                    fmt(r.get("epsilon")),
                    f"{r['chosen_at']:,}",
                    fmt(r["chosen_median"]),
                    f"[{fmt(r['chosen_ci_low'])}, {fmt(r['chosen_ci_high'])}]",
                    fmt(r["log_auc"]),
                    "yes" if r["tied"] else "",
                    "**pick**" if r["best"] else "",
                ]
                for r in rows
            ],
        )
    if t.get("rastrigin_divergence"):
        lines += ["", "## Fig. 2: diverging runs per configuration (reach 1e-2, then > 0.1)", ""]
        lines += _md_table(
            ["configuration", "median < 1e-2 at", "as fast as aC-REPS", "diverged"],
            [
                [
                    r["configuration"],
                    fmt(r["reach_1e-2_at"]),
                    "yes" if r["fast"] else "",
                    f"{r['diverged']}/{r['n_runs']}",
                ]
                for r in t["rastrigin_divergence"]
            ],
        )
    return lines


def _md_fig5(t: dict) -> list[str]:
    lines = []
    if t.get("fig5_studies"):
        lines += ["", "## Fig. 5: what drives the bandit, and its variants", ""]
        lines += _md_table(
            [
                "variant",
                "final: active / round robin",
                "p",
                "s ∈ [5, 7]: active / rr",
                "p",
                "ρ > 0 (updates 1-5; 3+)",
            ],
            [
                [
                    r["variant"],
                    f"{r['final_active']:.3f} / {r['final_round_robin']:.3f}",
                    fmt(r["final_p"], 2),
                    f"{r['hill_active']:.3f} / {r['hill_round_robin']:.3f}",
                    fmt(r["hill_p"], 2),
                    "unrecorded"
                    if r["rho_positive"] is None
                    else ", ".join(f"{v:.1%}" for v in r["rho_positive"][:5])
                    + f"; {r['rho_positive'][5]:.2%}",
                ]
                for r in t["fig5_studies"]
            ],
        )
        if note := _fig5_round_robin_note(t["fig5_studies"]):
            lines += ["", note]
    return lines


def _md_studies(t: dict) -> list[str]:
    lines = []
    if t.get("catapult_ridge"):
        lines += ["", "## Catapult at update every 200: ridge, ridge on the constant, σ0", ""]
        lines += _md_table(
            [
                "ridge",
                "ridge_constant",
                "σ0",
                "C-REPS ε=0.5/1/2: median @7,400 → @15,000",
                "aC-REPS",
                "marks final",
                "@chosen",
                "last 2,000",
            ],
            [
                [
                    fmt(r["ridge"]),
                    fmt(r["ridge_constant"]),
                    fmt(r["sigma0"]),
                    ", ".join(
                        f"{v[0]:.3f}→{v[1]:.3f}" for k, v in r.items() if k.startswith("creps_eps")
                    ),
                    ", ".join(
                        f"{v[0]:.3f}→{v[1]:.3f}" for k, v in r.items() if k.startswith("acreps_eps")
                    ),
                    f"`{r['final']}`",
                    f"`{r['chosen_at']}`",
                    f"`{r['last_2000']}`",
                ]
                for r in t["catapult_ridge"]
            ],
        )
    if t.get("arm_sigma"):
        lines += ["", "## Arm: ε × σ0 at update every 100 (median landing error at 7,500)", ""]
        lines += _md_table(
            [
                "method",
                "ε",
                "σ0",
                "median (q25–q75) m",
                "ESS first / median",
                "trace Σ final",
                "best ε for σ0",
            ],
            [
                [
                    r["method"],
                    fmt(r["epsilon"]),
                    fmt(r["sigma0"]),
                    f"{r['median_7500']:.3f} ({r['q25']:.3f}–{r['q75']:.3f})",
                    f"{r['ess_first']:.1f} / {r['ess_median']:.1f}",
                    fmt(r["trace_sigma_final"]),
                    "yes" if r["best_for_sigma0"] else "",
                ]
                for r in t["arm_sigma"]
            ],
        )
    return lines


def write(root: Path, studies: Path | None = None) -> tuple[Path, Path]:
    """Build the report of ``root`` and write ``report.md`` and ``report.json`` there."""
    root = Path(root)
    rep = build(root, studies)
    results.save_json(root / "report.json", rep)
    results.atomic_write_bytes(root / "report.md", markdown(rep).encode())
    return root / "report.md", root / "report.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m jcps.report",
        description="Test every claim of the paper on a results root (results/quick, "
        "results/paper) and write report.md and report.json there.",
    )
    parser.add_argument("results", help="the results root (holds rastrigin/, catapult/, ...)")
    parser.add_argument("--studies", help="the studies folder (default RESULTS/studies)")
    args = parser.parse_args(argv)
    root = Path(args.results)
    if not root.is_dir():
        print(f"error: {root} is not a folder", file=sys.stderr)
        return 2
    md, js = write(root, Path(args.studies) if args.studies else None)
    rep = results.load_json(js)
    for c in rep["claims"]:
        print(f"{c['figure']:8} {c['id']:22} {c['verdict']}")
    print(f"wrote {md} and {js}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
