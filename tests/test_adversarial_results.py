"""Partial or corrupt results are never read as if whole (issue 38, class 4): a results
folder with a configuration file removed, cut short or garbled, a manifest that is no
JSON object, or a NaN among the test errors. Reading one names the files; the
selection never picks a non-finite configuration; the report counts what it read
("N of M") and does not test the claims whose inputs are missing or broken.

Every folder here is a copy (in ``tmp_path``) of a small stored one; ``results/`` is
only read."""

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from jcps.experiment import results
from jcps.paper import report, report_outlook, report_selection, studies
from jcps.paper.results_folder import Experiment, files_line, folder_provenance

ROOT = Path(__file__).resolve().parent.parent
QUICK, PAPER = ROOT / "results" / "quick", ROOT / "results" / "paper"
GONE, CUT = "acreps__ue50.npz", "creps__ue100.npz"


def copy(root: Path, source: Path, name: str | None = None) -> Path:
    folder = root / (name or source.name)
    shutil.copytree(source, folder, ignore=shutil.ignore_patterns("summary.csv"))
    return folder


@pytest.fixture
def catapult(tmp_path) -> Path:
    """A copy of the quick catapult folder (2 methods × 3 update_every, 20 runs)."""
    return copy(tmp_path, QUICK / "catapult")


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def plant_nan(folder: Path, name: str, metric: str = "test_error", index=None) -> tuple:
    """A NaN in ``metric`` of file ``name`` (default: run 0 of grid point 0 at the
    selection episode, where a NaN median would be argmin's pick)."""
    arrays = results.load_npz(folder / name)
    if index is None:
        chosen = results.read_manifest(folder / "manifest.json")["config"]["chosen_at"]
        index = (0, 0, results.chosen_index(arrays["episodes"], chosen))
    value = np.array(arrays[metric], copy=True)
    value[index] = np.nan
    arrays[metric] = value
    results.save_npz(folder / name, **arrays)
    return index


# --- results.load_runs and results.load count and name the files -------------------


def test_a_whole_folder_reads_whole(catapult):
    manifest, runs = results.load_runs(catapult)
    files = manifest["files"]
    assert len(files["expected"]) == 6 and files["read"] == files["expected"]
    assert files["missing"] == [] and files["unreadable"] == {}
    assert results.files_note(files) is None and len(runs) == 6
    table = results.load(catapult)  # no error, no warning (warnings are errors here)
    assert len(table["test_error"]) == sum(a["test_error"].size for a in runs.values())


def test_a_removed_file_is_counted_and_named(catapult):
    (catapult / GONE).unlink()
    manifest, runs = results.load_runs(catapult)
    assert manifest["files"]["missing"] == [GONE]
    assert ("acreps", 50) not in runs and len(runs) == 5
    note = "5 of 6 configurations read; missing: acreps__ue50.npz"
    assert results.files_note(manifest["files"]) == note
    assert results.files_note(manifest["files"], ("creps",)) is None
    assert results.files_note(manifest["files"], ("acreps",)) == (
        "2 of 3 configurations read; missing: acreps__ue50.npz"
    )
    # load refuses a partial folder unless asked, and then says what is left out
    with pytest.raises(ValueError, match=re.escape(note) + ".*partial=True"):
        results.load(catapult)
    with pytest.warns(results.PartialResultsWarning, match=re.escape(note)):
        table = results.load(catapult, partial=True)
    assert len(table["test_error"]) == sum(a["test_error"].size for a in runs.values())
    there = set(zip(table["configuration"], table["update_every"], strict=True))
    assert ("acreps", 50) not in there and len(there) == 5


def garble(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 3 : len(data) // 3 + 64] = bytes(64)  # inside the compressed data
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "damage, why",
    [
        (truncate, "BadZipFile"),
        (garble, "not a readable npz: "),
        (lambda p: p.write_bytes(b"not a zip file at all"), "not a readable npz: "),
        (lambda p: results.save_npz(p, x=np.zeros(3)), "test_error is absent"),
        (
            lambda p: results.save_npz(p, **(results.load_npz(p) | {"episodes": np.arange(3)})),
            "episodes has shape (3,)",
        ),
        (
            lambda p: results.save_npz(
                p, **{k: v for k, v in results.load_npz(p).items() if k != "epsilon"}
            ),
            "grid key 'epsilon' has shape ()",
        ),
    ],
    ids=["truncated", "garbled", "no-zip", "no-test-error", "episodes", "grid-key"],
)
def test_an_unreadable_file_is_an_error_naming_it(catapult, damage, why):
    path = catapult / CUT
    damage(path)
    with pytest.raises(results.UnreadableResults, match=re.escape(str(path))) as err:
        results.read_npz(path, ("epsilon",))
    assert isinstance(err.value, ValueError) and why in str(err.value)
    manifest, runs = results.load_runs(catapult)  # the folder reads on, and says so
    assert ("creps", 100) not in runs and list(manifest["files"]["unreadable"]) == [CUT]
    assert why in manifest["files"]["unreadable"][CUT]
    assert str(catapult) not in manifest["files"]["unreadable"][CUT]  # the name suffices
    note = results.files_note(manifest["files"])
    assert note.startswith(f"5 of 6 configurations read; unreadable: {CUT} (")
    with pytest.raises(ValueError, match=re.escape(f"unreadable: {CUT}")):
        results.load(catapult)


@pytest.mark.parametrize(
    "text, why",
    [
        (b"\x00\xff\xfe garbage", "not valid JSON"),
        (b'{"config": {"methods": ["creps"', "not valid JSON (Expecting"),
        (b"[1, 2, 3]", "a manifest is a JSON object; this one is a list"),
        (b'"catapult"', "a manifest is a JSON object; this one is a str"),
        (b'{"configurations": {}}', "no 'config' object"),
        (b'{"config": {"methods": "creps", "grid": {}}}', "config.methods must be a list"),
        (
            b'{"config": {"methods": ["creps"], "grid": {"update_every": ["50"]}}}',
            "config.grid.update_every must be a list of integers, not ['50']",
        ),
    ],
    ids=["binary", "cut-short", "list", "string", "no-config", "methods", "update-every"],
)
def test_a_garbage_manifest_is_an_error_naming_it(catapult, text, why, capsys):
    path = catapult / "manifest.json"
    path.write_bytes(text)
    for read in (results.read_manifest, lambda p: results.load_runs(p.parent)):
        with pytest.raises(results.UnreadableResults, match=re.escape(str(path))) as err:
            read(path)
        assert isinstance(err.value, ValueError) and why in str(err.value)
    with pytest.raises(ValueError, match=re.escape(why)):
        results.load(catapult)
    # the report stops with the file's name, not a traceback of json's
    assert report.main([str(catapult.parent)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and why in err
    assert not (catapult.parent / "report.md").exists()


def test_an_unreadable_test_grid_is_an_error_naming_it(catapult):
    truncate(catapult / "test_contexts.npz")
    with pytest.raises(results.UnreadableResults, match=re.escape(str(catapult))):
        results.load_runs(catapult)


# --- the selection never picks a non-finite configuration --------------------------


def test_select_never_picks_a_non_finite_configuration():
    rng = np.random.default_rng(0)
    ep = np.arange(11) * 100
    broken = np.zeros((12, 11))  # the lowest errors of all, but for one NaN
    broken[4, 5] = np.nan
    good = [rng.uniform(0.1, 1.0, (12, 11)) + i for i in range(2)]
    curves = [(good[0], ep), (broken, ep), (good[1], ep)]
    sel = results.select(curves, 500)
    assert np.isnan(sel["median"][1])  # argmin of the medians would have picked it
    assert sel["pick"] == 0 and list(sel["finite"]) == [True, False, True]
    assert not sel["tied"][1]
    # the pick and ties are those without the broken configuration
    alone = results.select([curves[0], curves[2]], 500)
    assert alone["pick"] == 0 and list(alone["tied"]) == [sel["tied"][0], sel["tied"][2]]
    np.testing.assert_array_equal(alone["ci_high"], sel["ci_high"][[0, 2]])
    assert results.pick_stability(curves, 500, n_outer=5, n_inner=20) == 1.0
    # an infinite error counts the same; with nothing finite, nothing is picked
    inf = np.ones((12, 11))
    inf[0, -1] = np.inf
    nothing = results.select([(broken, ep), (inf, ep)], 500)
    assert nothing["pick"] is None and not nothing["tied"].any()
    assert np.isnan(results.pick_stability([(broken, ep), (inf, ep)], 500, 5, 20))


def test_summaries_never_mark_a_nan_configuration_best(catapult):
    plant_nan(catapult, "creps__ue200.npz")
    rows = results.summarise(*results.load_runs(catapult))
    broken = next(
        r for r in rows if (r["method"], r["update_every"], r["epsilon"]) == ("creps", 200, 0.1)
    )
    assert np.isnan(broken["chosen_median"]) and not broken["best"] and not broken["tied"]
    best = results.best_configuration(rows, "creps")
    assert best is not broken and np.isfinite(best["chosen_median"])
    assert sum(r["best"] for r in rows if r["method"] == "creps") == 1
    # a row marked best with a NaN median (a summary from before) is no pick
    stale = [r | {"best": r is broken} for r in rows if r["method"] == "creps"]
    with pytest.raises(ValueError, match="no configuration of 'creps' has finite test errors"):
        results.best_configuration(stale, "creps")
    with pytest.raises(ValueError, match="no configuration of 'ccmaes'"):
        results.best_configuration(rows, "ccmaes")


# --- the report: "N of M", the files by name, and "not tested" ----------------------


def test_the_report_counts_a_removed_file_and_does_not_test_what_it_feeds(catapult):
    (catapult / GONE).unlink()
    rep = report.build(catapult.parent)
    src = rep["sources"]["catapult"]
    assert src["configurations"] == "5 of 6" and src["missing"] == [GONE]
    md = report.markdown(rep)
    line = next(x for x in md.splitlines() if x.startswith("| catapult |"))
    assert "5 of 6 (method, update_every) configurations" in line
    assert f"MISSING: {GONE}" in line
    claims = {c["id"]: c for c in rep["claims"]}
    for key in ("fig3b_wilcoxon", "fig3c_stall", "best_catapult_acreps"):
        assert claims[key]["verdict"] == report.NOT_TESTED, key
        assert f"missing: {GONE}" in claims[key]["rule"], key
    assert "5 of 6 configurations read" in claims["fig3b_wilcoxon"]["rule"]
    assert "2 of 3 configurations read" in claims["best_catapult_acreps"]["rule"]
    # C-REPS's pick reads only C-REPS's files, all there: it is judged, and says 5 of 6
    creps = claims["best_catapult_creps"]
    assert creps["verdict"] != report.NOT_TESTED
    assert "(5 of 6 (method, update_every) done)" in creps["statistic"]


def test_the_report_names_an_unreadable_file(catapult):
    truncate(catapult / CUT)
    exp = Experiment(catapult)
    p = folder_provenance(exp.manifest, exp.runs)
    assert p["configurations"] == "5 of 6" and list(p["unreadable"]) == [CUT]
    assert files_line(p).startswith(f"UNREADABLE: {CUT} (not a readable npz: BadZipFile")
    claims = {c["id"]: c for c in report.fig3_claims(catapult.parent)}
    assert [k for k, c in claims.items() if c["verdict"] == report.NOT_TESTED] == [
        "fig3b_wilcoxon",
        "fig3c_stall",
        "best_catapult_creps",
    ]
    why = f"unreadable: {CUT} (not a readable npz: BadZipFile: File is not a zip file)"
    assert all(why in claims[k]["rule"] for k in list(claims)[:3])


def test_a_nan_test_error_is_not_tested_rather_than_significant(catapult):
    plant_nan(catapult, "creps__ue200.npz")
    claims = {c["id"]: c for c in report.fig3_claims(catapult.parent)}
    broken = "creps (update every 200, ε = 0.1) (creps__ue200.npz: 1 of "
    for key in ("fig3b_wilcoxon", "fig3c_stall", "best_catapult_creps"):
        c = claims[key]
        assert c["verdict"] == report.NOT_TESTED and c["test"] == "–", key
        assert "non-finite test errors in " + broken in c["rule"], key
    assert claims["best_catapult_acreps"]["verdict"] != report.NOT_TESTED
    exp = Experiment(catapult)
    p = folder_provenance(exp.manifest, exp.runs)
    assert p["configurations"] == "6 of 6" and p["nonfinite"] == {"creps__ue200.npz": 1}
    assert files_line(p) == "NON-FINITE test errors: creps__ue200.npz (1 value)"
    # a complete, finite folder's provenance has none of these keys (report.json unchanged)
    clean = Experiment(QUICK / "catapult")
    assert not {"missing", "unreadable", "nonfinite"} & set(clean.provenance())
    assert files_line(clean.provenance()) is None


def test_a_grid_without_one_methods_files_is_not_tested_by_name(catapult):
    for ue in (50, 100, 200):
        (catapult / results.config_file("acreps", ue)).unlink()
    claims = report.fig3_claims(catapult.parent)
    assert [c["id"] for c in claims] == [
        "fig3b_wilcoxon",
        "fig3c_stall",
        "best_catapult_creps",
        "best_catapult_acreps",
    ]
    assert all(c["verdict"] == report.NOT_TESTED for c in claims)
    assert all(
        "no acreps results yet (3 of 6 configurations read; missing: acreps__ue50.npz, "
        "acreps__ue100.npz, acreps__ue200.npz)" in c["rule"]
        for c in claims
    )


def test_fig5_names_a_missing_or_nan_configuration(tmp_path):
    folder = copy(tmp_path, QUICK / "catapult_active")
    words = "incomplete: 1 of 2 configurations read; missing: creps+round_robin__ue200.npz"
    (folder / "creps+round_robin__ue200.npz").unlink()
    claims = report.fig5_claims(tmp_path, None)
    assert [c["id"] for c in claims] == ["fig5_early", "fig5_long", "fig5_hill"]
    assert all(c["verdict"] == report.NOT_TESTED and c["rule"] == words for c in claims)
    assert studies.fig5_study_rows(tmp_path, None) == []  # the provenance names it
    shutil.copy(QUICK / "catapult_active" / "creps+round_robin__ue200.npz", folder)
    plant_nan(folder, "creps+active__ue200.npz", "final_context_errors", (0, 3, 7))
    claims = report.fig5_claims(tmp_path, None)
    why = "non-finite final_context_errors in creps+active__ue200.npz (1 value)"
    assert all(c["verdict"] == report.NOT_TESTED and why in c["rule"] for c in claims)


def test_continuous_selection_names_a_missing_or_nan_configuration(tmp_path):
    folder = copy(tmp_path, PAPER / "rastrigin2d_continuous")
    (claim,) = report_selection.claims(tmp_path)
    assert claim["id"] == "continuous_rastrigin_creps" and claim["verdict"] != report.NOT_TESTED
    plant_nan(folder, "creps+active__ue200.npz", index=(0, 2, -1))
    (claim,) = report_selection.claims(tmp_path)
    assert claim["id"] == "continuous_rastrigin_creps"
    assert claim["verdict"] == report.NOT_TESTED
    assert "non-finite test_error in creps+active__ue200.npz (1 value)" in claim["rule"]
    (folder / "creps+continuous__ue200.npz").unlink()
    (claim,) = report_selection.claims(tmp_path)  # before: no claim at all, silently
    assert claim["verdict"] == report.NOT_TESTED
    assert "2 of 3 configurations read" not in claim["rule"]  # only the pair's files count
    assert "1 of 2 configurations read; missing: creps+continuous__ue200.npz" in claim["rule"]


def test_the_outlook_names_a_missing_or_nan_configuration(tmp_path):
    cma = copy(tmp_path, PAPER / "rastrigin_cmaes")
    plant_nan(cma, "accmaes__ue100.npz")
    claims = {c["id"]: c for c in report_outlook.variant_claims(Experiment(cma))}
    bad, fine = (
        claims["outlook_rastrigin_accmaes_vs_ccmaes"],
        claims["outlook_rastrigin_accmaes_draw_vs_ccmaes"],
    )
    assert bad["verdict"] == report.NOT_TESTED and "accmaes__ue100.npz: 1 of" in bad["rule"]
    assert fine["verdict"] != report.NOT_TESTED
    (cma / "ccmaes__ue50.npz").unlink()
    copy(tmp_path, QUICK / "rastrigin")
    claims = report_outlook.claims(tmp_path)
    assert [c["id"] for c in claims] == [
        "outlook_rastrigin_ccmaes_vs_creps",
        "outlook_rastrigin_accmaes_vs_ccmaes",
        "outlook_rastrigin_accmaes_draw_vs_ccmaes",
    ]
    assert all(c["verdict"] == report.NOT_TESTED for c in claims)
    assert (
        "rastrigin_cmaes: 2 of 3 configurations read; missing: ccmaes__ue50.npz"
        in (claims[0]["rule"])
    )
    assert all("missing: ccmaes__ue50.npz" in c["rule"] for c in claims)


def test_figure_titles_name_the_missing_files(catapult):
    from jcps.paper import figures

    (catapult / GONE).unlink()
    manifest, _ = results.load_runs(catapult)
    assert f"incomplete grid: 5 of 6 configurations read; missing: {GONE}" in (
        figures._scale_note(manifest)
    )
    whole, _ = results.load_runs(QUICK / "catapult")
    assert "incomplete grid" not in figures._scale_note(whole)


def test_the_unreadable_error_survives_a_worker_process(catapult):
    """Figures are drawn in worker processes: their errors come back pickled."""
    import pickle

    truncate(catapult / CUT)
    with pytest.raises(results.UnreadableResults) as err:
        results.read_npz(catapult / CUT)
    back = pickle.loads(pickle.dumps(err.value))
    assert str(back) == str(err.value) and back.reason == err.value.reason
    assert back.path == catapult / CUT


def _pick_stability_loop(curves, chosen_at, n_outer, n_inner, seed=0, floor=1e-12):
    """The bootstrap of the selection protocol as a plain loop over ``select``: the
    reference for the vectorised ``pick_stability``."""
    rng = np.random.default_rng(seed)
    pick = results.select(curves, chosen_at, rng=np.random.default_rng(seed), floor=floor)["pick"]
    R, wins = curves[0][0].shape[0], 0
    for _ in range(n_outer):
        idx = rng.integers(0, R, R)
        sub = [(e[idx], ep) for e, ep in curves]
        wins += results.select(sub, chosen_at, n_inner, rng, floor)["pick"] == pick
    return wins / n_outer


def test_pick_stability_equals_the_loop_over_select():
    """Close configurations (the pick moves between replicates), ties in the medians
    (a shared floor) and a chosen_at between evaluations."""
    rng = np.random.default_rng(3)
    ep = np.arange(16) * 50
    base = np.exp(-ep / 300.0)
    curves = [(base * rng.lognormal(0.0, 0.4, (9, 16)) * (1 + 0.05 * i), ep) for i in range(4)]
    curves.append((np.full((9, 16), 1e-12), ep))  # at the floor: medians tie exactly
    for chosen_at, floor in ((425, 1e-12), (750, 1e-3)):
        got = results.pick_stability(curves, chosen_at, 40, 30, seed=5, floor=floor)
        assert got == _pick_stability_loop(curves, chosen_at, 40, 30, seed=5, floor=floor)
        got = results.pick_stability(curves[:4], chosen_at, 40, 30, seed=5, floor=floor)
        want = _pick_stability_loop(curves[:4], chosen_at, 40, 30, seed=5, floor=floor)
        assert got == want and 0.0 < got < 1.0  # the pick does move


def test_log_auc_of_many_rows_is_log_auc_of_each():
    from jcps.experiment.protocol import _log_auc_rows

    rng = np.random.default_rng(1)
    for T in (1, 2, 17, 301):
        curves, ep = rng.lognormal(0, 2, (20, T)), np.arange(T) * 50
        want = [results.log_auc(c[None, :], ep, int(ep[-1]), 1e-12) for c in curves]
        np.testing.assert_array_equal(_log_auc_rows(curves, ep, 1e-12), want)
