"""Fig. 1's data through the sweep's provenance: the claim reads V̂ at the training
points (never an interpolation on the plotting grid), and the toy's manifest records
code, machine, solver versions and code digests as a sweep's does."""

from __future__ import annotations

import numpy as np

from jcps.experiment import provenance, results
from jcps.paper import claims_fig1, illustrations


def _toy(folder, gap: float, with_train: bool = True):
    """Two fits of a made-up toy whose V̂ undercuts one training reward by ``gap``."""
    rng = np.random.default_rng(0)
    data = {"n_iterations": np.array(2), "grid": np.linspace(0, 1, 5), "V": np.ones(5)}
    for k in range(2):
        r_new, r_car = rng.uniform(0, 1, 4), rng.uniform(0, 1, 2)
        v = np.concatenate([r_car, r_new]) + 0.01
        if k == 1:
            v[3] = r_new[1] - gap  # the carried come first: index 3 is new sample 1
        data |= {f"k{k}_new_s": rng.uniform(0, 1, 4), f"k{k}_new_r": r_new,
                 f"k{k}_carried_s": rng.uniform(0, 1, 2), f"k{k}_carried_r": r_car,
                 f"k{k}_upper": np.full(5, 9.0)}  # fmt: skip
        if with_train:
            data[f"k{k}_upper_train"] = v
    results.save_npz(folder / "iterations.npz", **data)
    return data


def test_the_bound_is_read_at_the_training_points(tmp_path):
    (tmp_path / "pubsve_toy").mkdir()
    d = _toy(tmp_path / "pubsve_toy", gap=0.05)
    c = claims_fig1.fig1_claims(tmp_path)[0]
    r1 = np.concatenate([d["k1_carried_r"], d["k1_new_r"]])
    worst = min(0.01 / np.ptp(np.concatenate([d["k0_carried_r"], d["k0_new_r"]])),
                -0.05 / np.ptp(r1))  # fmt: skip
    assert f"= {worst:.2e} over 2 incremental fits" in c["statistic"]
    assert c["n"] == 12 and c["verdict"] != "not tested"


def test_data_without_the_training_points_is_not_tested(tmp_path):
    (tmp_path / "pubsve_toy").mkdir()
    _toy(tmp_path / "pubsve_toy", gap=0.0, with_train=False)
    c = claims_fig1.fig1_claims(tmp_path)[0]
    assert c["verdict"] == "not tested" and "predates V̂ at the training points" in c["rule"]
    assert claims_fig1.fig1_sources(tmp_path)["pubsve_toy"] == {
        "kind": "computed",
        "recorded": False,
    }
    line = results.provenance_line(claims_fig1.fig1_sources(tmp_path)["pubsve_toy"])
    assert line == "no manifest: code, machine and solver versions unrecorded"
    assert claims_fig1.fig1_sources(tmp_path / "nowhere") == {}


def test_the_toys_manifest_records_code_machine_and_solvers(tmp_path):
    cfg = {"kind": "Fig. 1: a toy", "dtype": "float32"}
    m = provenance.computed_manifest(
        cfg, illustrations.TOY_SOLVERS, {"platform": "cpu", "kind": "cpu"}
    )
    assert m["numerics"] == {"pubsve": 2, "svr": 2}
    assert {"jcps.core.pubsve", "jcps.core.svr", "jcps.core.kernels"} <= set(
        m["solver_code"]["digests"]
    )
    assert m["device"]["cpu"] == provenance.host_cpu() and m["git"]["commit"]
    (tmp_path / "pubsve_toy").mkdir()
    _toy(tmp_path / "pubsve_toy", gap=0.0)
    results.save_json(tmp_path / "pubsve_toy" / illustrations.TOY_MANIFEST, m)
    line = results.provenance_line(claims_fig1.fig1_sources(tmp_path)["pubsve_toy"])
    assert line.startswith("Fig. 1: a toy, float32; cpu (")
    assert "solvers pubsve 2, svr 2; solver code as recorded (digests of 1 file); commit " in line
    m["solver_code"]["digests"]["jcps.core.svr"]["sha256"] = "0" * 16
    results.save_json(tmp_path / "pubsve_toy" / illustrations.TOY_MANIFEST, m)
    line = results.provenance_line(claims_fig1.fig1_sources(tmp_path)["pubsve_toy"])
    assert "solver code changed since: core.svr (same version label 2) (1 of 1 file)" in line
