"""Components written outside jcps: a method with its own traced hyperparameter and
a context selection, each one module (``tests/plugins/``) plus one registry line,
run through the sweep from a TOML file with method and selection as two axes."""

import numpy as np
import pytest

from jcps import methods, selection
from jcps.core.features import FeatureSpec
from jcps.engine import schema
from jcps.experiment import config, results, sweep

TOML = """
[experiment]
name = "plugins"
env = "rastrigin"
methods = ["creps", "decayed_creps"]
context_selection = ["uniform", "stratified"]
n_runs = 3
n_episodes = 150

[features]
name = "quadratic"

[hyper]
ridge = 1e-10

[grid]
update_every = [50]
epsilon_decay = [0.5, 1.0]
"""


@pytest.fixture
def registered(monkeypatch):
    """The two registry lines (undone after the test)."""
    monkeypatch.setitem(methods.REGISTRY, "decayed_creps", ("tests.plugins.decayed_creps", "dC"))
    monkeypatch.setitem(selection.REGISTRY, "stratified", ("tests.plugins.stratified", "LHS"))


def test_unregistered_names_are_refused(tmp_path):
    path = tmp_path / "plugins.toml"
    path.write_text(TOML)
    with pytest.raises(config.ConfigError, match=r"decayed_creps|stratified|epsilon_decay"):
        config.load(path)


@pytest.mark.slow  # compile-heavy: CI's slow tier (make test-slow)
def test_a_new_method_and_selection_run_through_the_sweep(registered, tmp_path):
    path = tmp_path / "plugins.toml"
    path.write_text(TOML)
    exp = config.load(path)
    assert exp.methods == (
        "creps",
        "creps+stratified",
        "decayed_creps",
        "decayed_creps+stratified",
    )
    assert "epsilon_decay" in schema.flat_hyper_names()
    static = exp.static("decayed_creps+stratified", 50)
    assert static.uses == {"policy", "creps", "decayed_creps"} and not static.needs_upper
    out = tmp_path / "out"
    assert sweep.main([str(path), "--out", str(out), "--quiet"]) == 0
    _, runs = results.load_runs(out)
    assert set(runs) == {(m, 50) for m in exp.methods}
    for chosen in ("", "+stratified"):
        base, mine = runs[("creps" + chosen, 50)], runs[("decayed_creps" + chosen, 50)]
        decay = list(mine["epsilon_decay"])
        # decay 1: exactly C-REPS on the same seeds; decay 0.5: ε halves per update
        np.testing.assert_array_equal(mine["test_error"][decay.index(1.0)], base["test_error"][0])
        kl = mine["kl"][decay.index(0.5)]  # [R, U]
        np.testing.assert_allclose(kl, np.broadcast_to([1.0, 0.5, 0.25], kl.shape), rtol=2e-2)
    assert not np.array_equal(
        runs[("creps", 50)]["test_error"], runs[("creps+stratified", 50)]["test_error"]
    )


def test_the_plugin_selection_stratifies(registered):
    import jax

    from tests.plugins import stratified

    static = schema.make_static(
        FeatureSpec("quadratic", 2),
        n_updates=1,
        update_every=8,
        context_selection="stratified",
    )
    u = np.asarray(stratified.contexts(static, jax.random.key(0), np.float32))
    for axis in range(2):
        assert sorted(np.floor(u[:, axis] * 8).astype(int)) == list(range(8))


def test_two_spellings_of_the_axes_are_one_configuration(tmp_path):
    """``methods = ["creps+active", ...]`` (the stored results' spelling) and
    ``methods = ["creps"]`` with ``context_selection = [...]`` name the same
    configurations, with the same hashes: stored results resume under either."""
    root = config.Path(__file__).resolve().parent.parent
    text = (root / "experiments" / "catapult_active.toml").read_text()
    old = config.load(root / "experiments" / "catapult_active.toml", profile="quick")
    new_text = text.replace(
        'methods = ["creps+round_robin", "creps+active"]',
        'methods = ["creps"]\ncontext_selection = ["round_robin", "active"]',
    )
    assert new_text != text
    path = tmp_path / "catapult_active.toml"
    path.write_text(new_text)
    new = config.load(path, profile="quick")
    assert new.methods == old.methods == ("creps+round_robin", "creps+active")
    assert new.configurations == [("creps", "round_robin"), ("creps", "active")]
    for name in old.methods:
        assert sweep._config_hash(new, name, 200) == sweep._config_hash(old, name, 200)
    stored = results.load_npz(
        root / "results" / "quick" / "catapult_active" / "creps+active__ue200.npz"
    )
    assert str(stored["config_hash"]) == sweep.config_hash(new, "creps+active", 200, 1, "cpu")


def test_a_changed_default_is_hashed_where_a_file_leaves_it_to_the_default(tmp_path):
    """ridge's default moved from 1e-4 to 1e-10: a file that leaves ridge out no longer
    hashes as one computed with 1e-4 (which the old default gave it), and a file that
    names ridge hashes as it always did."""
    from jcps.experiment import hashing

    base = (
        TOML.replace("[hyper]\nridge = 1e-10\n", "[hyper]\n")
        .replace(
            'methods = ["creps", "decayed_creps"]\ncontext_selection = ["uniform", "stratified"]',
            'methods = ["creps"]',
        )
        .replace("epsilon_decay = [0.5, 1.0]", "")
    )
    files = {}
    for name, hyper in (("none", ""), ("old", "ridge = 1e-4\n"), ("new", "ridge = 1e-10\n")):
        path = tmp_path / f"{name}.toml"
        path.write_text(base.replace("[hyper]\n", "[hyper]\n" + hyper))
        files[name] = config.load(path)
    # settings added since, at their new defaults
    relative = {"eta_floor": "relative", "value_features": "policy+nystroem"}
    assert hashing.changed_defaults(files["none"]) == {"ridge": 1e-10} | relative
    assert hashing.changed_defaults(files["old"]) == hashing.changed_defaults(files["new"])
    assert hashing.changed_defaults(files["new"]) == relative
    h = {k: hashing._config_hash(e, "creps", 50) for k, e in files.items()}
    assert len(set(h.values())) == 3


def test_register_adds_a_method_and_a_selection_and_refuses_bad_names(monkeypatch):
    """The public ``register`` (for modules outside jcps) does what the fixture's lines do."""
    monkeypatch.setattr(methods, "REGISTRY", dict(methods.REGISTRY))
    monkeypatch.setattr(selection, "REGISTRY", dict(selection.REGISTRY))
    methods.register("decayed_creps", "tests.plugins.decayed_creps", "dC")
    selection.register("stratified", "tests.plugins.stratified")
    assert methods.get("decayed_creps").__name__ == "tests.plugins.decayed_creps"
    assert selection.get("stratified").__name__ == "tests.plugins.stratified"
    assert methods.REGISTRY["decayed_creps"][1] == "dC"
    assert selection.REGISTRY["stratified"][1] == "stratified"  # the name as its label
    for register in (methods.register, selection.register):
        for bad in ("a+b", "2fast", "my method"):
            with pytest.raises(ValueError, match=repr(bad).replace("+", r"\+")):
                register(bad, "tests.plugins.stratified")
