"""The sweep's live stream (``OUT/live.jsonl``; ``--no-live`` turns it off) and ``jcps plot`` of a
folder in flight: the same arrays with and without the stream, one line per grid
point and step, a partial last line skipped, running configurations drawn."""

import json

import numpy as np
import pytest

from jcps.experiment import live, sweep
from jcps.views import plot

SETS = [
    "--set", "n_runs=3", "--set", "n_episodes=100", "--set", "chosen_at=100",
    "--set", "grid.update_every=[50]", "--set", "grid.epsilon=[0.5, 1.0]",
    "--set", 'methods=["creps"]',
]  # fmt: skip


def _sweep(out, *extra):
    argv = ["experiments/rastrigin.toml", *SETS, "--out", str(out), "--quiet", *extra]
    assert sweep.main(argv) == 0
    return out


@pytest.fixture(scope="module")
def streamed(tmp_path_factory):
    return _sweep(tmp_path_factory.mktemp("live") / "live")  # streams by default


@pytest.mark.slow
def test_same_arrays_with_the_stream(streamed, tmp_path):
    plain = _sweep(tmp_path / "plain", "--no-live")  # a second compilation: no tap
    for path in plain.glob("*__*.npz"):
        a, b = np.load(path), np.load(streamed / path.name)
        for k in a.files:
            if k != "manifest_entry":  # times and memory differ
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert not (plain / live.FILE).exists()


def test_one_line_per_point_and_step(streamed):
    records = live.read(streamed)
    # 2 updates + the final test: 3 steps, for 2 grid points, of 3 runs each
    assert len(records) == 6
    assert {json.dumps(r["point"]) for r in records} == {'{"epsilon": 0.5}', '{"epsilon": 1.0}'}
    assert [r["episodes"] for r in records if r["point"] == {"epsilon": 0.5}] == [0, 50, 100]
    assert all(r["runs"] == 3 for r in records)
    assert records[-1]["mean_reward"] is None  # the last step only tests
    # the stream's medians are the files' test errors (mean over the test grid, per run)
    arrays = np.load(streamed / "creps__ue50.npz")
    for r in records:
        g = 0 if r["point"]["epsilon"] == 0.5 else 1
        median = np.median(arrays["test_error"][g][:, r["step"]])
        assert r["test_error"][1] == pytest.approx(float(median), rel=1e-6)


def test_partial_line_and_new_chunk(tmp_path):
    line = {"config": "c.npz", "method": "creps", "update_every": 10, "point": {}, "runs": 2,
            "mean_reward": None}  # fmt: skip
    rows = [dict(line, step=i, episodes=10 * i, test_error=[1, 2, 3]) for i in (0, 1, 0)]
    text = "".join(json.dumps(r) + "\n" for r in rows) + '{"config": "c.n'
    (tmp_path / live.FILE).write_text(text)
    records = live.read(tmp_path)
    assert len(records) == 3  # the line being written is skipped
    latest = live.latest(records)[("c.npz", "{}")]
    assert list(latest["episodes"]) == [0]  # the second chunk of runs restarted at step 0


def test_plot_draws_the_configurations_in_flight(streamed, tmp_path):
    running = tmp_path / "running"
    running.mkdir()
    for f in ("manifest.json", "test_contexts.npz", live.FILE):
        (running / f).write_bytes((streamed / f).read_bytes())
    view = plot.read(running)
    bands = plot.live_curves(view)
    assert len(bands) == 2 and all("running: 3 runs" in b.label for b in bands)
    paths, _ = plot.draw(running)
    assert all(p.exists() for p in paths)
    with pytest.raises(plot.FolderError, match="no configuration file"):
        plot.draw(running, metric="kl")  # the stream holds the test error only
