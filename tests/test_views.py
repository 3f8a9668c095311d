"""Views of any results folder (issue 37): ``jcps plot``, the summary ``jcps report``
writes for a folder that is not the paper's, and the ``jcps`` command's gaps
(``python -m jcps``, ``--version``, ``--help`` without JAX)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jcps
from jcps import cli
from jcps.experiment import results, sweep
from jcps.views import plot, summary

ROOT = Path(__file__).resolve().parent.parent

EXPERIMENT = """
[experiment]
name = "views"
env = "rastrigin"
methods = ["creps", "acreps"]
n_runs = 2
n_episodes = 100
chosen_at = 100

[features]
name = "quadratic"

[grid]
update_every = [50]
epsilon = [0.5, 1.0]
"""
LABELS = {"C-REPS, ε = 0.5", "C-REPS, ε = 1", "aC-REPS, ε = 0.5", "aC-REPS, ε = 1"}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A tiny sweep's results folder (two methods × two ε, one update_every)."""
    base = tmp_path_factory.mktemp("views")
    toml = base / "views.toml"
    toml.write_text(EXPERIMENT)
    out = base / "results"
    assert sweep.main([str(toml), "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture
def partial(folder, tmp_path):
    """The folder as a sweep still running leaves it: one configuration file missing."""
    copy = tmp_path / "partial"
    shutil.copytree(folder, copy)
    (copy / "creps__ue50.npz").unlink()
    return copy


def _jax_free(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter, then fail there if it imported JAX."""
    check = code + "\nimport sys\nassert 'jax' not in sys.modules, 'jax was imported'\n"
    return subprocess.run(
        [sys.executable, "-c", check], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


def test_plot_writes_png_and_pdf_with_a_curve_per_configuration(folder, tmp_path, capsys):
    assert cli.main(["plot", str(folder), "--out", str(tmp_path / "fig.png")]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(tmp_path / "fig.png"), str(tmp_path / "fig.pdf")]
    assert all((tmp_path / f).stat().st_size > 1000 for f in ("fig.png", "fig.pdf"))
    view = plot.read(folder)
    bands = plot.curves(view)
    assert {c.label for c in bands} == LABELS
    arr = results.load_npz(folder / "creps__ue50.npz")
    eps = next(c for c in bands if c.label == "C-REPS, ε = 1")
    np.testing.assert_array_equal(eps.x, arr["episodes"])
    g = int(np.flatnonzero(arr["epsilon"] == 1.0)[0])
    np.testing.assert_allclose(eps.median, np.median(arr["test_error"][g], axis=0))
    assert plot.log_scale(bands)  # errors clipped at the floor: positive
    contexts, xlabel = plot.context_curves(view)
    assert {c.label for c in contexts} == LABELS and xlabel == "test context s"
    assert contexts[0].median.shape == arr["final_context_errors"].shape[2:]
    # the default place: the folder, named after the metric
    assert plot.main([str(folder)]) == 0
    assert (folder / "plot_test_error.png").exists() and (folder / "plot_test_error.pdf").exists()


def test_plot_draws_a_per_update_metric_and_only_the_picks(folder, tmp_path):
    view = plot.read(folder)
    kl = plot.curves(view, "kl")
    arr = results.load_npz(folder / "acreps__ue50.npz")
    assert all(len(c.x) == len(arr["episodes"]) - 1 for c in kl)
    np.testing.assert_array_equal(kl[0].x, arr["episodes"][1:])  # each update's last episode
    picks = plot.curves(view, best=True)
    rows = results.summarise(view.manifest, view.runs)
    assert {c.label for c in picks} == {plot.label(view, r) for r in rows if r["best"]} and len(
        picks
    ) == 2
    assert plot.main([str(folder), "--best", "--metric", "kl", "--out", str(tmp_path / "k")]) == 0
    assert (tmp_path / "k.png").exists()


def test_plot_reads_a_folder_whose_sweep_is_still_running(partial, tmp_path, capsys):
    assert plot.main([str(partial), "--out", str(tmp_path / "p")]) == 0
    out = capsys.readouterr().out
    assert "1 of 2 configuration files" in out and "creps__ue50.npz" in out
    assert (tmp_path / "p.png").exists() and (tmp_path / "p.pdf").exists()
    assert {c.label for c in plot.curves(plot.read(partial))} == {
        "aC-REPS, ε = 0.5",
        "aC-REPS, ε = 1",
    }


def test_plot_errors_name_the_folder_and_the_metrics(folder, partial, tmp_path, capsys):
    assert plot.main([str(tmp_path / "nothing")]) == 2
    assert "error:" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert plot.main([str(tmp_path / "empty")]) == 2
    assert "has no manifest.json" in capsys.readouterr().err
    assert plot.main([str(folder), "--metric", "klx"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no metric 'klx'") and "kl, " in err and "test_error" in err
    for f in partial.glob("*__ue*.npz"):  # a sweep before its first file: nothing to draw
        f.unlink()
    (partial / "live.jsonl").unlink(missing_ok=True)  # ... nor a live stream to draw from
    assert plot.main([str(partial)]) == 2
    assert "no configuration file written yet" in capsys.readouterr().err


def test_plot_imports_no_jax():
    done = _jax_free("import jcps.views.plot, jcps.views.summary")
    assert done.returncode == 0, done.stderr


def test_summary_of_a_folder(folder, tmp_path):
    md, js = summary.write(folder, tmp_path)
    assert (md, js) == (tmp_path / "summary.md", tmp_path / "summary.json")
    (f,) = json.loads(js.read_text())["folders"]
    rows = {r["id"]: r for r in f["configurations"]}
    assert set(rows) == LABELS
    arr = results.load_npz(folder / "acreps__ue50.npz")
    r = rows["aC-REPS, ε = 1"]
    assert (r["method"], r["selection"], r["update_every"], r["grid"]) == (
        "acreps",
        "uniform",
        50,
        {"epsilon": 1.0},
    )
    g = int(np.flatnonzero(arr["epsilon"] == 1.0)[0])
    final = arr["test_error"][g, :, -1]
    assert r["n_runs"] == 2 and r["final_median"] == pytest.approx(float(np.median(final)))
    floor = plot.read(folder).floor
    assert r["log_auc"] == pytest.approx(
        results.log_auc(arr["test_error"][g], arr["episodes"], 100, floor)
    )
    assert set(f["best"]) == {"creps", "acreps"} and sum(r["best"] for r in rows.values()) == 2
    pair = next(c for c in f["comparisons"] if {c["a"], c["b"]} == {"C-REPS, ε = 1", r["id"]})
    assert pair["why"] == "cell" and pair["n"] == 2
    other = results.load_npz(folder / "creps__ue50.npz")["test_error"][g, :, -1]
    a = other if pair["a"].startswith("C-REPS") else final
    b = final if a is other else other
    assert pair["median_diff"] == pytest.approx(float(np.median(a - b)))
    assert pair["p_value"] is not None and "out of reach" in pair["note"]
    text = md.read_text()
    assert "| aC-REPS, ε = 1 | 2 |" in text and "Wilcoxon signed-rank" in text
    # a fresh sweep records its solvers' code: the summary says it is the code here
    assert "solver code as recorded" in f["provenance"]


def test_paired_test_and_holm():
    x = np.arange(1.0, 9.0)
    t = summary.paired_test(x, x + 1)
    assert t["n"] == 8 and t["median_diff"] == -1 and t["p_value"] < 0.05 and not t["note"]
    assert summary.paired_test(x, x)["p_value"] == 1.0
    assert summary.paired_test(np.r_[x, np.nan], np.r_[x + 1, 1.0])["n"] == 8
    assert summary.holm([0.01, None, 0.04, 0.03]) == [pytest.approx(0.03), None, 0.06, 0.06]


def test_summary_of_a_partial_folder_and_of_a_root(folder, partial, tmp_path):
    root = tmp_path / "root"
    shutil.copytree(folder, root / "done")
    shutil.copytree(partial, root / "running")
    s = summary.build(root)
    assert [f["folder"] for f in s["folders"]] == ["done", "running"]
    running = s["folders"][1]
    assert running["missing"] == ["creps__ue50.npz"]
    assert {r["id"] for r in running["configurations"]} == {"aC-REPS, ε = 0.5", "aC-REPS, ε = 1"}
    assert [c["why"] for c in running["comparisons"]] == ["vs pick"]
    assert summary.main([str(tmp_path / "nothing")]) == 2


def test_report_dispatches_by_what_the_folder_holds(folder, tmp_path, monkeypatch, capsys):
    assert not cli.is_paper_root(folder)
    assert cli.main(["report", str(folder)]) == 0
    assert (folder / "summary.md").exists() and (folder / "summary.json").exists()
    assert not (folder / "report.md").exists()
    assert "summary.md" in capsys.readouterr().out
    # a root holding one of the paper's experiment folders gets the paper's report
    root = tmp_path / "paper"
    shutil.copytree(folder, root / "rastrigin")
    assert cli.is_paper_root(root) and cli.is_paper_root(ROOT / "results" / "quick")
    import jcps.report

    called = []
    monkeypatch.setattr(jcps.report, "main", lambda argv: called.append(argv) or 0)
    assert cli.main(["report", str(root), "--studies", "s"]) == 0
    assert called == [[str(root), "--studies", "s"]]
    assert cli.main(["report", str(root), "--out", str(tmp_path)]) == 2
    assert "--summary" in capsys.readouterr().err
    assert cli.main(["report", str(root), "--summary"]) == 0 and len(called) == 1
    assert (root / "summary.md").exists()
    assert cli.main(["report", str(folder), "--studies", "s"]) == 2
    assert "no root of the paper" in capsys.readouterr().err


def test_paper_folders_are_the_papers_experiments():
    from jcps.paper import reproduce

    assert cli.PAPER_FOLDERS == reproduce.EXPERIMENTS


def test_python_m_jcps_version_and_help_without_jax():
    run = [sys.executable, "-m", "jcps", "--version"]
    done = subprocess.run(run, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == f"jcps {jcps.__version__}"
    for argv in (
        ["--help"],
        ["--version"],
        ["plot", "--help"],
        ["report", "--help"],
        ["sweep", "--help"],
    ):
        done = _jax_free(
            "from jcps import cli\n"
            f"try:\n    code = cli.main({argv!r})\nexcept SystemExit as stop:\n"
            "    code = stop.code\nassert code == 0, code"
        )
        assert done.returncode == 0, (argv, done.stderr)
        assert "usage:" in done.stdout or "jcps " in done.stdout
