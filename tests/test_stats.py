"""The report's statistics (jcps.paper.stats) against independent float64 references:
brute-force Walsh averages, brute-force sign-flip enumeration, scipy.stats.wilcoxon
and hand-written Holm / Benjamini–Hochberg."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.stats

from jcps.paper import stats


def _brute_walsh(d):
    return sorted((d[i] + d[j]) / 2 for i in range(len(d)) for j in range(i, len(d)))


def _brute_t_plus_cdf(n):
    """P(T+ <= t) by enumerating all 2^n sign vectors of ranks 1..n."""
    totals = [
        sum(r for r, s in zip(range(1, n + 1), signs, strict=True) if s)
        for signs in itertools.product([0, 1], repeat=n)
    ]
    m = n * (n + 1) // 2
    return np.array([np.mean(np.array(totals) <= t) for t in range(m + 1)])


def _brute_one_sided_p(x, greater=True):
    """Exact one-sided signed-rank p by enumerating all sign flips of |x|'s ranks."""
    ranks = scipy.stats.rankdata(np.abs(x))
    observed = ranks[x > 0].sum()
    flips = np.array(list(itertools.product([0, 1], repeat=len(x))), bool)
    t = (flips * ranks).sum(axis=1)
    return float(np.mean(t >= observed - 1e-12) if greater else np.mean(t <= observed + 1e-12))


def test_signed_rank_cdf_matches_enumeration():
    for n in (1, 4, 9):
        np.testing.assert_allclose(
            stats.signed_rank_cdf(n), _brute_t_plus_cdf(n), rtol=0, atol=1e-15
        )


def test_walsh_averages_and_estimate_match_brute_force():
    rng = np.random.default_rng(0)
    d = rng.standard_normal(17)
    np.testing.assert_allclose(stats.walsh_averages(d), _brute_walsh(list(d)), rtol=0, atol=1e-15)
    est, lo, hi = stats.hodges_lehmann(d)
    assert est == pytest.approx(float(np.median(_brute_walsh(list(d)))), abs=1e-15)
    assert lo < est < hi


@pytest.mark.parametrize(("n", "method"), [(20, "exact"), (80, "approx")])
def test_hodges_lehmann_interval_inverts_scipy_wilcoxon(n, method):
    """The interval's ends are where scipy's two-sided signed-rank test of d − θ
    crosses 0.05: just outside p <= 0.05, just inside p > 0.05."""
    rng = np.random.default_rng(n)
    d = rng.standard_t(3, n) + 0.3
    _, lo, hi = stats.hodges_lehmann(d)
    w = np.unique(_brute_walsh(list(d)))
    k_lo, k_hi = np.searchsorted(w, lo), np.searchsorted(w, hi)
    kwargs = {"method": method} if method == "exact" else {"method": "approx", "correction": True}

    def p(theta):
        return scipy.stats.wilcoxon(d - theta, **kwargs).pvalue

    assert p((w[k_lo - 1] + w[k_lo]) / 2) <= 0.05 < p((w[k_lo] + w[k_lo + 1]) / 2)
    assert p((w[k_hi] + w[k_hi + 1]) / 2) <= 0.05 < p((w[k_hi - 1] + w[k_hi]) / 2)


def test_hodges_lehmann_is_shift_equivariant_and_covers():
    rng = np.random.default_rng(3)
    d = rng.standard_normal(30)
    a = np.array(stats.hodges_lehmann(d))
    np.testing.assert_allclose(np.array(stats.hodges_lehmann(d + 5.0)), a + 5.0, atol=1e-12)
    covered = sum(
        lo <= 0.0 <= hi
        for lo, hi in (stats.hodges_lehmann(rng.standard_normal(30))[1:] for _ in range(400))
    )
    assert 0.92 <= covered / 400 <= 0.985  # nominal 95 % (exact: slightly conservative)


def test_hodges_lehmann_too_few_pairs_and_bad_input():
    est, lo, hi = stats.hodges_lehmann([1.0, 2.0, 3.0, 4.0, 5.0])  # P(T+=0)=1/32 > 0.025
    assert (est, lo, hi) == (3.0, -np.inf, np.inf)
    with pytest.raises(ValueError, match="non-finite"):
        stats.hodges_lehmann([1.0, np.nan, 2.0])
    with pytest.raises(ValueError, match="empty"):
        stats.hodges_lehmann([])
    with pytest.raises(ValueError, match="confidence"):
        stats.hodges_lehmann([1.0, 2.0], confidence=1.5)


def test_tost_and_noninferiority_match_sign_flip_enumeration():
    rng = np.random.default_rng(5)
    d = rng.standard_normal(12) * 0.3 + 0.05
    margin = 0.4
    lower = _brute_one_sided_p(d + margin, greater=True)
    upper = _brute_one_sided_p(d - margin, greater=False)
    assert stats.tost_paired(d, margin) == pytest.approx(max(lower, upper), abs=1e-12)
    assert stats.noninferiority_paired(d, margin) == pytest.approx(upper, abs=1e-12)
    assert stats.nonsuperiority_paired(d, margin) == pytest.approx(lower, abs=1e-12)


def test_tost_decides_both_ways():
    rng = np.random.default_rng(7)
    near = rng.standard_normal(200) * 0.1
    assert stats.tost_paired(near, 0.1) < 1e-6  # equivalent within ±0.1
    far = near + 0.5
    assert stats.tost_paired(far, 0.1) > 0.5  # shifted by 0.5: not equivalent
    assert stats.noninferiority_paired(-far, 0.1) < 1e-6  # better is non-inferior
    assert stats.tost_paired(np.zeros(10), 0.1) < 0.01  # identical runs are equivalent
    with pytest.raises(ValueError, match="margin"):
        stats.tost_paired(near, 0.0)


def test_mde_matches_hand_formula_and_simulated_power():
    rng = np.random.default_rng(11)
    d = rng.standard_normal(60)
    z = 1.959963984540054 + 0.8416212335729143
    expected = z * np.std(d, ddof=1) / np.sqrt(60 * 3 / np.pi)
    assert stats.mde_paired(d) == pytest.approx(expected, rel=1e-12)
    # at the MDE of unit-variance normal differences the signed-rank test has ~80 % power
    shift = z / np.sqrt(60 * 3 / np.pi)
    hits = [scipy.stats.wilcoxon(rng.standard_normal(60) + shift).pvalue < 0.05 for _ in range(600)]
    assert 0.74 <= np.mean(hits) <= 0.86
    assert stats.mde_paired(np.ones(5)) == 0.0
    with pytest.raises(ValueError, match="at least 2"):
        stats.mde_paired([1.0])


def test_n_for_margin_matches_hand_formula_and_simulated_power():
    """TOST at a true difference of 0 with n_for_margin's runs has ~80 % power (both
    one-sided signed-rank tests reject), as does the one-sided non-inferiority test."""
    rng = np.random.default_rng(13)
    sd, margin = 1.0, 0.45
    z2 = 1.6448536269514722 + 1.2815515655446004  # z_0.95 + z_0.9
    z1 = 1.6448536269514722 + 0.8416212335729143  # z_0.95 + z_0.8
    n2, n1 = stats.n_for_margin(sd, margin, 2), stats.n_for_margin(sd, margin, 1)
    assert n2 == int(np.ceil((z2 * sd / margin) ** 2 * np.pi / 3))
    assert n1 == int(np.ceil((z1 * sd / margin) ** 2 * np.pi / 3))
    tost = [stats.tost_paired(rng.standard_normal(n2) * sd, margin) < 0.05 for _ in range(500)]
    assert 0.73 <= np.mean(tost) <= 0.87
    one = [
        stats.noninferiority_paired(rng.standard_normal(n1) * sd, margin) < 0.05 for _ in range(500)
    ]
    assert 0.73 <= np.mean(one) <= 0.87
    assert stats.n_for_margin(0.0, 0.1) == 5  # identical runs: the exact test's floor
    with pytest.raises(ValueError, match="sides"):
        stats.n_for_margin(1.0, 0.1, sides=3)
    with pytest.raises(ValueError, match="margin"):
        stats.n_for_margin(1.0, -0.1)


def test_wilcoxon_greater_matches_sign_flip_enumeration():
    rng = np.random.default_rng(17)
    x, y = rng.standard_normal(11) + 0.4, rng.standard_normal(11)
    assert stats.wilcoxon_greater(x, y) == pytest.approx(_brute_one_sided_p(x - y), abs=1e-12)
    assert stats.wilcoxon_greater(y, x) == pytest.approx(_brute_one_sided_p(y - x), abs=1e-12)
    assert stats.wilcoxon_greater(x, x) == 1.0


def test_mcnemar_two_sided_matches_binomial_sum():
    from math import comb

    for a, b in [(3, 9), (9, 3), (0, 6), (5, 5), (1, 0), (12, 30)]:
        m, k = a + b, min(a, b)
        tail = sum(comb(m, i) for i in range(k + 1)) / 2**m
        assert stats.mcnemar(a, b) == pytest.approx(min(1.0, 2 * tail), rel=1e-12)
    assert stats.mcnemar(0, 0) == 1.0
    with pytest.raises(ValueError, match="only_a"):
        stats.mcnemar(-1, 2)


def _hand_holm(p):
    m = len(p)
    out = [0.0] * m
    order = sorted(range(m), key=lambda i: p[i])
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def _hand_bh(p):
    """min over p_j >= p_i of m·p_j / #{k: p_k <= p_j}, capped at 1."""
    m = len(p)
    rank = [sum(q <= pj for q in p) for pj in p]
    return [min(1.0, min(p[j] * m / rank[j] for j in range(m) if p[j] >= p[i])) for i in range(m)]


def test_holm_and_bh_match_hand_written_references():
    rng = np.random.default_rng(2)
    for _ in range(20):
        p = list(rng.uniform(0, 0.2, 9))
        np.testing.assert_allclose(stats.holm(p), _hand_holm(p), rtol=0, atol=1e-15)
        np.testing.assert_allclose(stats.benjamini_hochberg(p), _hand_bh(p), rtol=0, atol=1e-15)
    # the textbook example: 0.01, 0.04, 0.03, 0.005
    np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(
        stats.benjamini_hochberg([0.01, 0.04, 0.03, 0.005]), [0.02, 0.04, 0.04, 0.02]
    )
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        stats.holm([0.1, 1.2])


def test_holm_worse_uses_holm():
    def table(rows):
        return [{"p_value": p, "result": r} for p, r in rows]

    # Holm: 0.001·3 = 0.003, 0.02·2 = 0.04 < 0.05; 0.03·2 = 0.06 is not
    assert stats.holm_worse(table([(0.001, "−"), (0.02, "−"), (0.5, "o")])) == 2
    assert stats.holm_worse(table([(0.001, "−"), (0.03, "−"), (0.5, "o")])) == 1
    assert stats.holm_worse(table([(0.001, "+"), (0.02, "−"), (0.5, "o")])) == 1


def test_paired_effect_collects_the_pieces():
    rng = np.random.default_rng(13)
    y = rng.uniform(0.5, 1.0, 40)
    x = y - 0.05 + rng.normal(0, 0.02, 40)
    e = stats.paired_effect(x, y, "final", "m", margin=0.1)
    est, lo, hi = stats.hodges_lehmann(x - y)
    assert (e["estimate"], e["ci_low"], e["ci_high"]) == (est, lo, hi)
    assert lo < -0.05 < hi < 0
    assert e["p"] == pytest.approx(scipy.stats.wilcoxon(x, y).pvalue, rel=1e-12)
    assert e["mde"] == stats.mde_paired(x - y)
    assert e["p_equivalence"] < 0.05 and e["p_noninferior"] < 0.05  # within ±0.1
    assert e["p_small_gain"] < 0.05  # the gain (0.05) is shown smaller than 0.1
    assert stats.paired_effect(x, y, "final", "m", margin=0.01)["p_small_gain"] > 0.5
    with pytest.raises(ValueError, match="equal 1-d"):
        stats.paired_effect(x, y[:3], "final", "m")


def test_corrected_leaves_non_finite_p_out_of_the_family():
    h, b = stats.corrected([0.01, np.nan, 0.04])
    np.testing.assert_allclose(h[[0, 2]], stats.holm([0.01, 0.04]))
    np.testing.assert_allclose(b[[0, 2]], stats.benjamini_hochberg([0.01, 0.04]))
    assert np.isnan(h[1]) and np.isnan(b[1])
    assert stats.corrected([])[0].size == 0
