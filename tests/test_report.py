"""The reproduction report: verdict rules on planted differences, its statistics
recomputed independently from the committed arrays, and no JAX."""

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from jcps.experiment import results
from jcps.paper import report, studies, verdicts

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "results" / "paper"


@pytest.fixture(scope="module")
def paper_report():
    """The committed paper results' report, built once for the tests that read it."""
    return report.build(PAPER)


def write_folder(
    folder, env, methods, ues, eps, errors, contexts=None, context_errors=None, n_episodes=1000,
    step=None,
):  # fmt: skip
    """A results folder in the sweep's format, from ``errors(method, ue, j) -> [R, T]``."""
    n_runs = errors(methods[0], ues[0], 0).shape[0]
    manifest = {
        "config": {
            "name": folder.name,
            "env": env,
            "methods": methods,
            "n_runs": n_runs,
            "n_episodes": n_episodes,
            "chosen_at": n_episodes // 2,
            "dtype": "float32",
            "grid": {"update_every": ues, "epsilon": eps},
            "profile": "test",
            "paper_scale": False,
        },
        "git_commit": "0" * 40,
        "configurations": {},
    }
    for m in methods:
        for ue in ues:
            err = np.stack([errors(m, ue, j) for j in range(len(eps))])
            arrays = {
                "test_error": err,
                "episodes": np.arange(err.shape[-1]) * (step or n_episodes // (err.shape[-1] - 1)),
                "epsilon": np.asarray(eps, float),
            }
            if context_errors is not None:
                arrays["final_context_errors"] = np.stack(
                    [context_errors(m, j) for j in range(len(eps))]
                )
            results.save_npz(folder / results.config_file(m, ue), **arrays)
            manifest["configurations"][results.config_file(m, ue)] = {"device": "test"}
    if contexts is not None:
        results.save_npz(folder / "test_contexts.npz", s=contexts[:, None], V=0 * contexts)
    results.save_json(folder / "manifest.json", manifest)


def catapult_like(tmp_path, shift):
    """aC-REPS = C-REPS + shift[ue][ε] + noise, on 30 paired runs."""
    rng = np.random.default_rng(1)
    base = rng.uniform(0.5, 1.5, (30, 11)) * np.linspace(2, 1, 11)

    def errors(m, ue, j):
        noise = np.random.default_rng(ue * 10 + j).normal(0, 0.02, base.shape)
        return base + noise + (shift[ue][j] if m == "acreps" else 0.0)

    write_folder(
        tmp_path / "catapult", "catapult", ["creps", "acreps"], [100, 200], [1.0, 2.0], errors
    )
    return report.Experiment(tmp_path / "catapult")


def test_wilcoxon_tables_find_planted_differences(tmp_path):
    exp = catapult_like(tmp_path, {100: [-0.3, 0.0], 200: [0.3, -0.3]})
    tables = report.wilcoxon_tables(exp)
    for name in ("final", "chosen_at", "last_2000"):
        assert report.marks(tables[name]) == "+o−+", name
    assert report.fig3_claims(tmp_path)[0]["verdict"] == report.NOT_REPRODUCED


def test_an_all_better_table_is_reproduced(tmp_path):
    catapult_like(tmp_path, {100: [-0.3, -0.3], 200: [-0.3, -0.3]})
    assert report.fig3_claims(tmp_path)[0]["verdict"] == report.REPRODUCED


@pytest.mark.parametrize(
    "gain, everywhere, n, verdict",
    [
        (0.3, 0.0, 100, report.REPRODUCED),
        (0.0, 0.0, 100, report.NOT_REPRODUCED),
        (0.3, 0.3, 100, report.PARTLY),  # better behind the hill, but not primarily there
        (0.3, 0.0, 5, report.NOT_TESTED),  # five pairs cannot reach p < 0.05
    ],
)
def test_fig5_verdict_follows_a_planted_gain_behind_the_hill(
    tmp_path, gain, everywhere, n, verdict
):
    s = np.linspace(2, 10, 51)
    hill = (s >= 5) & (s <= 7)
    base = np.random.default_rng(0).uniform(0.2, 1.2, (n, 51))

    def context_errors(m, j):
        noise = np.random.default_rng(7 if m.endswith("active") else 8).normal(0, 0.05, base.shape)
        planted = gain * hill + everywhere * ~hill
        return base + noise - (planted if m.endswith("active") else 0.0)

    def errors(m, ue, j):
        return np.repeat(context_errors(m, j).mean(1, keepdims=True), 6, axis=1)

    write_folder(
        tmp_path / "catapult_active",
        "catapult",
        ["creps+round_robin", "creps+active"],
        [200],
        [2.0],
        errors,
        contexts=s,
        context_errors=context_errors,
    )
    claims = {c["id"]: c for c in report.fig5_claims(tmp_path, None)}
    assert claims["fig5_hill"]["verdict"] == verdict


def test_the_three_tables_see_a_difference_planted_late(tmp_path):
    """ε = 1: aC-REPS better only after the selection episode: "+" at the final episode
    and over the last 2,000 episodes, "o" at chosen_at (3,900: evaluations every 300 do
    not fall on 4,000). ε = 2: better only at the 3,900 evaluation: "+" there alone."""
    rng = np.random.default_rng(2)
    T = 27  # evaluations at 0, 300, ..., 7,800 of 8,000 episodes
    base = rng.uniform(0.5, 1.5, (30, 1)) * np.ones((30, T))
    late = np.arange(T) * 300 > 4000

    def errors(m, ue, j):
        noise = np.random.default_rng(ue + j).normal(0, 0.02, base.shape)
        shift = {0: -0.3 * late, 1: np.where(np.arange(T) == 13, -0.3, 0.0)}[j]
        return base + noise + (shift if m == "acreps" else 0.0)

    write_folder(
        tmp_path / "catapult", "catapult", ["creps", "acreps"], [300], [1.0, 2.0], errors,
        n_episodes=8000, step=300,
    )  # fmt: skip
    exp = report.Experiment(tmp_path / "catapult")
    assert exp.rows[0]["chosen_at"] == 3900
    tables = report.wilcoxon_tables(exp)
    assert report.marks(tables["final"]) == "+o"
    assert report.marks(tables["chosen_at"]) == "o+"
    assert report.marks(tables["last_2000"]) == "+o"


def test_a_half_finished_grid_is_not_tested_rather_than_a_crash(tmp_path):
    rng = np.random.default_rng(3)
    write_folder(
        tmp_path / "arm", "arm", ["creps"], [100], [1.0], lambda m, ue, j: rng.uniform(size=(8, 6))
    )
    manifest = results.load_json(tmp_path / "arm" / "manifest.json")
    manifest["config"]["methods"] = ["creps", "acreps"]  # aC-REPS has not run yet
    results.save_json(tmp_path / "arm" / "manifest.json", manifest)
    claims = report.fig4_claims(tmp_path)
    assert [c["id"] for c in claims] == ["fig4_arm", "best_arm_creps", "best_arm_acreps"]
    assert all(c["verdict"] == report.NOT_TESTED for c in claims)
    assert "no acreps results" in claims[0]["rule"]


def test_select_picks_the_planted_best_and_breaks_ties_by_area():
    rng = np.random.default_rng(0)
    ep = np.arange(11) * 100
    slow = np.tile(np.geomspace(1, 1e-3, 11), (40, 1)) * rng.uniform(0.9, 1.1, (40, 1))
    fast = slow.copy()
    fast[:, 1:6] /= 100  # the same end, lower errors sooner
    worse = slow * 10
    sel = results.select([(worse, ep), (slow, ep), (fast, ep)], 1000)
    assert not sel["tied"][0] and sel["tied"][1] and sel["tied"][2]
    assert sel["pick"] == 2
    assert results.pick_stability([(worse, ep), (slow, ep), (fast, ep)], 1000, 20, 50) == 1.0


def test_divergence_counts_runs_that_reach_the_optimum_and_rise_again():
    err = np.array([[1, 1e-3, 0.5, 1e-3], [1, 1e-3, 1e-3, 1e-3], [1, 0.05, 0.5, 0.5]])
    assert report.diverged(err).tolist() == [True, False, False]


@pytest.mark.skipif(
    not (PAPER / "studies" / "catapult_ridge" / "manifest.json").exists()
    or not (PAPER / "catapult" / "manifest.json").exists(),
    reason="no results",
)
def test_the_replicate_says_whether_its_arrays_are_the_experiments():
    """Fig. 3(b)'s rerun in another batch shape is an independent check only where its
    arrays differ: the report says which, checked here on the raw files."""
    text = report.replicate_marks(report.Experiment(PAPER / "catapult"), PAPER / "studies")
    same = True
    for method in ("creps", "acreps"):
        a = np.load(PAPER / "studies" / "catapult_ridge" / f"{method}__ue200.npz")
        b = np.load(PAPER / "catapult" / f"{method}__ue200.npz")
        for e in (0.5, 1.0, 2.0):
            i = np.flatnonzero(
                (a["ridge"] == 1e-4)
                & (a["ridge_constant"] == 1.0)
                & (a["sigma0"] == 2.0)
                & (a["epsilon"] == e)
            )[0]
            j = np.flatnonzero(b["epsilon"] == e)[0]
            same &= np.array_equal(a["test_error"][i], b["test_error"][j])
    assert ("bit-identical arrays" in text) == bool(same)


@pytest.mark.skipif(not (PAPER / "catapult" / "manifest.json").exists(), reason="no results")
@pytest.mark.slow  # the whole paper report from the stored arrays (about 2 min)
def test_report_statistics_agree_with_an_independent_recomputation(paper_report):
    rep = paper_report
    # Fig. 3(b), final episode: SciPy on the raw arrays, cell by cell.
    for row in rep["tables"]["catapult_wilcoxon"]["final"]:
        ue, e = row["update_every"], row["epsilon"]
        a = np.load(PAPER / "catapult" / f"acreps__ue{ue}.npz")
        c = np.load(PAPER / "catapult" / f"creps__ue{ue}.npz")
        j = int(np.flatnonzero(a["epsilon"] == e)[0])
        x, y = a["test_error"][j, :, -1], c["test_error"][j, :, -1]
        assert row["p_value"] == pytest.approx(stats.wilcoxon(x, y).pvalue, rel=1e-12)
        assert row["acreps_median"] == pytest.approx(float(np.median(x)), rel=1e-12)
    # The selection table's medians at the chosen episode.
    for row in rep["tables"]["catapult_selection"]:
        arr = np.load(PAPER / "catapult" / f"{row['method']}__ue{row['update_every']}.npz")
        j = int(np.flatnonzero(arr["epsilon"] == row["epsilon"])[0])
        i = int(np.flatnonzero(arr["episodes"] <= 7500)[-1])
        assert row["chosen_median"] == pytest.approx(float(np.median(arr["test_error"][j, :, i])))
    # Fig. 5: final means and the paired test, on the primary data (3,000 runs if there)
    if (PAPER / "catapult_active" / "manifest.json").exists():
        src = _fig5_primary()
        act = np.load(src / "creps+active__ue200.npz")["test_error"][0, :, -1]
        rr = np.load(src / "creps+round_robin__ue200.npz")["test_error"][0, :, -1]
        long = next(c for c in rep["claims"] if c["id"] == "fig5_long")
        assert f"active {act.mean():.3f}" in long["statistic"]
        assert f"p = {stats.wilcoxon(act, rr).pvalue:.2g}" in long["test"]


@pytest.mark.skipif(
    not (PAPER / "catapult_continuous" / "manifest.json").exists(), reason="no results"
)
@pytest.mark.slow  # the whole paper report from the stored arrays (about 2 min)
def test_the_outlook_sections_agree_with_a_recomputation(paper_report):
    """Issue 20's paired test and issue 19's cell marks, from the raw arrays."""
    rep = paper_report
    tests = rep["tables"]["continuous_selection"]["catapult_continuous"]["tests"]
    t = next(
        x
        for x in tests
        if (x["method"], x["challenger"], x["reference"]) == ("creps", "continuous", "active")
    )
    c = np.load(PAPER / "catapult_continuous" / "creps+continuous__ue200.npz")["test_error"]
    a = np.load(PAPER / "catapult_continuous" / "creps+active__ue200.npz")["test_error"]
    x, y = c[0, :, -1].astype(float), a[0, :, -1].astype(float)  # as the report reads them
    assert t["final_p"] == pytest.approx(stats.wilcoxon(x, y).pvalue, rel=1e-12)
    assert t["final_diff_median"] == pytest.approx(float(np.median(x - y)))
    claim = next(k for k in rep["claims"] if k["id"] == "continuous_catapult_creps")
    d = x - y
    walsh = [(d[i] + d[j]) / 2 for i in range(len(d)) for j in range(i, len(d))]
    assert claim["effect"]["estimate"] == pytest.approx(float(np.median(walsh)), abs=1e-12)
    assert claim["verdict"] in (report.REPRODUCED, report.NOT_REPRODUCED, report.INCONCLUSIVE)
    pairs = rep["tables"]["outlook"]["catapult"]["pairs"]["accmaes"]["final"]
    for row in pairs:
        arr = np.load(PAPER / "catapult_cmaes" / f"accmaes__ue{row['update_every']}.npz")
        base = np.load(PAPER / "catapult_cmaes" / f"ccmaes__ue{row['update_every']}.npz")
        j = int(np.flatnonzero(arr["sigma0"] == row["sigma0"])[0])
        x, y = arr["test_error"][j, :, -1], base["test_error"][j, :, -1]
        p = stats.wilcoxon(x.astype(float), y.astype(float)).pvalue
        assert row["p_value"] == pytest.approx(p, rel=1e-12)


def test_report_does_not_import_jax():
    code = "import sys, jcps.paper.report; assert 'jax' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_reproduce_draws_a_figure_once_the_folders_it_reads_are_final(monkeypatch, tmp_path):
    """jcps.paper.reproduce hands a figure to its worker processes only when every folder it
    reads that this invocation runs has finished (the outlook's figures read the REPS
    folders too); the rest at the end."""
    from jcps.paper import figures, reproduce

    submitted: list[int] = []

    class Recorder:
        def __init__(self, *args, **kwargs):
            pass

        def submit(self, fn, root, out, i):
            submitted.append(i)

        def shutdown(self, **kwargs):
            pass

    monkeypatch.setattr(reproduce, "ProcessPoolExecutor", Recorder)
    index = {stem: i for i, (_, _, _, stem) in enumerate(figures.FIGURES)}
    outlook = index["outlook_rastrigin_cmaes_learning_curves"]
    assert figures.entry_folders(outlook) == {"rastrigin_cmaes", "rastrigin"}
    jobs = reproduce._FigureJobs(tmp_path, {"rastrigin", "rastrigin_cmaes"})
    assert index["fig1_pubsve_incremental"] in submitted  # not run now: drawn at once
    assert index["fig2b_rastrigin_learning_curves"] not in submitted
    jobs.finished("rastrigin_cmaes")
    assert outlook not in submitted  # still waits for rastrigin
    jobs.finished("rastrigin")
    assert {outlook, index["fig2b_rastrigin_learning_curves"]} <= set(submitted)
    assert len(submitted) == len(set(submitted)) == len(figures.FIGURES)


def test_reproduce_draws_a_computed_folder_once_its_worker_is_done(monkeypatch, tmp_path):
    """Fig. 1's toy fits are computed in a worker process (``_FigureJobs``' compute): its
    figure is handed out once that job is done, not before; a failed job raises."""
    from jcps.paper import figures, reproduce

    submitted: list = []

    class Job:
        def __init__(self):
            self.finished, self.error = False, None

        def done(self):
            return self.finished

        def result(self):
            if self.error:
                raise self.error
            return []  # a figure job's paths

        def exception(self):
            return self.error

    toy = Job()

    class Recorder:
        def __init__(self, *args, **kwargs):
            pass

        def submit(self, fn, *args):
            submitted.append(args[-1] if len(args) == 3 else fn)
            return toy if len(args) == 1 else Job()

        def shutdown(self, **kwargs):
            pass

    monkeypatch.setattr(reproduce, "ProcessPoolExecutor", Recorder)
    fig1 = next(i for i, e in enumerate(figures.FIGURES) if e[3] == "fig1_pubsve_incremental")
    toy_job = (reproduce.illustrations.write_on_cpu, (tmp_path / "pubsve_toy",))

    def start():
        toy.finished, toy.error = False, None
        submitted.clear()
        jobs = reproduce._FigureJobs(
            tmp_path, {"rastrigin", "catapult"}, compute={"pubsve_toy": toy_job}
        )
        assert reproduce.illustrations.write_on_cpu in submitted  # the toy's job
        assert fig1 not in submitted
        jobs.finished("rastrigin")
        assert fig1 not in submitted  # the toy job is still running
        toy.finished = True
        return jobs

    jobs = start()  # the toy succeeds: its figure goes out at the next chance, once
    jobs.finished("catapult")
    assert submitted.count(fig1) == 1
    jobs.wait()
    assert submitted.count(fig1) == 1

    jobs = start()  # the toy fails
    toy.error = RuntimeError("toy failed")
    jobs.finished("catapult")  # the experiments go on ...
    assert fig1 not in submitted  # ... its figure is not drawn ...
    with pytest.raises(RuntimeError, match="toy failed"):
        jobs.wait()  # ... and its error is raised once every experiment has run
    assert fig1 not in submitted


def test_fig5_note_names_the_batches_of_differing_round_robins():
    def row(study, rr, batch):
        return {"study": study, "final_round_robin": rr, "round_robin_batch": batch}

    same = [row("catapult_active", 0.625, 100), row("fig5_one_step", 0.625, 100)]
    assert studies.fig5_round_robin_note([*same, row("fig5_penalty01", 0.288, 100)]) is None
    note = studies.fig5_round_robin_note([*same, row("fig5_gamma", 0.637, 300)])
    assert "0.625 in sweeps of 100 runs a call; 0.637 in sweeps of 300" in note
    # same batches (or unrecorded ones): the note would name a cause it has not seen
    assert studies.fig5_round_robin_note([*same, row("fig5_gamma", 0.637, 100)]) is None
    assert studies.fig5_round_robin_note([*same, row("fig5_gamma", 0.637, None)]) is None


@pytest.mark.parametrize("n_runs, tested", [(4, False), (8, True)])
def test_best_configuration_claims_are_gated_like_the_paired_tests(tmp_path, n_runs, tested):
    """With fewer than MIN_PAIRS runs a configuration the pick is not judged."""
    rng = np.random.default_rng(5)
    write_folder(
        tmp_path / "arm", "arm", ["creps", "acreps"], [50, 200], [2.0],
        lambda m, ue, j: rng.uniform(0.1, 1.0, (n_runs, 6)),
    )  # fmt: skip
    claims = report.best_claims(report.Experiment(tmp_path / "arm"), "Fig. 4")
    assert [c["id"] for c in claims] == ["best_arm_creps", "best_arm_acreps"]
    for c in claims:
        assert (c["verdict"] != report.NOT_TESTED) == tested
        assert ("underpowered" in c["rule"]) != tested


def test_divergence_verdict_needs_both_ridges():
    """A divergence seen at one ridge of two is partly reproduced, not reproduced."""
    R, P, N = report.REPRODUCED, report.PARTLY, report.NOT_REPRODUCED
    assert verdicts.both_ridges(R, N) == P
    assert verdicts.both_ridges(N, R) == P
    assert verdicts.both_ridges(R, P) == P
    assert verdicts.both_ridges(R, R) == R
    assert verdicts.both_ridges(N, N) == N


@pytest.mark.parametrize(
    "shift, noise, n, verdict",
    [
        (0.0, 0.01, 100, report.REPRODUCED),  # equal within the margin: shown
        (0.3, 0.01, 100, report.NOT_REPRODUCED),  # a difference: shown
        (0.0, 0.5, 12, report.INCONCLUSIVE),  # neither shown
    ],
)
def test_fig5_about_equal_is_three_way(tmp_path, shift, noise, n, verdict):
    """ "About equal" needs equivalence within its margin (TOST), not p ≥ 0.05."""
    s = np.linspace(2, 10, 51)
    base = np.random.default_rng(0).uniform(0.5, 1.5, (n, 51))

    def context_errors(m, j):
        rng = np.random.default_rng(7 if m.endswith("active") else 8)
        return base + rng.normal(0, noise, base.shape) + (shift if m.endswith("active") else 0)

    def errors(m, ue, j):
        return np.repeat(context_errors(m, j).mean(1, keepdims=True), 6, axis=1)

    write_folder(
        tmp_path / "catapult_active", "catapult", ["creps+round_robin", "creps+active"], [200],
        [2.0], errors, contexts=s, context_errors=context_errors,
    )  # fmt: skip
    early = next(c for c in report.fig5_claims(tmp_path, None) if c["id"] == "fig5_early")
    assert early["verdict"] == verdict
    assert "margin δ" in early["rule"] and early["effect"]["margin"] > 0


def test_apply_family_corrects_over_every_tested_row():
    """Holm over all tests of all rows; the verdict is decided again on Holm's p."""
    rows = [
        verdicts.claim(
            "F", f"r{i}", "w", "s", "t", 10, "c", "src", None, "rule",
            tests={"difference": p}, decide=lambda t: "yes" if t["difference"] < 0.05 else "no",
        )
        for i, p in enumerate([0.01, 0.02, 0.04])
    ] + [verdicts.not_tested("F", "gone", "w", "why")]  # fmt: skip
    assert [r["verdict"] for r in rows[:3]] == ["yes", "yes", "yes"]
    fam = verdicts.apply_family(rows)
    assert fam["size"] == 3
    # Holm by hand: 3·0.01 = 0.03, max(0.03, 2·0.02) = 0.04, max(0.04, 0.04) = 0.04
    assert [r["tests"]["difference"]["p_holm"] for r in rows[:3]] == pytest.approx(
        [0.03, 0.04, 0.04]
    )
    # BH by hand: min over j ≥ i of 3·p_(j)/j: 0.03, 0.03, 0.04
    assert [r["tests"]["difference"]["p_bh"] for r in rows[:3]] == pytest.approx([0.03, 0.03, 0.04])
    assert [r["verdict_uncorrected"] for r in rows[:3]] == ["yes"] * 3
    assert all("_decide" not in r for r in rows)
    assert rows[3]["tests"] == {} and rows[3]["no_effect"] == "why"


def _fig5_primary() -> Path:
    """Fig. 5's primary folder: the 3,000 runs beside the paper's root where present."""
    big = PAPER.parent / "power" / "catapult_active_3000"
    return big if (big / "manifest.json").exists() else PAPER / "catapult_active"


@pytest.mark.skipif(not (PAPER / "catapult_active" / "manifest.json").exists(), reason="no results")
@pytest.mark.slow  # the whole paper report from the stored arrays (about 2 min)
def test_claim_effects_and_corrected_p_agree_with_a_recomputation(paper_report):
    """Fig. 5's long-run row from the raw arrays: the Hodges–Lehmann estimate (brute-force
    Walsh averages), its interval (where SciPy's signed-rank test of d − θ crosses
    0.05), and Holm over the report's whole family by hand."""
    rep = paper_report
    act = np.load(PAPER / "catapult_active" / "creps+active__ue200.npz")["test_error"][0, :, -1]
    rr = np.load(PAPER / "catapult_active" / "creps+round_robin__ue200.npz")["test_error"][0]
    d = act.astype(float) - rr[:, -1].astype(float)
    w = np.sort([(d[i] + d[j]) / 2 for i in range(len(d)) for j in range(i, len(d))])
    long = next(c for c in rep["claims"] if c["id"] == "fig5_long")
    src = _fig5_primary()
    if src != PAPER / "catapult_active":  # the 3,000 runs are primary, the 100 sensitivity
        big_a = np.load(src / "creps+active__ue200.npz")["test_error"][0, :, -1].astype(float)
        big_r = np.load(src / "creps+round_robin__ue200.npz")["test_error"][0, :, -1]
        big_d = big_a - big_r.astype(float)
        i, j = np.triu_indices(big_d.size)
        big_w = (big_d[i] + big_d[j]) / 2
        assert long["effect"]["estimate"] == pytest.approx(float(np.median(big_w)), abs=1e-12)
        assert long["effect"]["p"] == pytest.approx(stats.wilcoxon(big_a, big_r).pvalue, rel=1e-12)
        e = long["sensitivity"][-1]
        assert e["data"] == "catapult_active (100 runs)"
    else:
        e = long["effect"]
    assert e["estimate"] == pytest.approx(float(np.median(w)), abs=1e-12)
    p_at = lambda theta: stats.wilcoxon(d - theta, method="approx", correction=True).pvalue  # noqa: E731
    eps = 1e-9
    assert p_at(e["ci_low"] - eps) <= 0.05 < p_at(e["ci_low"] + eps)
    assert p_at(e["ci_high"] + eps) <= 0.05 < p_at(e["ci_high"] - eps)
    assert e["p"] == pytest.approx(stats.wilcoxon(act, rr[:, -1]).pvalue, rel=1e-12)
    # Holm over every test of every row, by hand
    flat = [(c["id"], k, t["p"]) for c in rep["claims"] for k, t in c["tests"].items()]
    m, order = len(flat), sorted(range(len(flat)), key=lambda i: flat[i][2])
    holm, running = {}, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * flat[i][2]))
        holm[flat[i][:2]] = running
    assert rep["family"]["size"] == m
    for c in rep["claims"]:
        for k, t in c["tests"].items():
            assert t["p_holm"] == pytest.approx(holm[(c["id"], k)], rel=1e-12)
    for c in rep["claims"]:  # every tested row has an effect with its interval, or says why not
        if c["verdict"] != report.NOT_TESTED:
            assert (c["effect"] is not None and c["effect"]["mde"] is not None) or c["no_effect"]


def test_three_way_verdict_rules():
    """Each rule: shown → reproduced, its opposite or absence within δ shown → not
    reproduced, neither → inconclusive; "partly" only in the rules that name it."""
    R, P, N, I = report.REPRODUCED, report.PARTLY, report.NOT_REPRODUCED, report.INCONCLUSIVE
    v = verdicts
    assert v.verdict_equal(0.01, 0.5) == R  # equivalent
    assert v.verdict_equal(0.01, 0.01) == R  # equivalent within δ though detectably different
    assert v.verdict_equal(0.3, 0.01) == N  # different, not equivalent
    assert v.verdict_equal(0.3, 0.5) == I  # neither
    assert v.verdict_noninferior(0.01, 0.5, 0.1) == R
    assert v.verdict_noninferior(0.3, 0.01, 0.1) == N  # significantly worse
    assert v.verdict_noninferior(0.3, 0.5, 0.1) == I
    assert v.verdict_better(0.01, -1.0) == R
    assert v.verdict_better(0.01, 1.0) == N  # significantly the other way
    assert v.verdict_better(0.5, -1.0, p_small=0.01) == N  # the gain is below δ
    assert v.verdict_better(0.5, -1.0, p_small=0.5) == I
    assert v.verdict_better(0.01, -1.0, boot=0.5) == P  # the rule's named middle case
    assert v.verdict_better(0.5, -1.0, boot=0.99) == P
    assert v.verdict_better(0.5, -1.0, boot=0.5, p_small=0.5) == I
    assert v.verdict_hill(0.01, -1.0, 1.0, 0.01) == R
    assert v.verdict_hill(0.01, -1.0, 1.0, 0.5) == P
    assert v.verdict_hill(0.5, -1.0, 1.0, 0.5, p_small=0.5) == I
    assert v.verdict_stall(1, 2, 0.9) == N and v.verdict_stall(3, 0, 0.01) == R
    assert v.verdict_stall(3, 1, 0.2) == P
    assert v.verdict_arm(0, 0) == I and v.verdict_arm(0, 1) == N and v.verdict_arm(3) == R


def test_fig5_rows_read_the_scaled_runs_beside_the_root(tmp_path):
    """With ROOT/../power/catapult_active_3000 (the same experiment at more runs) Fig. 5's
    rows test those runs (scipy's Wilcoxon on its arrays), the root's own runs kept as
    sensitivity; "primarily" is one-sided; without the folder, or with ``scaled=False``,
    the rows stay at the root's runs."""
    s = np.linspace(2, 10, 51)
    hill = (s >= 5) & (s <= 7)

    def make(n, seed):
        base = np.random.default_rng(seed).uniform(0.5, 1.5, (n, 51))

        def context_errors(m, j):
            rng = np.random.default_rng(seed + (1 if m.endswith("active") else 2))
            return base + rng.normal(0, 0.2, base.shape) + (0.05 if m.endswith("active") else 0)

        def errors(m, ue, j):
            return np.repeat(context_errors(m, j).mean(1, keepdims=True), 6, axis=1)

        return errors, context_errors

    root, power = tmp_path / "paper", tmp_path / "power" / "catapult_active_3000"
    small, big = make(20, 0), make(200, 10)
    methods = ["creps+round_robin", "creps+active"]
    write_folder(root / "catapult_active", "catapult", methods, [200], [2.0], small[0],
                 contexts=s, context_errors=small[1])  # fmt: skip
    write_folder(power, "catapult", methods, [200], [2.0], big[0], context_errors=big[1])
    rows = {c["id"]: c for c in report.fig5_claims(root, None)}
    fa, fr = big[1]("creps+active", 0), big[1]("creps+round_robin", 0)
    long, hill_row = rows["fig5_long"], rows["fig5_hill"]
    assert long["n"] == 200 and long["source"].startswith("power/catapult_active_3000")
    p = stats.wilcoxon(fa.mean(1), fr.mean(1)).pvalue
    assert long["tests"]["difference"]["p"] == pytest.approx(p, rel=1e-9)
    gain = (fr[:, hill].mean(1) - fa[:, hill].mean(1)) - (
        fr[:, ~hill].mean(1) - fa[:, ~hill].mean(1)
    )
    p1 = stats.wilcoxon(gain, alternative="greater").pvalue
    assert hill_row["tests"]["primarily"]["p"] == pytest.approx(p1, rel=1e-9)
    sens = long["sensitivity"][-1]
    sa, sr = small[1]("creps+active", 0).mean(1), small[1]("creps+round_robin", 0).mean(1)
    assert sens["data"] == "catapult_active (20 runs)" and sens["n"] == 20
    assert sens["p"] == pytest.approx(stats.wilcoxon(sa, sr).pvalue, rel=1e-9)
    assert "sensitivity, the paper's 20 runs" in long["statistic"]
    assert "Primary data: the 200 runs" in long["rule"]
    assert all(c["n"] == 20 for c in report.fig5_claims(root, None, scaled=False))
    (power / "manifest.json").unlink()
    own = report.fig5_claims(root, None)
    assert all(c["n"] == 20 and c["source"] == "catapult_active" for c in own)
    assert (
        "Primary data: catapult_active's 20 runs (no power/catapult_active_3000" in own[0]["rule"]
    )


def test_precomputed_parts_give_the_same_report(tmp_path):
    """The parts a worker computes (``report.parts``) and the report built from them:
    the same Markdown and data as a report that computes every part itself."""
    catapult_like(tmp_path, {100: [-0.3, 0.0], 200: [0.3, -0.3]})
    rng = np.random.default_rng(4)
    write_folder(
        tmp_path / "rastrigin", "rastrigin", ["creps", "acreps"], [100, 200], [1.0, 2.0],
        lambda m, ue, j: rng.uniform(size=(30, 11)),
    )  # fmt: skip
    manifest = results.load_json(tmp_path / "rastrigin" / "manifest.json")
    manifest["config"]["hyper"] = {"ridge": 1e-6}
    results.save_json(tmp_path / "rastrigin" / "manifest.json", manifest)
    direct = report.build(tmp_path)
    assert any(c["id"].startswith("fig2") for c in direct["claims"])
    parts = report.parts(tmp_path, ("fig2",)) | report.parts(tmp_path, ("fig3",))
    assert set(parts) == set(report.PARTS)
    # as they come back from a worker process: pickled (no closure in a claim)
    parts = pickle.loads(pickle.dumps(parts))

    def not_again(root, studies):
        raise AssertionError("a precomputed part was computed again")

    with pytest.MonkeyPatch.context() as mp:  # the parts given are the parts used
        for name, (folder, _) in report.PARTS.items():
            mp.setitem(report.PARTS, name, (folder, not_again))
        assert report.markdown(report.build(tmp_path, precomputed=parts)) == report.markdown(direct)
        assert report.build(tmp_path, precomputed=parts)["claims"] == direct["claims"]
    with pytest.raises(ValueError, match=r"precomputed parts \['fig9'\] are not parts"):
        report.build(tmp_path, precomputed={"fig9": []})


def test_reproduce_computes_a_report_part_once_its_folder_is_final(tmp_path):
    """Each part goes to the worker processes when the folder it reads is final: at
    once where this invocation does not run it, else after it; a failed part is left
    to the report, which computes it again."""
    from jcps.paper import reproduce

    class Job:
        def __init__(self, part, fail):
            self.part, self.fail = part, fail

        def result(self):
            if self.fail:
                raise RuntimeError("worker died")
            return {self.part: [self.part]}

    class Drawing:
        def __init__(self):
            self.submitted = []

        def submit(self, fn, root, names):
            assert fn is report.parts and root == tmp_path
            self.submitted.append(names[0])
            return Job(names[0], fail=names[0] == "fig3")

    drawing = Drawing()
    parts = reproduce._ReportParts(drawing, tmp_path, {"catapult", "arm"}, enabled=True)
    assert drawing.submitted == ["fig2"]  # rastrigin is not run now: at once
    parts.finished("arm")
    assert drawing.submitted == ["fig2"]
    parts.finished("catapult")
    assert drawing.submitted == ["fig2", "fig3"]
    parts.finished("catapult")
    assert drawing.submitted == ["fig2", "fig3"]  # once
    with pytest.warns(UserWarning, match="part 'fig3' failed in a worker process.*worker died"):
        assert parts.results() == {"fig2": ["fig2"]}  # fig3 failed: build computes it
    assert reproduce._ReportParts(Drawing(), tmp_path, set(), enabled=False).results() == {}
