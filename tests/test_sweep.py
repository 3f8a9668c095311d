"""Experiment files, the sweep's results folder, resume, and figures from results."""

import dataclasses
import sys

import numpy as np
import pytest

from jcps.experiment import config, results, sweep
from jcps.paper import figures

# Runs compiled for another batch shape (a device's shard) are vectorised differently
# by XLA, so they agree to rounding, not bit for bit; the C-REPS dual keeps the best
# of 80 trial points per Newton step, where a rounding difference can pick another of
# two near-equal points (seen: 1e-8 relative in one of 30 test errors, float64).
SHAPE_RTOL = 1e-6

TINY = """
[experiment]
name = "tiny"
env = "rastrigin"
methods = ["creps"]
n_runs = 3
n_episodes = 200
chosen_at = 100
dtype = "float64"

[features]
name = "quadratic"

[hyper]
ridge = 1e-10

[grid]
update_every = [50, 100]
epsilon = [0.5, 1.0]

[profile.quick]
n_runs = 2
"""


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """The tiny experiment swept once, uninterrupted, on one device: the reference the
    tests below compare with (read only; a test that changes a folder copies it)."""
    base = tmp_path_factory.mktemp("tiny_sweep")
    path = base / "tiny.toml"
    path.write_text(TINY)
    return sweep.run_experiment(config.load(path), base / "res" / "rastrigin", progress=False)


def _copy(folder, to):
    import shutil

    return shutil.copytree(folder, to)


def test_every_experiment_file_parses(monkeypatch):
    """Every file and profile parses; its planned memory is for the machine that runs
    it (the paper's studies plan ~12 GB per device call), so the budget here is large."""
    monkeypatch.setenv("JCPS_MEMORY_BYTES", str(10**15))
    for path in sorted((config.Path(__file__).parent.parent / "experiments").rglob("*.toml")):
        for profile in (None, "quick", "paper"):
            config.load(path, profile=profile)


def test_profile_and_overrides(tiny):
    assert config.load(tiny, profile="quick").n_runs == 2
    assert config.load(tiny, n_runs=7).n_runs == 7


def test_a_solver_change_invalidates_only_the_configurations_that_use_it(monkeypatch):
    from jcps.core import reps_dual as creps
    from jcps.core import svr

    exp = config.load(config.Path(__file__).parent.parent / "experiments" / "arm.toml")
    before = {m: sweep._config_hash(exp, m, 50) for m in ("creps", "acreps")}
    monkeypatch.setattr(svr, "VERSION", svr.VERSION + 1)
    after = {m: sweep._config_hash(exp, m, 50) for m in ("creps", "acreps")}
    assert before["creps"] == after["creps"] and before["acreps"] != after["acreps"]
    monkeypatch.setattr(creps, "VERSION", creps.VERSION + 1)
    again = {m: sweep._config_hash(exp, m, 50) for m in ("creps", "acreps")}
    assert all(again[m] != after[m] for m in again)  # every method solves the dual


def _solver_versions_of(monkeypatch, stored) -> dict:
    """Set the solvers' versions to those a stored file records (its manifest entry)."""
    import json

    from jcps.core import pubsve, svr
    from jcps.core import reps_dual as creps

    entry = json.loads(str(stored["manifest_entry"]))
    for module, name in ((creps, "creps"), (svr, "svr")):
        if name in entry["numerics"]:
            monkeypatch.setattr(module, "VERSION", entry["numerics"][name])
    # PUBSVE's version 1 is recorded by its absence (runner.numerics)
    monkeypatch.setattr(pubsve, "VERSION", entry["numerics"].get("pubsve", 1))
    return entry


def test_hashes_of_the_stored_results_are_stable(monkeypatch):
    """A stored paper configuration's hash is what this code computes with the solver
    versions its file records (scheme 1 files: before the switches were hashed, which
    resolve as the backend's defaults then), so a change that alters no hashed value
    leaves every stored result resumable."""
    root = config.Path(__file__).parent.parent
    paper = root / "results" / "paper"
    exp = config.load(root / "experiments" / "catapult.toml", profile="paper")
    for method in ("creps", "acreps"):
        stored = results.load_npz(paper / "catapult" / f"{method}__ue200.npz")
        entry = _solver_versions_of(monkeypatch, stored)
        sw = sweep.switches(exp, "cpu", method)
        status, then = sweep.hash_status(exp, method, 200, str(stored["config_hash"]), 1, sw, entry)
        assert status in ("current", "scheme 1") and then == sw
        if method == "acreps":  # fits PUBSVE: the CPU's loop; a GPU's kernel would differ
            pallas = sw | {"pubsve_impl": "pallas"}
            assert sweep.hash_status(
                exp, method, 200, str(stored["config_hash"]), 1, pallas, entry
            ) == (None, None)
    # The arm's GPU files: MJX and the GPU's kernel (unrecorded in scheme-1 files).
    exp_arm = config.load(root / "experiments" / "arm.toml", profile="paper")
    arm = results.load_npz(paper / "arm" / "acreps__ue100.npz")
    entry = _solver_versions_of(monkeypatch, arm)
    sw = sweep.switches(exp_arm, "gpu", "acreps")
    status, then = sweep.hash_status(exp_arm, "acreps", 100, str(arm["config_hash"]), 1, sw, entry)
    assert status in ("current", "scheme 1") and then["simulator"] == "mjx"


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda t: t.replace("n_runs = 3", 'n_runs = "3"'),
            r"\[experiment\] n_runs must be of type int",
        ),
        (
            lambda t: t.replace('dtype = "float64"', 'dtype = "float64"\nseeds = 4'),
            r"unknown key \[experiment\] seeds",
        ),
        (lambda t: t.replace("epsilon = [0.5, 1.0]", "epsilon = []"), r"\[grid\] epsilon is empty"),
        (
            lambda t: t.replace("epsilon = [0.5, 1.0]", "epsilon = [0.5, -1.0]"),
            "epsilon must be finite and > 0, got -1.0",
        ),
        (
            lambda t: t.replace("update_every = [50, 100]", "update_every = [0]"),
            "update_every must be >= 1, got 0",
        ),
        (
            lambda t: t.replace('name = "quadratic"', 'name = "quartic"'),
            "unknown context feature map 'quartic'",
        ),
        (lambda t: t.replace("[grid]", "[grid]\nkappa = [1.0]"), r"unknown key \[grid\] kappa"),
        (lambda t: t.replace("[grid]", "[gird]"), r"unknown section \[gird\]"),
        (lambda t: t + "\n[env]\nseeds = 3\n", r"unknown key \[env\] seeds for rastrigin"),
        (lambda t: t.replace('env = "rastrigin"', 'env = "pendulum"'), "unknown environment"),
        (lambda t: t + "\n[broken", "not valid TOML"),
        (lambda t: t.replace("chosen_at = 100", "chosen_at = 300"), "chosen_at must lie in"),
    ],
)
def test_bad_experiment_files(tiny, edit, match):
    tiny.write_text(edit(TINY))
    with pytest.raises(config.ConfigError, match=match):
        config.load(tiny)


def test_cli_reports_bad_files_without_running(tiny, capsys, monkeypatch):
    tiny.write_text(TINY.replace("epsilon = [0.5, 1.0]", "epsilon = [0.0]"))
    monkeypatch.setattr(sys, "argv", ["jcps.experiment.sweep"])
    assert sweep.main([str(tiny)]) == 2
    assert "epsilon" in capsys.readouterr().err


def test_sweep_writes_results_resumes_and_draws(tiny, tiny_sweep, tmp_path):
    exp = config.load(tiny)
    out = _copy(tiny_sweep, tmp_path / "res" / "rastrigin")  # run_experiment(exp, out)
    manifest, runs = results.load_runs(out)
    assert set(runs) == {("creps", 50), ("creps", 100)}
    arr = runs[("creps", 50)]
    assert arr["test_error"].shape == (2, 3, 5)
    np.testing.assert_array_equal(arr["episodes"], [0, 50, 100, 150, 200])
    np.testing.assert_array_equal(arr["epsilon"], [0.5, 1.0])
    assert manifest["config"]["n_runs"] == 3 and manifest["git_commit"]
    assert "jax" in manifest["versions"] and manifest["device"]["platform"] == "cpu"
    # Each file records the commit and processor that computed it.
    for entry in manifest["configurations"].values():
        assert entry["git_commit"] == manifest["git_commit"]
        assert entry["cpu"] == manifest["device"]["cpu"] == sweep.host_cpu()
    p = results.provenance(manifest)
    assert p["written_on"] == {sweep.host_cpu(): 2}
    assert results.written_note(p) == f"on {sweep.host_cpu()} (2)"
    # Seeds are shared by the grid points: the initial errors agree.
    np.testing.assert_array_equal(arr["test_error"][0, :, 0], arr["test_error"][1, :, 0])
    rows = results.summarise(manifest, runs)
    assert sum(r["best"] for r in rows) == 1 and (out / "summary.csv").exists()
    assert not list(out.glob(".*.tmp"))

    # Resume: a finished configuration is skipped (its file is left untouched) and a
    # missing one is recomputed to the same arrays.
    stamp = (out / "creps__ue50.npz").stat().st_mtime_ns
    before = results.load_npz(out / "creps__ue100.npz")
    (out / "creps__ue100.npz").unlink()
    sweep.run_experiment(exp, out, resume=True, progress=False)
    assert (out / "creps__ue50.npz").stat().st_mtime_ns == stamp
    after = results.load_npz(out / "creps__ue100.npz")
    for k in before:
        if k != "manifest_entry":  # its times differ; the arrays must not
            np.testing.assert_array_equal(before[k], after[k])

    made = figures.draw_all(tmp_path / "res", tmp_path / "figs")
    names = {p.name for p in made}
    assert {"fig2a_rastrigin_landscape.png", "fig2b_rastrigin_learning_curves.pdf"} <= names


def test_scheme_1_files_resume_and_verify(tiny, tiny_sweep, tmp_path):
    """A file whose hash predates the hashed switches (scheme 1) is kept by --resume
    and verified where the switches resolve as they did, and recomputed otherwise."""
    exp = config.load(tiny)
    out = _copy(tiny_sweep, tmp_path / "res")  # sweep.run_experiment(exp, out)
    path = out / "creps__ue50.npz"
    arrays = dict(results.load_npz(path))
    legacy = sweep._config_hash(exp, "creps", 50, 1, None)
    assert legacy != str(arrays["config_hash"])
    arrays["config_hash"] = np.array(legacy)
    results.save_npz(path, **arrays)
    stamp = path.stat().st_mtime_ns
    sweep.run_experiment(exp, out, resume=True, progress=False)
    assert path.stat().st_mtime_ns == stamp  # kept
    assert sweep.verify_numerics(exp, out) == {"creps__ue50.npz": True, "creps__ue100.npz": True}
    manifest = results.load_json(out / "manifest.json")
    assert manifest["configurations"]["creps__ue50.npz"]["hash_scheme"] == 1
    assert manifest["configurations"]["creps__ue100.npz"]["hash_scheme"] == 2
    assert manifest["switches"] == {"pubsve_impl": "xla"}
    # C-REPS with uniform contexts fits no PUBSVE: its implementation is no switch of it.
    assert manifest["configurations"]["creps__ue50.npz"]["switches"] == {}
    sweep.run_experiment(exp.with_algorithm(pubsve_impl="pallas"), out, resume=True, progress=False)
    assert path.stat().st_mtime_ns == stamp
    # For aC-REPS it is: another implementation is another configuration.
    exp_a = dataclasses.replace(exp, methods=("acreps",))
    hashes = {
        impl: sweep.config_hash(exp_a.with_algorithm(pubsve_impl=impl), "acreps", 50, 1, "cpu")
        for impl in ("xla", "pallas")
    }
    assert hashes["xla"] != hashes["pallas"]
    assert hashes["xla"] == sweep.config_hash(exp_a, "acreps", 50, 1, "cpu")  # the default


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_chunked_sweep_equals_one_call(tiny, tiny_sweep, tmp_path):
    # max_batch = 5 over 2 x 3 runs: two chunks and 4 padded runs (more than R = 3).
    one = tiny_sweep
    tiny.write_text(TINY.replace('dtype = "float64"', 'dtype = "float64"\nmax_batch = 5'))
    chunked = sweep.run_experiment(config.load(tiny), tmp_path / "chunked", progress=False)
    for name in ("creps__ue50.npz", "creps__ue100.npz"):
        a, b = results.load_npz(one / name), results.load_npz(chunked / name)
        for k in ("test_error", "W", "Sigma", "eta"):
            np.testing.assert_allclose(a[k], b[k], rtol=1e-9, atol=1e-12)


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_experiments_started_together_equal_one_at_a_time(tiny, tiny_sweep, tmp_path):
    """Two experiments compiling in one shared pool (as ``jcps.paper.reproduce`` starts
    them) give the arrays of each run on its own."""
    from concurrent.futures import ThreadPoolExecutor

    exp_a = config.load(tiny)
    exp_b = config.load(tiny, n_runs=2)
    alone = [tiny_sweep, sweep.run_experiment(exp_b, tmp_path / "alone1", progress=False)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        finishers = [
            sweep.start_experiment(e, tmp_path / f"shared{i}", pool=pool)
            for i, e in enumerate((exp_a, exp_b))
        ]
        shared = [finish(progress=False) for finish in finishers]
    for one, both in zip(alone, shared, strict=True):
        for name in ("creps__ue50.npz", "creps__ue100.npz"):
            a, b = results.load_npz(one / name), results.load_npz(both / name)
            for k in ("test_error", "W", "Sigma"):
                np.testing.assert_array_equal(a[k], b[k])
        manifest = results.load_json(both / "manifest.json")
        assert manifest["last_sweep"]["configurations"] == ["creps__ue50.npz", "creps__ue100.npz"]
        assert all("compile_wait_s" in c for c in manifest["configurations"].values())
        # The time after each run (arrays, file) and the folder's are recorded.
        assert all(
            c["prepare_time_s"] >= 0 and c["write_time_s"] >= 0
            for c in manifest["configurations"].values()
        )
        assert manifest["last_sweep"]["write_folder_s"] >= 0
        # XLA's plan for one chunk's buffers: at least the history it carries.
        assert all(c["memory_planned_bytes"] > 0 for c in manifest["configurations"].values())


CATAPULT = """
[experiment]
name = "catapult"
env = "catapult"
methods = ["creps", "acreps"]
n_runs = 6
n_episodes = 400
chosen_at = 200

[features]
name = "nystroem"
gamma = 10.0

[algorithm]
svr_max_samples = 200
svr_iters = 20

[grid]
update_every = [200]
epsilon = [1.0]
"""


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_catapult_sweep_draws_fig3(tmp_path):
    path = tmp_path / "catapult.toml"
    path.write_text(CATAPULT)
    sweep.run_experiment(config.load(path), tmp_path / "res" / "catapult", progress=False)
    made = {p.name for p in figures.draw_all(tmp_path / "res", tmp_path / "figs")}
    assert {
        "fig3a_catapult_terrain.png",
        "fig3b_catapult_wilcoxon.png",
        "fig3b_catapult_wilcoxon.csv",
        "fig3c_catapult_learning_curves.png",
    } <= made
    rows = results.load_npz(tmp_path / "res" / "catapult" / "acreps__ue200.npz")
    assert np.all(np.isfinite(rows["test_error"]))


@pytest.mark.slow
def test_sharded_over_four_host_devices_equals_one_device(tiny, tmp_path):
    """The batch of runs sharded over 4 forced CPU devices gives the same arrays."""
    import os
    import subprocess

    # The paper's value baseline: with the default one (13 features) the runs' batched
    # LAPACK SVDs on 4 CPU devices at once deadlock in jaxlib 0.10.2's shared thread
    # pool (the warning below says so); the sharding is what is tested here.
    text = tiny.read_text().replace("[hyper]", '[algorithm]\nvalue_features = "policy"\n\n[hyper]')
    tiny.write_text(text)
    one = sweep.run_experiment(config.load(tiny), tmp_path / "one", progress=False)
    env = os.environ | {
        "XLA_FLAGS": "--xla_force_host_platform_device_count=4",
        "JAX_PLATFORMS": "cpu",
    }
    code = (
        "import jax, sys; assert len(jax.devices()) == 4, jax.devices();"
        "from jcps import config, sweep;"
        f"sweep.run_experiment(config.load({str(tiny)!r}), {str(tmp_path / 'four')!r},"
        " progress=False)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, check=True, timeout=300, capture_output=True
    )
    assert "4 CPU devices" in done.stderr.decode()  # warned: several CPU devices can hang
    manifest = results.load_json(tmp_path / "four" / "manifest.json")
    assert manifest["device"]["count"] == 4
    for name in ("creps__ue50.npz", "creps__ue100.npz"):
        a, b = results.load_npz(one / name), results.load_npz(tmp_path / "four" / name)
        for k in ("test_error", "W", "Sigma", "eta", "kl"):
            np.testing.assert_allclose(a[k], b[k], rtol=SHAPE_RTOL, atol=1e-12)


@pytest.mark.slow
def test_sigkill_then_resume_equals_an_uninterrupted_sweep(tiny, tiny_sweep, tmp_path):
    """Kill a sweep process (SIGKILL) once its first configuration is written, resume
    it, and get the same arrays as an uninterrupted sweep; no temporary file is left."""
    import os
    import signal
    import subprocess
    import time

    whole = tiny_sweep
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "jcps.experiment.sweep", str(tiny), "--out", str(out), "--quiet"]
    env = os.environ | {"JAX_PLATFORMS": "cpu"}
    proc = subprocess.Popen(cmd, env=env)
    deadline = time.time() + 300
    while not (out / "creps__ue50.npz").exists() and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (out / "creps__ue50.npz").exists()
    subprocess.run([*cmd, "--resume"], env=env, check=True, timeout=300)
    assert not list(out.glob(".*.tmp"))
    for name in ("creps__ue50.npz", "creps__ue100.npz"):
        a, b = results.load_npz(whole / name), results.load_npz(out / name)
        assert set(a) == set(b)
        for k in set(a) - {"manifest_entry"}:  # the entry holds times
            np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.slow
def test_two_distributed_processes_equal_one_process(tiny, tiny_sweep, tmp_path):
    """``--distributed``: two jax.distributed processes on localhost (one CPU device
    each, gloo collectives) shard the runs between them and write the same arrays."""
    import os
    import socket
    import subprocess

    one = tiny_sweep
    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        port = sock.getsockname()[1]
    out = tmp_path / "two"
    env = os.environ | {"JAX_PLATFORMS": "cpu"}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jcps.experiment.sweep",
                str(tiny),
                "--out",
                str(out),
                "--quiet",
                "--distributed",
                "--coordinator",
                f"localhost:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
            ],
            env=env,
        )
        for i in range(2)
    ]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    manifest = results.load_json(out / "manifest.json")
    assert manifest["device"]["processes"] == 2 and manifest["device"]["count"] == 2
    for name in ("creps__ue50.npz", "creps__ue100.npz"):
        a, b = results.load_npz(one / name), results.load_npz(out / name)
        for k in ("test_error", "W", "Sigma", "eta", "kl"):
            np.testing.assert_allclose(a[k], b[k], rtol=SHAPE_RTOL, atol=1e-12)


def test_a_device_sweeps_dirty_tree_resolves_to_the_commit_it_ran(tmp_path, monkeypatch):
    """The device copies the tree with a .git from the session's start: the sweep
    records that commit as dirty with the diff's hash. --verify finds the descendant
    commit with exactly that diff; a different diff resolves to nothing."""
    import hashlib
    import subprocess

    from jcps.experiment import provenance

    def git(*args):
        return subprocess.run(
            ["git", *args], cwd=tmp_path, capture_output=True, text=True, check=True
        ).stdout

    git("init", "-q")
    git("config", "user.email", "t@t")
    git("config", "user.name", "t")
    (tmp_path / "a.py").write_text("x = 1\n")
    git("add", "a.py")
    git("commit", "-qm", "A")
    a = git("rev-parse", "HEAD").strip()
    (tmp_path / "a.py").write_text("x = 2\n")
    git("commit", "-qam", "B")
    b = git("rev-parse", "HEAD").strip()
    (tmp_path / "a.py").write_text("x = 3\n")
    git("commit", "-qam", "C")
    monkeypatch.setattr(provenance, "_git", git)
    diff = git("diff", a, b, "--", ".", ":(exclude)results")
    recorded = {"commit": a, "dirty": True, "dirty_files": ["a.py"],
                "diff_sha256": hashlib.sha256(diff.encode()).hexdigest()}  # fmt: skip
    assert provenance.resolve_commit(recorded) == b
    git_record = provenance.resolved_git(recorded)
    assert git_record["commit"] == b and git_record["dirty"] is False
    assert git_record["recorded"] == recorded
    assert provenance.resolved_git(git_record) == git_record  # verifying again changes nothing
    p = {"commit": b, "dirty": False, "diff_sha256": None, "recorded_commit": a}
    assert results.commit_note(p).startswith(f"commit {b[:10]} (clean; recorded as {a[:10]}")
    assert provenance.resolve_commit(recorded | {"diff_sha256": "0" * 64}) is None
    assert provenance.resolve_commit(recorded | {"dirty_files": ["new.py"]}) is None
    assert provenance.resolve_commit(recorded | {"dirty": False}) is None
    # A file new since the recorded commit was untracked on the device: the record
    # hashes the tracked files' diff, then its name and content (``git_state``).
    c = git("rev-parse", "HEAD").strip()
    (tmp_path / "a.py").write_text("x = 4\n")
    (tmp_path / "n.py").write_text("y = 1\n")
    git("add", "a.py", "n.py")
    git("commit", "-qm", "D")
    d = git("rev-parse", "HEAD").strip()
    text = git("diff", c, d, "--", "a.py") + "\nn.py\n" + hashlib.sha256(b"y = 1\n").hexdigest()
    device = {"commit": c, "dirty": True, "dirty_files": ["a.py", "n.py"],
              "diff_sha256": hashlib.sha256(text.encode()).hexdigest()}  # fmt: skip
    assert provenance.resolve_commit(device) == d


def test_benchmark_json_names_its_code_packages_and_solvers():
    """``make bench`` and the scaling benchmark store where their numbers come from."""
    from benchmarks import run
    from jcps.core import pubsve, svr
    from jcps.core import reps_dual as creps

    p = run.provenance()
    assert p["git"]["commit"] == sweep.git_provenance()["commit"]
    assert len(p["git"]["commit"]) == 40 or p["git"]["commit"] == "unknown"
    assert p["versions"]["jax"] == sweep.package_versions()["jax"]
    assert p["solvers"] == {"creps": creps.VERSION, "pubsve": pubsve.VERSION, "svr": svr.VERSION}
    assert p["host"] and p["cpu"] == sweep.host_cpu()


def test_timing_files_name_their_code_packages_and_machine():
    """``run_record``: what ``jcps.paper.reproduce``'s timing file stores beside its times."""
    import jax

    from jcps.experiment import provenance

    r = provenance.run_record()
    assert r["git"]["commit"] == sweep.git_provenance()["commit"]
    assert r["versions"] == sweep.package_versions()
    d = jax.devices()
    assert r["device"] == {
        "platform": d[0].platform,
        "kind": d[0].device_kind,
        "count": len(d),
        "host": r["device"]["host"],
        "cpu": sweep.host_cpu(),
    }
    assert r["device"]["host"]


def test_provenance_counts_an_untracked_link_to_a_folder(monkeypatch, tmp_path):
    """An untracked link (a virtual environment linked into a worktree, say) makes the
    tree dirty by its target; reading it as a file used to lose the whole record."""
    from jcps.experiment import provenance

    (tmp_path / "env").mkdir()
    (tmp_path / "venv").symlink_to(tmp_path / "env")

    def fake_git(*args):
        if args[-1] == "--show-toplevel":
            return f"{tmp_path}\n"
        if args[-1] == "HEAD":
            return "a" * 40 + "\n"
        return "venv\0" if "ls-files" in args else ""

    monkeypatch.setattr(provenance, "_git", fake_git)
    p = provenance.git_provenance()
    assert p["commit"] == "a" * 40 and p["dirty"] and p["dirty_files"] == ["venv"]
    assert p["diff_sha256"] is not None


def test_written_note_says_which_files_have_no_record():
    p = {"commit": "a" * 40, "dirty": False}
    assert results.written_note(p | {"written_at": {"unrecorded": 3}}) == (
        "each file's commit and processor unrecorded (3 files written before they were)"
    )
    mixed = {"written_at": {"a" * 10: 1, "b" * 10: 2}, "written_on": {"X, avx2": 3}}
    assert results.written_note(p | mixed) == (
        f"files written at {'a' * 10} (1), {'b' * 10} (2); on X, avx2 (3)"
    )


def test_host_cpu_names_x86_and_arm_processors(monkeypatch, tmp_path):
    import builtins

    x86 = "processor\t: 0\nmodel name\t: AMD EPYC\ncpu family\t: 26\nmodel\t\t: 2\n"
    x86 += "cache size\t: 1024 KB\nflags\t\t: fpu sse4_2 avx avx2 avx512f\n\nprocessor\t: 1\n"
    arm = "processor\t: 0\nFeatures\t: fp asimd sve sve2\nCPU implementer\t: 0x41\n"
    arm += "CPU part\t: 0xd4f\n\n"
    real_open = builtins.open
    for text, expected in (
        (x86, "AMD EPYC (family 26, model 2), avx512f, 1024 KB"),
        (arm, "(implementer 0x41, part 0xd4f), sve2"),
    ):
        (tmp_path / "cpuinfo").write_text(text)
        monkeypatch.setattr(
            builtins,
            "open",
            lambda f, *a, **k: real_open(
                tmp_path / "cpuinfo" if f == "/proc/cpuinfo" else f, *a, **k
            ),
        )
        assert sweep.host_cpu().endswith(expected)
        monkeypatch.setattr(builtins, "open", real_open)


def test_verify_resolves_each_configurations_own_commit():
    """A device sweep's entries name the dirty recorded commit; once the record is
    resolved they name the clean commit that ran, keeping what they said."""
    from jcps.experiment import hashing

    recorded = {"commit": "a" * 40, "dirty": True}
    manifest = {
        "git": {"commit": "b" * 40, "dirty": False, "recorded": recorded},
        "git_commit": "b" * 40,
        "configurations": {"x.npz": {"git_commit": "a" * 40 + "-dirty"},
                           "y.npz": {"git_commit": "c" * 40}},
    }  # fmt: skip
    hashing._resolve_entries(manifest)
    assert manifest["configurations"]["x.npz"]["git_commit"] == "b" * 40
    assert manifest["configurations"]["x.npz"]["git_commit_recorded"] == "a" * 40 + "-dirty"
    assert manifest["configurations"]["y.npz"] == {"git_commit": "c" * 40}  # another sweep's
