"""Configurations compiled in worker processes (``jcps.experiment.compiling``): the
same arrays as those compiled in the sweep's process, and a failed worker costs only
time."""

import sys
import types

import numpy as np
import pytest

from jcps import methods
from jcps.experiment import compiling, config, results, sweep

EXPERIMENT = """
[experiment]
name = "w"
env = "rastrigin"
methods = [{methods}]
n_runs = 2
n_episodes = 100
chosen_at = 100

[features]
name = "quadratic"

[grid]
update_every = [50]
epsilon = [1.0, 2.0]
"""


def _sweep(tmp_path, monkeypatch, setting: str, name: str, method_list='"creps"'):
    path = tmp_path / f"{name}.toml"
    path.write_text(EXPERIMENT.format(methods=method_list))
    monkeypatch.setenv(compiling.SETTING, setting)
    return sweep.run_experiment(config.load(path), tmp_path / name, progress=False)


def _arrays(folder):
    return {
        f.name: {k: v for k, v in results.load_npz(f).items() if k != "manifest_entry"}
        for f in sorted(folder.glob("*__ue*.npz"))
    }


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys() and a
    for name in a:
        assert a[name].keys() == b[name].keys()
        for key, value in a[name].items():
            np.testing.assert_array_equal(value, b[name][key], err_msg=f"{name}: {key}")


def test_a_worker_compiles_the_same_program(tmp_path, monkeypatch):
    """C-REPS compiled in a worker process and loaded here: every array as compiled
    here, bit for bit (the executable, not only its numerics, is the same)."""
    monkeypatch.setattr(compiling, "_FELL_BACK", [])
    here = _sweep(tmp_path, monkeypatch, "0", "here")
    worker = _sweep(tmp_path, monkeypatch, "1", "worker")
    assert compiling._FELL_BACK == []  # compiled in the worker, not here
    _same(_arrays(here), _arrays(worker))
    entry = results.load_json(worker / "manifest.json")["configurations"]["creps__ue50.npz"]
    assert entry["compile_time_s"] > 0


@pytest.mark.slow
def test_a_worker_compiles_acreps_with_its_native_kernel(tmp_path, monkeypatch):
    """aC-REPS (SVR, PUBSVE's native kernel where it is on, the training-set draw):
    the same arrays from a worker's executable."""
    monkeypatch.setattr(compiling, "_FELL_BACK", [])
    here = _sweep(tmp_path, monkeypatch, "0", "here", '"acreps"')
    worker = _sweep(tmp_path, monkeypatch, "1", "worker", '"acreps"')
    assert compiling._FELL_BACK == []
    _same(_arrays(here), _arrays(worker))


@pytest.mark.slow
def test_a_failed_worker_falls_back_to_this_process(tmp_path, monkeypatch):
    """A method that exists only in this process (a module made at run time, which a
    worker cannot import): one warning says the worker failed, the configuration
    compiles here, and its arrays are C-REPS's."""
    twin = types.ModuleType("jcps_runtime_only_method")
    creps = methods.get("creps")
    for attr in dir(creps):
        if not attr.startswith("__"):
            setattr(twin, attr, getattr(creps, attr))
    monkeypatch.setitem(sys.modules, twin.__name__, twin)
    monkeypatch.setitem(methods.REGISTRY, "twin", (twin.__name__, "twin"))
    monkeypatch.setattr(compiling, "_FELL_BACK", [])
    reference = _sweep(tmp_path, monkeypatch, "0", "reference")
    with pytest.warns(UserWarning, match="compile worker process failed.*twin"):
        fell_back = _sweep(tmp_path, monkeypatch, "1", "fell_back", '"twin"')
    assert len(compiling._FELL_BACK) == 1
    twin = _arrays(fell_back)["twin__ue50.npz"]
    creps = _arrays(reference)["creps__ue50.npz"]
    del twin["config_hash"], creps["config_hash"]  # the method's name differs
    _same({"x": creps}, {"x": twin})


def test_the_setting_is_checked_and_workers_keep_out_of_callbacks_and_meshes(monkeypatch):
    monkeypatch.setenv(compiling.SETTING, "yes")
    with pytest.raises(ValueError, match="JCPS_COMPILE_PROCESSES must be auto, 0 or 1, got 'yes'"):
        compiling.use_processes("gpu", 1, False)
    monkeypatch.setenv(compiling.SETTING, "auto")
    assert compiling.use_processes("gpu", 1, False)
    assert not compiling.use_processes("cpu", 1, False)
    monkeypatch.setenv(compiling.SETTING, "1")
    assert compiling.use_processes("cpu", 1, False)
    assert not compiling.use_processes("gpu", 1, True)  # the live view's host callback
    assert not compiling.use_processes("gpu", 2, False)  # a mesh of devices
    assert compiling.n_workers() >= 1
