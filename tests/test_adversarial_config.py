"""Experiment files and sweeps refuse what they cannot run before anything is
allocated or compiled (issue 38, classes 2 and 3): every size is bounded or its planned
memory checked against the machine's; names are folder names; every path and type
error is one ConfigError (one ``error:`` line of the CLI) naming the file and the key.
And the sweep CLI's overrides (issue 37): ``--set``, ``--seed``, typo suggestions, one
progress line for a finished sweep resumed.

Nothing here compiles but ``test_the_estimate_is_within_a_small_factor_of_xlas_plan``.
"""

import json
import time

import numpy as np
import pytest

from jcps.experiment import config, sweep, sweep_cli

BASE = """
[experiment]
name = "tiny"
env = "rastrigin"
methods = ["creps"]
n_runs = 2
n_episodes = 100

[features]
name = "quadratic"

[grid]
update_every = [50]
"""

# bytes: the same refusals on every machine (JCPS_MEMORY_BYTES); the committed
# experiments' largest plan is catapult_ridge's default profile (1,800 runs a call).
BUDGET = 16e9


@pytest.fixture(autouse=True)
def budget(monkeypatch):
    monkeypatch.setenv("JCPS_MEMORY_BYTES", str(int(BUDGET)))


def write(tmp_path, text, name="x.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def edit(experiment="", tables="", **replace):
    """BASE with [experiment] lines added, tables appended and text replaced."""
    text = BASE.replace("n_episodes = 100\n", f"n_episodes = 100\n{experiment}\n")
    for old, new in replace.items():
        text = text.replace(old.replace("__", " = "), new)
    return text + "\n" + tables + "\n"


def refused(tmp_path, text, match):
    path = write(tmp_path, text)
    with pytest.raises(config.ConfigError, match=match) as err:
        config.load(path)
    assert str(path) in str(err.value)  # every error names the file
    return str(err.value)


# --- 1. sizes: bounded, or their planned memory checked, before compute ------------

BIG = 1_000_000_000


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (edit(n_runs__2=f"n_runs = {BIG}"), r"n_runs = 1,000,000,000 x 1 grid points"),
        (
            edit(n_runs__2="n_runs = 1_000_000", n_episodes__100="n_episodes = 4800"),
            r"n_runs = 1,000,000 x 1 grid points",
        ),
        (
            edit(n_episodes__100="n_episodes = 2_000_000_000"),
            r"history, .*n_episodes = 2,000,000,000",
        ),
        (
            edit(tables=f"[algorithm]\nn_samples_per_update = {BIG}"),
            r"training set, .*n_samples_per_update = 1,000,000,000",
        ),
        (
            edit(tables=f"[algorithm]\ncontinuous_candidates = {BIG}", creps="creps+continuous"),
            r"continuous choice, .*continuous_candidates = 1,000,000,000",
        ),
        (
            edit(tables=f"[algorithm]\ncontinuous_memory = {BIG}", creps="creps+continuous"),
            r"continuous_memory = 1,000,000,000",
        ),
        (
            edit(quadratic='nystroem"\nn_components = 10_000_000\n#"'),
            r"features' fit, .*n_components = 10,000,000",
        ),
        (
            edit(tables=f"[algorithm]\npubsve_capacity = {BIG}", creps="acreps"),
            r"PUBSVE's fit, .*pubsve_capacity = 1,000,000,000",
        ),
        (
            edit(tables=f"[algorithm]\nn_training_contexts = {BIG}", creps="creps+active"),
            r"arms, .*n_training_contexts = 1,000,000,000",
        ),
        (edit(tables="[env]\nn_action_dims = 100_000"), r"policy, .*N = 100,000 action dims"),
    ],
)
def test_sizes_beyond_the_machine_are_refused_with_the_estimate(tmp_path, text, match):
    message = refused(tmp_path, text, match)
    assert "plans about" in message and "available (JCPS_MEMORY_BYTES)" in message
    assert "max_batch" in message  # what to do about it


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            edit(n_episodes__100="n_episodes = 1_000_000_000_000"),
            r"n_episodes = 1000000000000 is out",
        ),
        (edit("seed = 18446744073709551616"), r"seed must be an integer in \[0, 2\*\*32 - 1\]"),
        (edit("seed = 4294967296"), r"seed .* got 4294967296"),  # would repeat seed 0
        (edit("seed = -1"), r"seed .* got -1"),
        (edit(n_runs__2="n_runs = 3_000_000_000"), r"n_runs = 3000000000 is out of range"),
        (edit("max_batch = 3_000_000_000"), r"max_batch = 3000000000 is out of range"),
        (
            edit(tables="[algorithm]\nsvr_max_samples = 2_147_483_648"),
            r"svr_max_samples = .* out of",
        ),
        (edit(tables=f"[algorithm]\ndual_iters = {BIG}"), r"dual_iters = 1,000,000,000 iterations"),
        (edit(tables="[algorithm]\nsvr_iters = 200_000"), r"svr_iters = 200,000 iterations"),
        (edit(tables="[algorithm]\npubsve_max_sweeps = 200_000"), r"pubsve_max_sweeps = 200,000"),
        (edit(tables="[env]\nn_context_dims = 12"), r"n_test\^n_context_dims = 11\^12"),
        (
            edit(tables="[env]\nn_context_dims = 100"),
            r"100 context dimensions; at least 1, at most 64",
        ),
        (edit(tables="[env]\nn_context_dims = 0"), r"0 context dimensions"),
        (edit(tables="[env]\nn_action_dims = 0"), r"0 action dimensions; at least 1"),
        (edit(tables="[env]\nn_test = 400\nn_context_dims = 2"), r"400\^2 = 160,000 test contexts"),
        (edit(tables=f"[env]\nseed = {2**70}"), r"\[env\] seed = .* out of range"),
        (edit(update_every__="update_every = [50, 50]\n#"), r"update_every: 50 is listed twice"),
        (
            edit(rastrigin="catapult", tables="[env]\nn_test = 1_000_000"),
            r"n_test = 1,000,000 test contexts",
        ),
        (
            edit(
                update_every__=f"epsilon = [{', '.join(['1.0'] * 1000)}]\n"
                f"sigma0 = [{', '.join(['1.0'] * 1000)}]\nupdate_every = "
            ),
            r"\[grid\] has 1,000,000 points \(epsilon 1000 x sigma0 1000\)",
        ),
    ],
)
def test_counts_are_bounded_before_anything_multiplies_them(tmp_path, text, match):
    refused(tmp_path, text, match)


def test_a_jax_key_means_the_same_up_to_the_seed_bound_only():
    import jax

    def key(seed, x64):
        with jax.enable_x64(x64):  # the sweep makes float64 experiments' keys with x64
            return np.asarray(jax.random.key_data(jax.random.key(seed))).tolist()

    assert key(config.SEED_LIMIT, False) == key(config.SEED_LIMIT, True) == [0, 2**32 - 1]
    # one more: seed 0's key without x64, another with it
    assert key(config.SEED_LIMIT + 1, False) == key(0, False) != key(config.SEED_LIMIT + 1, True)


def test_max_batch_bounds_the_device_call_and_the_grid_is_checked_at_once(tmp_path):
    many = edit(n_runs__2="n_runs = 100_000", n_episodes__100="n_episodes = 4800")
    refused(tmp_path, many, "100,000 runs")
    exp = config.load(
        write(
            tmp_path,
            edit(
                "max_batch = 1000",
                **{"n_runs = 2": "n_runs = 100_000", "n_episodes = 100": "n_episodes = 4800"},
            ),
        )
    )
    plan = config.planned_memory(exp, "creps", 50)
    assert plan.runs_per_call == 1000 and plan.device_bytes < BUDGET / 10
    # 90,000 grid points are validated as two arrays, not point by point
    t = time.perf_counter()
    axes = f"epsilon = [{', '.join(['0.5'] * 300)}]\nsigma0 = [{', '.join(['1.0'] * 300)}]\n"
    exp = config.load(write(tmp_path, edit(**{"update_every = ": axes + "update_every = "})))
    assert len(exp.grid["epsilon"]) == 300 and time.perf_counter() - t < 20
    bad = axes.replace("0.5]", "-0.5]")
    refused(
        tmp_path,
        edit(**{"update_every = ": bad + "update_every = "}),
        "epsilon must be finite and > 0, got -0.5",
    )


def test_every_committed_experiment_fits_the_budget():
    """All load within 16 GB (their largest, catapult_ridge's default profile, plans
    11.7 GB: 1,800 runs a call); each paper profile's configurations within 8 GB."""
    for path in sorted((config.Path(__file__).parent.parent / "experiments").rglob("*.toml")):
        for profile in (None, "quick", "paper"):
            exp = config.load(path, profile=profile)  # refused above the budget
            for m in exp.methods:
                for ue in exp.update_every:
                    plan = config.planned_memory(exp, m, ue)
                    total = plan.device_bytes + plan.host_bytes
                    assert total < (BUDGET / 2 if profile == "paper" else BUDGET), (path, m, ue)


def test_the_budget_is_the_environment_variable_or_the_machines(monkeypatch, tmp_path):
    monkeypatch.setenv("JCPS_MEMORY_BYTES", "1e4")
    message = refused(tmp_path, BASE, r"more than the 10 kB this machine has available")
    assert "JCPS_MEMORY_BYTES" in message
    monkeypatch.setenv("JCPS_MEMORY_BYTES", "lots")
    refused(tmp_path, BASE, "JCPS_MEMORY_BYTES must be a number of bytes, got 'lots'")
    monkeypatch.delenv("JCPS_MEMORY_BYTES")
    free, how = config.available_memory()
    assert free > 0 and ("MemAvailable" in how or "SC_AVPHYS_PAGES" in how)


def test_other_profiles_are_bounded_but_not_held_to_this_machine(tmp_path, monkeypatch):
    text = BASE + "\n[profile.paper]\nn_runs = 1_000_000\nn_episodes = 4800\n"
    path = write(tmp_path, text)
    config.load(path)  # the paper profile's memory: checked where it runs
    with pytest.raises(config.ConfigError, match="n_runs = 1,000,000 x 1 grid"):
        config.load(path, profile="paper")
    refused(tmp_path, text.replace("1_000_000", "3_000_000_000"), r"\[profile.paper\]: .*n_runs")


def test_a_device_limit_is_checked_when_the_sweep_starts(tmp_path, monkeypatch, capsys):
    exp = config.load(write(tmp_path, BASE))
    monkeypatch.delenv("JCPS_MEMORY_BYTES")  # a budget of one's own replaces the device's
    monkeypatch.setattr(config, "available_memory", lambda: (int(BUDGET), "the host"))
    with pytest.raises(config.ConfigError, match=r"more than the device's 1 kB"):
        config.check_memory(exp, device_limit=1000)
    monkeypatch.setattr(sweep, "device_memory_limit", lambda device: 1000)
    compiled = []
    monkeypatch.setattr(sweep, "_compiler", lambda *a: compiled.append(a))
    assert sweep.main([str(tmp_path / "x.toml"), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "device's 1 kB" in err and not compiled


def test_the_estimate_is_within_a_small_factor_of_the_stored_sweeps_plans():
    """Every stored configuration's manifest entry has XLA's plan of its device call
    (CPU and H200 sweeps of the committed experiments): the estimate lies within
    [1/2, 5] of it (0.65 to 1.75 on CPUs; up to 4.3 for aC-REPS on GPUs)."""
    root = config.Path(__file__).parent.parent
    ratios = []
    for path in sorted((root / "results").rglob("manifest.json")):
        manifest = json.loads(path.read_text())
        cfg = manifest.get("config", {})
        files = list((root / "experiments").rglob(f"{cfg.get('name')}.toml"))
        if not files:
            continue
        profile = None if cfg.get("profile") in (None, "default") else cfg["profile"]
        keys = ("n_runs", "n_episodes", "chosen_at")
        exp = config.load(files[0], profile=profile, **{k: cfg[k] for k in keys})
        for entry in manifest["configurations"].values():
            method, ue = entry.get("method"), entry.get("update_every")
            if "memory_planned_bytes" not in entry or method not in exp.methods:
                continue
            plan = config.planned_memory(exp, method, ue, entry.get("device_count", 1))
            ratios.append(plan.device_bytes / entry["memory_planned_bytes"])
    if not ratios:
        pytest.skip("no stored results with XLA's plans")
    assert len(ratios) > 50 and 1 / 2 < min(ratios) and max(ratios) < 5, (min(ratios), max(ratios))


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_the_estimate_is_within_a_small_factor_of_xlas_plan(tmp_path):
    """The one test that compiles: PUBSVE, the SVR and the Nyström features in a run."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from jcps import envs

    text = edit(n_runs__2="n_runs = 4", creps="acreps", quadratic='nystroem"\n#"')
    exp = config.load(write(tmp_path, text.replace("n_episodes = 100", "n_episodes = 400")))
    env = envs.make(exp.env, **exp.env_kwargs)
    mesh = Mesh(np.array(jax.devices()[:1]), ("runs",))
    lay = sweep._layout(exp, 1)
    chunks = sweep._inputs(exp, lay, NamedSharding(mesh, PartitionSpec("runs")))
    sw = sweep.switches(exp, "cpu")
    _, compiled, _ = sweep._compiler(exp, env, sw, chunks[0], mesh, 1, None)("acreps", 50, "x")
    m = compiled.memory_analysis()
    xla = m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
    ratio = config.planned_memory(exp, "acreps", 50).device_bytes / xla
    assert 1 / 3 < ratio < 3, ratio


# --- 2. names are names; paths and types are errors that name them ------------------


@pytest.mark.parametrize("name", ["../../x", "/tmp/elsewhere", "", " ", ".", "..", "a/b", "a\\b"])
def test_experiment_names_are_folder_names(tmp_path, name):
    text = BASE.replace('name = "tiny"', f"name = {json.dumps(name)}")
    message = refused(tmp_path, text, r"\[experiment\] name must be a folder name")
    assert message.endswith(f"got {name!r}")


def test_a_bad_name_from_the_cli_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = write(tmp_path, BASE)
    assert sweep.main([str(path), "--set", 'name="../escaped"']) == 2
    assert "name must be a folder name" in capsys.readouterr().err
    assert not (tmp_path.parent / "escaped").exists() and not (tmp_path / "results").exists()


def test_paths_that_are_no_files_are_errors_before_compute(tmp_path, capsys, monkeypatch):
    compiled = []
    monkeypatch.setattr(sweep, "_compiler", lambda *a: compiled.append(a))
    (tmp_path / "folder.toml").mkdir()
    with pytest.raises(config.ConfigError, match=r"folder.toml is a directory, not a TOML file"):
        config.load(tmp_path / "folder.toml")
    assert sweep.main([str(tmp_path / "folder.toml")]) == 2
    assert capsys.readouterr().err.startswith("error: experiment file")
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(config.ConfigError, match=r"binary.toml is not text \(UTF-8\)"):
        config.load(tmp_path / "binary.toml")

    path, out = write(tmp_path, BASE), tmp_path / "out"
    (out / "creps__ue50.npz").mkdir(parents=True)
    for resume in ([], ["--resume"]):
        assert sweep.main([str(path), "--out", str(out), "--quiet", *resume]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "creps__ue50.npz is a directory" in err
    (out / "creps__ue50.npz").rmdir()
    (out / "manifest.json").mkdir()
    assert sweep.main([str(path), "--out", str(out), "--quiet"]) == 2
    assert "manifest.json is a directory" in capsys.readouterr().err
    assert not compiled


@pytest.mark.parametrize(
    ("manifest", "what"),
    [
        ([1, 2], "a JSON list, not an object"),
        ("text", "a JSON str"),
        ({"configurations": []}, "its 'configurations' is a list"),
        ({"configurations": {"creps__ue50.npz": 3}}, "an entry of its 'configurations'"),
        ({"device": "cpu"}, "its 'device' is not an object"),
    ],
)
def test_a_manifest_of_another_shape_is_an_error(tmp_path, capsys, monkeypatch, manifest, what):
    compiled = []
    monkeypatch.setattr(sweep, "_compiler", lambda *a: compiled.append(a))
    path, out = write(tmp_path, BASE), tmp_path / "out"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert sweep.main([str(path), "--out", str(out), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("error: ") and "manifest.json is no results manifest" in err and what in err
    )
    assert sweep.main([str(path), "--out", str(out), "--verify"]) == 2
    assert "no results manifest" in capsys.readouterr().err
    assert json.loads((out / "manifest.json").read_text()) == manifest and not compiled


def test_verify_without_a_manifest_is_an_error(tmp_path, capsys):
    assert (
        sweep.main([str(write(tmp_path, BASE)), "--out", str(tmp_path / "none"), "--verify"]) == 2
    )
    assert "manifest.json is not there" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("tables", "match"),
    [
        ('[env]\nn_test = "abc"', r"\[env\] n_test must be of type int, got 'abc' \(str\)"),
        ("[env]\nn_test = 11.0", r"\[env\] n_test must be of type int, got 11.0"),
        ("[env]\nn_context_dims = true", r"\[env\] n_context_dims must be of type int, got True"),
        ("[env]\nseed = [1]", r"\[env\] seed must be of type int"),
        (
            '[algorithm]\npubsve_capacity = "64"',
            r"\[algorithm\] pubsve_capacity must be of type int",
        ),
        ("[features]\nn_components = 1.5", r"\[features\] n_components must be of type int"),
        ("[profile.quick]\nn_runs = []", r"\[profile.quick\]: .*n_runs must be of type int"),
    ],
)
def test_type_errors_name_the_file_and_the_key(tmp_path, tables, match):
    text = (
        BASE.replace("[features]\n", "[features]\n" + tables.split("\n", 1)[1] + "\n")
        if tables.startswith("[features]")
        else BASE + "\n" + tables + "\n"
    )
    refused(tmp_path, text, match)


def test_env_annotations_keep_the_values_that_loaded_before(tmp_path):
    text = (
        BASE.replace('"rastrigin"', '"catapult"') + "\n[env]\nvelocity_penalty = 0\nn_test = 11\n"
    )
    exp = config.load(write(tmp_path, text))
    assert exp.env_kwargs == {"velocity_penalty": 0.0, "n_test": 11}
    assert isinstance(exp.env_kwargs["velocity_penalty"], float) and exp.env_shape == (1, 2, 11)
    refused(
        tmp_path,
        text.replace("velocity_penalty = 0", 'velocity_penalty = "0"'),
        "must be of type float",
    )


# --- 3. typos, --set, --seed, one progress line on resume ---------------------------


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("n_runs = 2", "n_run = 2", r"unknown key \[experiment\] n_run \(did you mean n_runs\?\)"),
        ("[grid]", "[gird]", r"unknown section \[gird\] \(did you mean grid\?\)"),
        ("[grid]", "[algorithm]\npubsve_capacty = 8\n[grid]", r"did you mean pubsve_capacity\?"),
        (
            "[grid]",
            "[grid]\nepsilom = [1.0]",
            r"unknown key \[grid\] epsilom \(did you mean epsilon\?\)",
        ),
        (
            "[grid]",
            "[env]\nn_tset = 3\n[grid]",
            r"unknown key \[env\] n_tset for rastrigin \(did you mean n_test\?\)",
        ),
    ],
)
def test_typos_name_the_file_and_the_closest_key(tmp_path, old, new, match):
    refused(tmp_path, BASE.replace(old, new), match)


def test_a_profile_typo_and_the_cli_error_line(tmp_path, capsys):
    path = write(tmp_path, BASE + "\n[profile.quick]\nn_runs = 1\n")
    with pytest.raises(
        config.ConfigError, match=r"no \[profile.quik\] table \(did you mean quick\?\)"
    ):
        config.load(path, profile="quik")
    assert sweep.main([str(path.with_name("y.toml"))]) == 2
    path.write_text(BASE.replace("n_runs = 2", "n_run = 2"))
    assert sweep.main([str(path)]) == 2
    err = capsys.readouterr().err.splitlines()[-1]
    assert err.startswith(f"error: {path}: unknown key [experiment] n_run (did you mean n_runs?)")


def test_parse_assignment_reads_toml_literals_else_text():
    assert config.parse_assignment("n_runs=4") == ("n_runs", 4)
    assert config.parse_assignment("hyper.epsilon = 0.5") == ("hyper.epsilon", 0.5)
    assert config.parse_assignment("grid.epsilon=[0.5, 1.0]") == ("grid.epsilon", [0.5, 1.0])
    assert config.parse_assignment('name="a b"') == ("name", "a b")
    assert config.parse_assignment("dtype=float64") == ("dtype", "float64")
    assert config.parse_assignment("x=") == ("x", "")
    for bad in ("n_runs", "=4", ""):
        with pytest.raises(config.ConfigError, match="write KEY=VALUE"):
            config.parse_assignment(bad)


PROFILED = (
    BASE.replace("[grid]", "[algorithm]\ndual_iters = 10\n\n[grid]\nepsilon = [0.5, 1.0]")
    + """
[profile.quick]
n_runs = 1

[profile.quick.algorithm]
dual_iters = 12

[profile.quick.grid]
epsilon = [2.0]
"""
)


def cli_experiment(*argv):
    return sweep._load(sweep_cli.parser().parse_args(list(argv)))


def test_set_overrides_any_table_and_wins_over_the_profile(tmp_path):
    path = str(write(tmp_path, PROFILED))
    exp = cli_experiment(path, "--profile", "quick", "--set", "n_runs=4", "--seed", "7")
    assert (exp.n_runs, exp.seed, exp.algorithm["dual_iters"], exp.grid) == (
        4,
        7,
        12,
        {"epsilon": (2.0,)},
    )
    exp = cli_experiment(
        path, "--profile", "quick",
        "--set", "algorithm.dual_iters=15", "--set", "grid.epsilon=[0.1, 0.2]",
        "--set", "env.n_test=11", "--set", "features.name=affine", "--set", "dtype=float64",
        "--set", "experiment.n_episodes=200", "--set", "grid.update_every=[100]",
    )  # fmt: skip
    assert exp.algorithm["dual_iters"] == 15 and exp.grid == {"epsilon": (0.1, 0.2)}
    assert exp.env_kwargs == {"n_test": 11} and exp.features.name == "affine"
    assert (exp.dtype, exp.n_episodes, exp.update_every, exp.n_runs) == ("float64", 200, (100,), 1)
    # hyper.KEY fixes the value: its [grid] axis (the file's and the profile's) is dropped
    exp = cli_experiment(path, "--profile", "quick", "--set", "hyper.epsilon=0.25")
    assert exp.grid == {} and exp.hyper["epsilon"] == 0.25
    exp = cli_experiment(path, "--set", "hyper.epsilon=0.25")
    assert exp.grid == {} and exp.hyper["epsilon"] == 0.25
    assert config.load(path, profile="quick").grid == {"epsilon": (2.0,)}  # the file unchanged


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (
            ["--set", "epsilon=0.5"],
            r"--set epsilon: no such key \(did you mean hyper.epsilon or grid.epsilon\?\)",
        ),
        (["--set", "n_rusn=4"], r"--set n_rusn: no such key \(did you mean n_runs\?\)"),
        (["--set", "hyperr.epsilon=0.5"], r"--set hyperr.epsilon: .*SECTION one of"),
        (["--set", "n_runs"], "write KEY=VALUE"),
        (["--set", "n_runs=4.5"], r"n_runs must be of type int, got 4.5"),
        (["--set", "algorithm.pubsve_capacty=4"], r"did you mean pubsve_capacity\?"),
        (["--seed", "-3"], r"seed must be an integer in \[0, 2\*\*32 - 1\], got -3"),
        (["--seed", str(2**40)], r"seed .* got 1099511627776"),
        (["--episodes", str(10**12)], r"n_episodes = 1000000000000 is out of range"),
    ],
)
def test_bad_overrides_are_one_error_line(tmp_path, capsys, argv, match):
    path = write(tmp_path, PROFILED)
    assert sweep.main([str(path), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1
    with pytest.raises(config.ConfigError, match=match):
        cli_experiment(str(path), *argv)


def test_help_documents_set_and_seed():
    text = " ".join(sweep_cli.parser().format_help().split())
    for words in (
        "--set KEY=VALUE",
        "SECTION.KEY",
        "hyper.epsilon=0.5",
        "TOML literal",
        "--seed",
        "JCPS_MEMORY_BYTES",
    ):
        assert words in text, words


def test_a_finished_sweep_resumed_prints_one_progress_line(tmp_path, capsys, monkeypatch):
    exp = config.load(write(tmp_path, BASE))
    monkeypatch.setattr(sweep._Sweep, "write_folder", lambda self, progress: None)
    done = sweep._Sweep(
        exp, None, tmp_path, {}, [], [], [], sweep._layout(exp, 1), [], 2, None, None
    )
    assert done.finish(progress=True) == tmp_path
    err = capsys.readouterr().err
    assert err.count("tiny") == 1 and "2/2 configurations already in" in err
    done.finish(progress=False)
    assert capsys.readouterr().err == ""
