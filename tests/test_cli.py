"""The ``jcps`` command and ``results.load``'s tidy table (issue 22)."""

from pathlib import Path

import numpy as np
import pytest

from jcps import cli
from jcps.experiment import results

ROOT = Path(__file__).resolve().parent.parent


def test_jcps_help_lists_every_command(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert name in out


@pytest.mark.parametrize("name", sorted(cli.COMMANDS))
def test_each_command_answers_help(name, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main([name, "--help"])
    assert stop.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_an_unknown_command_is_an_error_naming_it(capsys):
    assert cli.main(["sweeep"]) == 2
    assert "'sweeep'" in capsys.readouterr().err


def test_load_round_trips_the_stored_arrays():
    folder = ROOT / "results" / "paper" / "catapult"
    table = results.load(folder)
    table = {k: np.asarray(table[k]) for k in table}  # pandas or NumPy columns
    manifest, runs = results.load_runs(folder)
    n = sum(a["test_error"].size for a in runs.values())
    assert all(len(v) == n for v in table.values())
    for (method, ue), arrays in runs.items():
        for g, eps in enumerate(arrays["epsilon"]):
            rows = (table["configuration"] == method) & (table["update_every"] == ue)
            rows &= table["epsilon"] == eps
            for run in (0, arrays["test_error"].shape[1] - 1):
                pick = rows & (table["run"] == run)
                np.testing.assert_array_equal(table["episode"][pick], arrays["episodes"])
                np.testing.assert_array_equal(
                    table["test_error"][pick], arrays["test_error"][g, run]
                )
    # a per-update metric ends at the update's last episode
    kl = results.load(folder, "kl")
    assert np.asarray(kl["episode"]).min() == manifest["config"]["grid"]["update_every"][0]
    with pytest.raises(ValueError, match="no metric 'nope'"):
        results.load(folder, "nope")


def test_load_gives_method_and_selection_as_two_columns():
    table = results.load(ROOT / "results" / "quick" / "catapult_active")
    pairs = set(zip(table["configuration"], table["method"], table["selection"], strict=True))
    assert pairs == {
        ("creps+active", "creps", "active"),
        ("creps+round_robin", "creps", "round_robin"),
    }
    with pytest.raises(ValueError, match=r"no metric 'klx'.*'kl'"):
        results.load(ROOT / "results" / "quick" / "catapult_active", metric="klx")
