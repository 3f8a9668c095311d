"""The reviewer's sections of the report (jcps/paper/claims_power.py, claims_heldout.py,
agreement.py; claims_fig2_configs.py in test_fig2_configs.py), each number checked
against an independent float64 computation from the stored arrays (read with plain
``np.load``, not through ``jcps.experiment.results``) or against a simulation."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from jcps.experiment import results
from jcps.paper import agreement, claims_heldout, claims_power
from jcps.paper.results_folder import Experiment

ROOT = Path(__file__).resolve().parent.parent
PAPER, POWER, HELDOUT = ROOT / "results/paper", ROOT / "results/power", ROOT / "results/heldout"
ARCHIVE = ROOT / "results/bench/paper_h100_2026-12-23/arrays.npz"


def _npz(path: Path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _walsh_median(d: np.ndarray) -> float:
    """The HL estimate by brute force: the median of all (d_i + d_j)/2, i <= j."""
    d = np.asarray(d, np.float64)
    s = d[:, None] + d[None, :]
    return float(np.median(s[np.triu_indices(d.size)] / 2))


def _log_area(err: np.ndarray, ep: np.ndarray, upto: int, floor: float) -> np.ndarray:
    """Per run: the trapezoid area of log10(max(err, floor)) over [0, upto] per episode."""
    keep = ep <= upto
    y = np.log10(np.maximum(err[:, keep].astype(np.float64), floor))
    x = ep[keep].astype(np.float64)
    return np.trapezoid(y, x, axis=1) / (x[-1] - x[0])


# --- power ----------------------------------------------------------------------------


def test_n_for_power_against_a_simulation_of_the_signed_rank_test():
    # normal differences, sd 1, shift 0.2: the signed-rank test's simulated power at the
    # n it returns is 80 % (within the simulation's error), and far less at half of it
    n = claims_power.n_for_power(1.0, 0.2)
    assert 190 <= n <= 215  # the t-test's 199 over the efficiency 3/π ≈ 0.955
    rng = np.random.default_rng(1)

    def simulated(m: int, sims: int = 3000) -> float:
        d = rng.normal(0.2, 1.0, (sims, m))
        return float(np.mean(scipy.stats.wilcoxon(d, axis=1).pvalue < 0.05))

    assert abs(simulated(n) - 0.8) < 0.03
    assert simulated(n // 2) < 0.6


def test_n_for_power_inverts_the_minimal_detectable_shift():
    from jcps.paper.stats import mde_paired

    d = np.random.default_rng(0).normal(0, 0.37, 400)
    sd = float(np.std(d, ddof=1))
    z = scipy.stats.norm.ppf(0.975) + scipy.stats.norm.ppf(0.8)
    for effect in (0.02, 0.05, 0.1):
        n = claims_power.n_for_power(sd, effect)
        # the MDE of n pairs of this sd is at most the effect, of n − 1 pairs above it
        assert z * sd / np.sqrt(n * 3 / np.pi) <= effect * (1 + 1e-12)
        assert z * sd / np.sqrt((n - 1) * 3 / np.pi) > effect
    assert mde_paired(d) == pytest.approx(z * sd / np.sqrt(400 * 3 / np.pi))


@pytest.mark.parametrize("sd,effect", [(0.0, 0.1), (1.0, -0.1), (np.nan, 0.1), (1.0, np.inf)])
def test_n_for_power_names_bad_input(sd, effect):
    with pytest.raises(ValueError, match="must be a finite positive number"):
        claims_power.n_for_power(sd, effect)


def test_power_analysis_of_the_100_runs_against_numpy():
    a = claims_power.power_analysis(PAPER / "catapult_active")
    x = _npz(PAPER / "catapult_active/creps+active__ue200.npz")["test_error"][0][:, -1]
    y = _npz(PAPER / "catapult_active/creps+round_robin__ue200.npz")["test_error"][0][:, -1]
    d = x.astype(np.float64) - y.astype(np.float64)
    sd = np.std(d, ddof=1)
    assert a["n"] == 100 and a["sd_difference"] == pytest.approx(sd, rel=1e-12)
    assert a["round_robin_mean"] == pytest.approx(np.mean(y.astype(np.float64)), rel=1e-12)
    z = scipy.stats.norm.ppf(0.975) + scipy.stats.norm.ppf(0.8)
    for e, n in a["needed"].items():
        delta = float(e.rstrip("%")) / 100 * np.mean(y.astype(np.float64))
        assert n == int(np.ceil((z * sd / delta) ** 2 * np.pi / 3))


def test_paired_comparison_against_scipy():
    from jcps.paper.verdicts import MARGIN_FRACTION

    rng = np.random.default_rng(3)
    y = rng.gamma(4.0, 0.15, 300)
    x = y + rng.normal(-0.03, 0.05, 300)
    r = claims_power.paired_comparison(x, y)
    d = x - y
    assert r["active"][0] == pytest.approx(x.mean()) and r["round_robin"][1] == pytest.approx(
        y.std(ddof=1) / np.sqrt(300)
    )
    assert r["hl"][0] == pytest.approx(_walsh_median(d), abs=1e-12)
    assert r["hl"][1] < r["hl"][0] < r["hl"][2]
    assert r["p"] == pytest.approx(scipy.stats.wilcoxon(x, y).pvalue)
    m = MARGIN_FRACTION * np.median(y)  # the claim table's margin: a fraction of the median
    tost = max(
        scipy.stats.wilcoxon(d + m, alternative="greater").pvalue,
        scipy.stats.wilcoxon(d - m, alternative="less").pvalue,
    )
    assert r["margin"] == pytest.approx(m) and r["tost_p"] == pytest.approx(tost)


def test_as_fig5_root_keeps_one_grid_point(tmp_path):
    point = claims_power.as_fig5_root(
        POWER / "fig5_gamma_3000", 10.0, tmp_path, PAPER / "catapult_active/test_contexts.npz"
    )
    assert point == "γ = 10"
    manifest, runs = results.load_runs(tmp_path / "catapult_active")
    assert manifest["config"]["grid"]["gamma"] == [10.0]
    raw = _npz(POWER / "fig5_gamma_3000/creps+active__ue200.npz")
    g = int(np.flatnonzero(raw["gamma"] == 10.0)[0])
    got = runs[("creps+active", 200)]
    assert got["test_error"].shape == (1, 3000, 51)
    assert np.array_equal(got["test_error"][0], raw["test_error"][g])
    assert np.array_equal(got["episodes"], raw["episodes"])


def test_finding_words():
    assert claims_power.finding(0.01, -0.1, 0.5) == "active better"
    assert claims_power.finding(0.01, 0.1, 0.5) == "active worse"
    assert claims_power.finding(0.5, 0.0, 0.01) == "equivalent"
    assert claims_power.finding(0.01, 0.1, 0.01) == "active worse and equivalent"
    assert claims_power.finding(0.5, 0.1, 0.5) == "inconclusive"


def test_power_rows_against_the_raw_arrays():
    rows, skipped = claims_power.power_rows(POWER, PAPER)
    assert not skipped
    act = _npz(POWER / "catapult_active_3000/creps+active__ue200.npz")
    rr = _npz(POWER / "catapult_active_3000/creps+round_robin__ue200.npz")
    s = np.linspace(2, 10, 51)  # the catapult's test contexts
    hill = (s >= 5) & (s <= 7)
    mine = {r["statistic"]: r for r in rows if r["folder"] == "catapult_active_3000"}
    final = mine["final error (10,000)"]
    x, y = act["test_error"][0][:, -1].astype(np.float64), rr["test_error"][0][:, -1]
    y = y.astype(np.float64)
    assert final["n"] == 3000
    assert final["active"][0] == pytest.approx(x.mean(), rel=1e-6)
    assert final["hl"][0] == pytest.approx(_walsh_median(x - y), abs=1e-7)
    assert final["p"] == pytest.approx(scipy.stats.wilcoxon(x, y).pvalue, rel=1e-6)
    h = mine["final error over s ∈ [5, 7]"]
    ha = act["final_context_errors"][0][:, hill].astype(np.float64).mean(1)
    hr = rr["final_context_errors"][0][:, hill].astype(np.float64).mean(1)
    assert h["active"][0] == pytest.approx(ha.mean(), rel=1e-6)
    assert h["round_robin"][0] == pytest.approx(hr.mean(), rel=1e-6)
    early = mine["error at 1,000"]
    i = int(np.searchsorted(act["episodes"], 1000, side="right")) - 1
    assert early["p"] == pytest.approx(
        scipy.stats.wilcoxon(act["test_error"][0][:, i], rr["test_error"][0][:, i]).pvalue,
        rel=1e-6,
    )
    # Holm over the variant's three tests, by hand
    p = np.array([mine[k]["p"] for k in mine])
    order = np.argsort(p)
    holm = np.maximum.accumulate(np.minimum(1, p[order] * (3 - np.arange(3))))
    assert [mine[k]["p_holm_variant"] for k in np.array(list(mine))[order]] == pytest.approx(holm)


def test_rerun_rows_against_the_raw_arrays():
    rows = claims_power.rerun_rows(POWER)
    a = _npz(POWER / "catapult_active_3000/creps+round_robin__ue200.npz")["test_error"][0][:, -1]
    b = _npz(POWER / "fig5_gamma_3000/creps+round_robin__ue200.npz")["test_error"][0][:, -1]
    r = next(
        r for r in rows if r["folder"] == "fig5_gamma_3000" and r["configuration"] == "round robin"
    )
    a, b = a.astype(np.float64), b.astype(np.float64)
    assert r["differ"] == pytest.approx(np.mean(a != b))
    assert r["difference"] == pytest.approx(a.mean() - b.mean(), rel=1e-9)
    assert r["se_mean"] == pytest.approx(a.std(ddof=1) / np.sqrt(a.size))
    assert r["inside_se"] == (abs(a.mean() - b.mean()) <= a.std(ddof=1) / np.sqrt(a.size))
    assert "9,000" in r["batches"] and "3,000" in r["batches"]


# --- held-out selection ---------------------------------------------------------------


def test_subset_summarises_only_its_runs():
    exp = Experiment(HELDOUT / "catapult")
    half = claims_heldout.subset(exp, np.arange(50, 100))
    raw = _npz(HELDOUT / "catapult/acreps__ue100.npz")
    i = int(np.searchsorted(raw["episodes"], 7500, side="right")) - 1
    g = int(np.flatnonzero(raw["epsilon"] == 0.5)[0])
    row = next(
        r
        for r in half.rows
        if (r["method"], r["update_every"], r["epsilon"]) == ("acreps", 100, 0.5)
    )
    expect = np.median(np.maximum(raw["test_error"][g, 50:, i], exp.floor))
    assert row["n_runs"] == 50 and row["chosen_median"] == pytest.approx(expect)
    assert exp.rows[0]["n_runs"] == 100  # the original is untouched


def test_heldout_tests_against_the_raw_arrays():
    ref = Experiment(PAPER / "rastrigin")
    h = claims_heldout.heldout(HELDOUT / "rastrigin", ref)
    assert h["halves"] == ("0-49", "50-99")
    first = claims_heldout.subset(
        claims_heldout.with_floor(Experiment(HELDOUT / "rastrigin"), ref.floor), np.arange(50)
    )
    picks = {m: first.best(m) for m in ("creps", "acreps")}
    assert h["picks"]["acreps"]["pick"] == first.describe(picks["acreps"])
    curves = []
    for m in ("acreps", "creps"):
        raw = _npz(HELDOUT / f"rastrigin/{m}__ue{picks[m]['update_every']}.npz")
        g = int(np.flatnonzero(raw["epsilon"] == picks[m]["epsilon"])[0])
        curves.append(_log_area(raw["test_error"][g, 50:], raw["episodes"], 5000, ref.floor))
    t = h["tests"]["log-area up to 5,000"]
    assert t["hl"][0] == pytest.approx(_walsh_median(curves[0] - curves[1]), abs=1e-9)
    assert t["p"] == pytest.approx(scipy.stats.wilcoxon(curves[0], curves[1]).pvalue, rel=1e-9)


def test_heldout_error_at_chosen_at_reads_each_curve_at_its_own_evaluation():
    # the arm's picks update every 100 and 200: 7,500 is evaluation 75 of one and 37 of
    # the other (the last at or before it: 7,400)
    ref = Experiment(PAPER / "arm")
    h = claims_heldout.heldout(HELDOUT / "arm", ref)
    first = claims_heldout.subset(
        claims_heldout.with_floor(Experiment(HELDOUT / "arm"), ref.floor), np.arange(50)
    )
    values = []
    for m in ("acreps", "creps"):
        pick = first.best(m)
        raw = _npz(HELDOUT / f"arm/{m}__ue{pick['update_every']}.npz")
        g = int(np.flatnonzero(raw["epsilon"] == pick["epsilon"])[0])
        i = int(np.flatnonzero(raw["episodes"] <= 7500)[-1])
        values.append(
            (np.maximum(raw["test_error"][g, 50:, i], ref.floor), int(raw["episodes"][i]))
        )
    (x, ex), (y, ey) = values
    name = f"error at {ex:,}" + (f" / {ey:,}" if ex != ey else "")
    t = h["tests"][name]
    assert t["medians"] == pytest.approx((np.median(x), np.median(y)))
    assert t["hl"][0] == pytest.approx(_walsh_median(x.astype(np.float64) - y), abs=1e-9)


def test_heldout_tables_gate_on_the_experiment(tmp_path):
    shutil.copytree(HELDOUT / "arm", tmp_path / "heldout/arm")
    m = json.loads((tmp_path / "heldout/arm/manifest.json").read_text())
    m["config"]["hyper"]["sigma0"] = 1.0  # another experiment than the root's
    (tmp_path / "heldout/arm/manifest.json").write_text(json.dumps(m))
    t = claims_heldout.tables(PAPER, tmp_path / "heldout")
    assert not t["grids"] and t["not_compared"] == {"arm": ["hyper.sigma0"]}
    assert "not compared (hyper.sigma0)" in "\n".join(claims_heldout.markdown(t))


# --- cross-machine agreement ----------------------------------------------------------


def test_median_ci_against_a_loop():
    v = np.random.default_rng(5).lognormal(size=37)
    med, lo, hi = agreement.median_ci(v, n_boot=500, seed=9)
    rng = np.random.default_rng(9)
    idx = rng.integers(0, v.size, (500, v.size))
    boot = [float(np.median(v[row])) for row in idx]
    assert med == np.median(v)
    assert (lo, hi) == pytest.approx(tuple(np.percentile(boot, [2.5, 97.5])))


def test_config_differences():
    cfg = {"env": "catapult", "seed": 0, "methods": ["a", "b"], "n_runs": 50}
    cfg |= {"hyper": {"ridge": 1e-4, "gamma": 0.0}, "grid": {"update_every": [200]}}
    assert agreement.config_differences(cfg, cfg) == []
    other = json.loads(json.dumps(cfg)) | {"n_runs": 3000, "name": "x"}
    assert agreement.config_differences(other, cfg) == ["n_runs"]
    assert agreement.config_differences(other, cfg, n_runs=False) == []
    other["grid"] = {"update_every": [200], "gamma": [0.0, 10.0]}  # swept: not a hyper
    other["hyper"]["gamma"] = 10.0
    assert agreement.config_differences(other, cfg, n_runs=False) == []
    other["hyper"]["ridge"] = 1e-10
    assert agreement.config_differences(other, cfg, n_runs=False) == ["hyper.ridge"]


def test_unpack_archive_reads_back_every_array(tmp_path):
    names = agreement.unpack_archive(ARCHIVE, tmp_path, PAPER)
    assert names == ["arm", "catapult", "catapult_active", "rastrigin"]
    z = _npz(ARCHIVE)
    manifest, runs = results.load_runs(tmp_path / "catapult_active")
    assert manifest["files"]["read"] == manifest["files"]["expected"]
    got = runs[("creps+active", 200)]["test_error"]
    assert np.array_equal(got, z["catapult_active/creps+active__ue200.npz/test_error"])
    assert (tmp_path / "catapult/test_contexts.npz").exists()


def test_compare_counts_a_shifted_configuration_outside(tmp_path):
    for name in ("a", "b"):
        shutil.copytree(PAPER / "catapult_active", tmp_path / name)
    f = tmp_path / "b/creps+active__ue200.npz"
    arrays = _npz(f)
    arrays["test_error"] = arrays["test_error"] * 1.5  # every statistic far off
    results.save_npz(f, **arrays)
    rows = agreement.compare(Experiment(tmp_path / "a"), Experiment(tmp_path / "b"))
    assert len(rows) == 6  # 2 configurations x 3 statistics
    same = [r for r in rows if "round_robin" in r["configuration"]]
    off = [r for r in rows if "active" in r["configuration"] and r not in same]
    assert all(r["a_in_b"] and r["b_in_a"] and r["same_final_runs"] == 1.0 for r in same)
    assert not any(r["a_in_b"] or r["b_in_a"] for r in off[:2])  # the two error medians
    assert agreement.fraction_inside(rows)[1] == 12
    raw = _npz(PAPER / "catapult_active/creps+active__ue200.npz")["test_error"][0][:, -1]
    final = next(r for r in off if r["statistic"] == "final median")
    assert final["a"][0] == pytest.approx(np.median(raw.astype(np.float64)))


def test_scaled_claims_read_the_3000_runs():
    scaled = claims_power.scaled_claims(POWER, PAPER)
    assert [v["folder"] for v in scaled] == list(claims_power.SCALED)
    assert all(
        [c["id"] for c in v["claims"]] == ["fig5_early", "fig5_long", "fig5_hill"] for v in scaled
    )
    raw = _npz(POWER / "catapult_active_3000/creps+active__ue200.npz")["test_error"][0][:, -1]
    long = scaled[0]["claims"][1]
    assert long["n"] == 3000
    assert f"final mean error active {raw.astype(np.float64).mean():.3f}" in long["statistic"]
    assert all("verdict_uncorrected" in c for v in scaled for c in v["claims"])


def test_power_tables_gate_on_the_experiment(tmp_path):
    shutil.copytree(POWER / "fig5_best_reward_3000", tmp_path / "fig5_best_reward_3000")
    f = tmp_path / "fig5_best_reward_3000/manifest.json"
    m = json.loads(f.read_text())
    m["config"]["hyper"]["ridge"] = 1e-10
    f.write_text(json.dumps(m))
    rows, skipped = claims_power.power_rows(tmp_path, PAPER)
    assert rows == [] and skipped == {"fig5_best_reward_3000": ["hyper.ridge"]}


def test_with_best_marks_the_given_picks():
    exp = Experiment(HELDOUT / "rastrigin")
    first = claims_heldout.subset(exp, np.arange(50))
    other = next(r for r in exp.rows if r["method"] == "creps" and not r["best"])
    picked = claims_heldout.with_best(exp, {"creps": other})
    best = [r for r in picked.rows if r["best"] and r["method"] == "creps"]
    assert len(best) == 1
    assert (best[0]["update_every"], best[0]["epsilon"]) == (
        other["update_every"],
        other["epsilon"],
    )
    assert picked.best("acreps") == exp.best("acreps") and exp.best("creps") is not other
    h = claims_heldout.heldout(HELDOUT / "rastrigin", Experiment(PAPER / "rastrigin"))
    a, c = first.best("acreps"), first.best("creps")
    assert h["claim"]["configuration"] == f"{exp.describe(a)} vs {exp.describe(c)}"
    assert h["claim"]["n"] == 50
