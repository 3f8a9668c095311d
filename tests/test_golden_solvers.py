"""Solvers against their golden outputs (tests/golden: fixed small inputs, float32
outputs stored per version label): a solver whose outputs change without a bump of
its ``VERSION`` fails here, because results computed before and after would share
their configuration hashes. And the digests of the solvers' code that results
record (``jcps.experiment.solver_code``): blind to comments, docstrings and
formatting, not to code."""

from __future__ import annotations

import numpy as np
import pytest

from jcps.experiment import provenance, solver_code
from tests import golden


@pytest.mark.parametrize("case", list(golden.CASES))
def test_solver_outputs_match_their_version_label(case):
    label = golden.version(case)
    rec = golden.load(case, label)
    assert rec is not None, (
        f"no golden outputs for {golden.CASES[case][0]} version {label}: store them with "
        "`python -m tests.golden`"
    )
    problem = golden.check(case, golden.compute(case, rec["inputs"]), rec, label)
    assert problem is None, problem


def test_changed_outputs_say_bump_the_version():
    rec = golden.load("svr", golden.version("svr"))
    assert golden.check("svr", rec["outputs"], rec, 2) is None
    moved = dict(rec["outputs"], b=rec["outputs"]["b"] * 1.05)
    problem = golden.check("svr", moved, rec, 2)
    assert "under the same version label 2: bump its VERSION" in problem and "\n  b: " in problem
    rec = golden.load("ducb", None)
    arms = dict(rec["outputs"], arms=rec["outputs"]["arms"][::-1].copy())
    assert "has no version label" in golden.check("ducb", arms, rec, None)


def test_every_versioned_solver_has_golden_outputs():
    from jcps.engine import schema

    covered = {m for m, _, _ in golden.CASES.values()}
    for name in schema.SOLVERS:
        if solver_code.current(name)["version"] is not None:
            assert name in covered, f"{name} has a VERSION but no case in tests/golden"


def test_the_comparison_catches_a_change_beyond_rounding():
    g = {"x": np.array([1.0, -2.0, 0.5]), "arms": np.array([0, 2, 1], np.int32)}
    gaps = {"x": 3e-6}  # tolerance 10 × 3e-6 of the scale 2
    tol = golden.tolerance(gaps["x"]) * 2.0
    assert tol == pytest.approx(6e-5)
    near = {"x": g["x"] + [0.0, 0.4 * tol, 0.0], "arms": g["arms"]}
    assert golden.compare(near, g, gaps) == []
    far = {"x": g["x"] + [0.0, 2.0 * tol, 0.0], "arms": g["arms"]}
    assert [b.split(":")[0] for b in golden.compare(far, g, gaps)] == ["x"]
    flipped = {"x": g["x"], "arms": np.array([0, 1, 1], np.int32)}
    assert [b.split(":")[0] for b in golden.compare(flipped, g, gaps)] == ["arms"]
    assert golden.compare({"x": g["x"] * np.nan, "arms": g["arms"]}, g, gaps)
    assert golden.tolerance(0.0) == golden.FLOOR


# --- the digests of the solvers' code --------------------------------------------------

SOURCE = '''"""A solver."""
VERSION = 3


def step(x, y):
    """One step."""
    return x * 2 + y  # doubled
'''
REFORMATTED = '''"""A solver, documented differently."""

# a comment
VERSION = 3
def step(x,
         y):
    # nothing but a comment changed, and the layout
    return (x * 2) + y
'''


def _digest(tmp_path, name, text):
    f = tmp_path / name
    f.write_text(text)
    return solver_code._facts(f)


def test_digest_ignores_comments_docstrings_and_layout(tmp_path):
    a = _digest(tmp_path, "a.py", SOURCE)
    b = _digest(tmp_path, "b.py", REFORMATTED)
    assert a[0] == b[0] and a[1] == b[1] == 3
    changed = _digest(tmp_path, "c.py", SOURCE.replace("x * 2", "x * 3"))
    assert changed[0] != a[0]
    kernel = "int f(int x) { // twice\n  return 2 * x; /* no\n overflow */ }\n"
    assert solver_code.cpp_text(kernel) == "int f(int x) { return 2 * x; }"


def test_a_configuration_records_the_code_it_uses():
    from jcps.core.features import FeatureSpec
    from jcps.engine import schema

    spec = FeatureSpec("quadratic", 1)
    creps = solver_code.configuration_code(schema.make_static(spec, 3, 50))["digests"]
    acreps = solver_code.configuration_code(
        schema.make_static(spec, 3, 50, method="acreps", context_selection="active")
    )["digests"]
    assert "jcps.core.reps_dual" in creps and "jcps.core.pubsve" not in creps
    for name in ("jcps.core.pubsve", "jcps.core.svr", "jcps.core.training_set", "jcps.core.bandit"):
        assert name in acreps
    assert acreps["jcps.core.pubsve"]["version"] == 2
    assert {"jcps.core.params", "jcps.core.files"}.isdisjoint(acreps)


def test_the_provenance_names_code_changed_since_a_result():
    from jcps.core.features import FeatureSpec
    from jcps.engine import schema

    static = schema.make_static(FeatureSpec("quadratic", 1), 3, 50, method="acreps")
    now = solver_code.configuration_code(static)
    then = {"scheme": now["scheme"], "digests": {k: dict(v) for k, v in now["digests"].items()}}
    then["digests"]["jcps.core.pubsve"]["sha256"] = "0" * 16  # pubsve edited, label kept
    then["digests"]["jcps.core.svr"] |= {"sha256": "1" * 16, "version": 1}
    then["digests"]["jcps.core.training_set"]["sha256"] = "2" * 16
    assert solver_code.changes(now) == []
    assert solver_code.changes(then) == [
        "core.pubsve (same version label 2)",
        "core.svr (version 1, now 2)",
        "core.training_set (unversioned)",
    ]
    assert solver_code.changes(None) is None
    entries = [{"solver_code": then}, {"solver_code": now}, {}]
    code = provenance.code_changes(entries)
    assert code["recorded"] == 2 and code["unrecorded"] == 1
    note = provenance.code_note(code)
    assert note.startswith("solver code changed since: core.pubsve (same version label 2) (1 of 3")
    assert note.endswith("not recorded for 1 file")
    assert provenance.code_note(provenance.code_changes([{}])) == "solver code not recorded"
    assert provenance.code_note(provenance.code_changes([{"solver_code": now}])) == (
        "solver code as recorded (digests of 1 file)"
    )


def test_a_configuration_whose_code_cannot_be_read_records_why():
    from types import SimpleNamespace

    static = SimpleNamespace(method="no_such_method", context_selection="uniform", uses=())
    rec = solver_code.configuration_code(static)
    assert rec["error"].startswith("KeyError") and "digests" not in rec
    assert solver_code.changes(rec) is None  # read as "not recorded"
