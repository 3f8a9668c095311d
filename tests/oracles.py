"""Independent float64 NumPy/SciPy oracles for the tests (STYLE: Tests).

Written from the formulas (docs/algorithms.md §1–§3), not from jcps's code: SciPy's L-BFGS-B on
the C-REPS dual in the rewards' own units, NumPy least squares for the weighted
fit, a plain successive over-relaxation loop for PUBSVE's dual, the BBOB Rastrigin
(checked against ``cma``) and a brute-force search for where the catapult's shot
meets the terrain. The benchmark's NumPy baseline loop (``benchmarks.reference``)
is built from the same pieces.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from scipy.special import logsumexp


def creps_dual(x, R, phi, epsilon):
    """g(η, ν) and its gradient (docs/algorithms.md §2)."""
    eta, nu = x[0], x[1:]
    n = len(R)
    A = R - phi @ nu
    lme = logsumexp(A / eta) - np.log(n)
    d = np.exp(A / eta - logsumexp(A / eta))
    g = eta * epsilon + nu @ phi.mean(0) + eta * lme
    d_eta = epsilon + lme - d @ A / eta
    d_nu = phi.mean(0) - d @ phi
    return g, np.concatenate([[d_eta], d_nu])


def solve_creps_dual(R, phi, epsilon, eta_min=1e-8):
    """L-BFGS-B from η = 1, ν = 1 (the authors' start); returns (η, ν, d, g)."""
    F = phi.shape[1]
    res = minimize(
        creps_dual,
        np.concatenate([[1.0], np.ones(F)]),
        args=(R, phi, epsilon),
        jac=True,
        method="L-BFGS-B",
        bounds=[(eta_min, None)] + [(None, None)] * F,
        options=dict(maxiter=50000, maxfun=100000, ftol=1e-15, gtol=1e-12),
    )
    eta, nu = res.x[0], res.x[1:]
    A = (R - phi @ nu) / eta
    return eta, nu, np.exp(A - logsumexp(A)), res.fun


def weighted_fit(phi, theta, d, ridge, mean_old):
    """Ridge-weighted least squares via lstsq on the augmented system; Σ by the formula."""
    F = phi.shape[1]
    sq = np.sqrt(d)[:, None]
    X = np.vstack([sq * phi, np.sqrt(ridge) * np.eye(F)])
    Y = np.vstack([sq * theta, np.zeros((F, theta.shape[1]))])
    Wt = np.linalg.lstsq(X, Y, rcond=None)[0]
    mu = mean_old if mean_old is not None else phi @ Wt
    diff = theta - mu
    Sigma = (diff * d[:, None]).T @ diff / (1.0 - np.sum(d**2))
    return Wt.T, Sigma


def rastrigin_reward(params, s, a):
    """NumPy contextual Rastrigin r(a, s) for M = N = 1 (docs/algorithms.md §7.1), cma-free f3."""
    W, V, b = (np.asarray(p, float) for p in params)
    s = np.atleast_1d(s)
    M = s.shape[0]
    x_opt = np.einsum("m,nmk,k->n", s, W, s) / (100.0 * M) + b
    x = np.atleast_1d(np.clip(a, -5, 5)) - x_opt
    # T_osz
    xh = np.where(x != 0, np.log(np.abs(np.where(x != 0, x, 1.0))), 0.0)
    c1, c2 = np.where(x > 0, 10.0, 5.5), np.where(x > 0, 7.9, 3.1)
    x = np.where(x != 0, np.sign(x) * np.exp(xh + 0.049 * (np.sin(c1 * xh) + np.sin(c2 * xh))), 0)
    # T_asy^0.2 and Λ^10 (D = 1: exponent 1, scale 1)
    D = x.shape[0]
    frac = np.linspace(0, 1, D) if D > 1 else np.zeros(1)
    x = np.where(x > 0, np.abs(x) ** (1 + 0.2 * frac * np.sqrt(np.abs(x))), x)
    z = np.sqrt(10.0) ** frac * x
    f = 10 * (D - np.sum(np.cos(2 * np.pi * z))) + np.sum(z**2)
    return -f + s @ V @ s / (10.0 * M)


def rbf(gamma, x, y):
    """exp(−γ‖x − y‖²) for row-vector sets."""
    return np.exp(-gamma * ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1))


def sor_pubsve(
    s, r, H, gamma, omega=1.0, tol=1e-4, max_sweeps=50, lam0=None, active_sweeps=0, active_size=32
):
    """Projected SOR on the PUBSVE dual, one coordinate at a time in Python (docs/algorithms.md §3).

    With ``active_sweeps`` > 0, before each full sweep up to that many sweeps over the
    first ``active_size`` support vectors (λ_i > 0) until one changes λ by ≤ tol.
    Returns (λ, shift, full sweeps)."""
    shift = r.min()
    rs = r - shift
    Q = rbf(gamma, s, s) + 1.0 / H
    lam = np.zeros(len(r)) if lam0 is None else np.maximum(lam0, 0.0).copy()
    Qlam = Q @ lam
    scale = max(rs.max(), 1e-30)

    def sweep(coordinates):
        nonlocal Qlam
        change = 0.0
        for i in coordinates:
            new = max(0.0, lam[i] - omega * (Qlam[i] - rs[i]) / Q[i, i])
            delta = new - lam[i]
            if delta != 0.0:
                lam[i] = new
                Qlam += delta * Q[:, i]
                change = max(change, abs(delta))
        return change

    sweeps = 0
    while sweeps < max_sweeps:
        active = np.flatnonzero(lam > 0)[:active_size]
        for _ in range(active_sweeps if len(active) else 0):
            if sweep(active) <= tol * scale:
                break
        sweeps += 1
        if sweep(range(len(r))) <= tol * scale:
            break
    return lam, shift, sweeps


CATAPULT_TERRAIN = np.array(
    [[0, 0], [2, -0.5], [3, 0.5], [4, 0.25], [5, 2.5], [7, 0], [10, 0.5], [15, 0]], dtype=float
)


def catapult_hit(theta, v, dx=1e-3, g=9.8):
    """Hit point by stepping along x in steps of ``dx`` and bisecting the first crossing
    of the drag-free trajectory below the terrain (independent of the closed form)."""
    theta = float(np.clip(theta, 0.0, np.pi / 2))
    v = float(np.clip(v, 5.0, 10.0))
    cos = max(np.cos(theta), 1e-12)

    def gap(x):  # trajectory minus terrain
        y = x * np.tan(theta) - g * x**2 / (2 * v**2 * cos**2)
        return y - np.interp(x, CATAPULT_TERRAIN[:, 0], CATAPULT_TERRAIN[:, 1])

    # Every shot lands before it falls to the terrain's lowest point (y = −0.5);
    # steep shots land within a tiny distance, so the step scales with that bound.
    tan, c = np.tan(theta), g / (2 * v**2 * cos**2)
    x_max = (tan + np.sqrt(tan**2 + 2 * c)) / (2 * c)
    step = min(dx, x_max / 1e4)
    x = np.arange(1, int(1.01 * x_max / step) + 2) * step
    below = np.nonzero(gap(x) < 0)[0]
    i = below[0]
    lo, hi = (x[i - 1] if i > 0 else 0.0), x[i]
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(mid) >= 0 and mid > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def ccmaes_update(state: dict, s_raw, phi, theta, R, ridge, n_context_dims):
    """One C-CMA-ES update, transcribed loop by loop from docs/algorithms.md §9 (float64).

    ``state`` has W [n, F], C [n, n], var, p_sigma [n], p_c [n], g (updates done).
    Returns the new state's dict and h_sigma.
    """
    W, C, var = state["W"], state["C"], state["var"]
    n, F = W.shape
    N, M = len(R), n_context_dims
    D, mu = n + M, N // 2
    w_raw = [np.log(mu + 0.5) - np.log(k) if k <= mu else 0.0 for k in range(1, N + 1)]
    w_sorted = np.array(w_raw) / sum(w_raw)
    mu_eff = 1.0 / sum(x * x for x in w_sorted)
    c_1 = 2.0 / ((D + 1.3) ** 2 + mu_eff)
    c_mu = min(1 - c_1, 2 * (mu_eff - 2 + 1 / mu_eff) / ((D + 2) ** 2 + mu_eff))
    c_c = (4 + mu_eff / D) / (4 + D + 2 * mu_eff / D)
    c_s = (mu_eff + 2) / (D + mu_eff + 5)
    d_s = 1 + 2 * max(0.0, np.sqrt((mu_eff - 1) / (D + 1)) - 1) + c_s + np.log(M + 1)
    chi_n = np.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    # 1. the baseline: ridge on [1, s_j, s_j s_k (j <= k)], the intercept unpenalised
    rows = []
    for s in s_raw:
        row = [1.0] + [s[j] for j in range(M)]
        row += [s[j] * s[k] for j in range(M) for k in range(j, M)]
        rows.append(row)
    X = np.array(rows)
    P = np.diag([0.0] + [ridge] * (X.shape[1] - 1))
    beta = np.linalg.solve(X.T @ X + P, X.T @ R)
    A = R - X @ beta
    order = sorted(range(N), key=lambda i: -A[i])  # best first
    d = np.zeros(N)
    for rank, i in enumerate(order):
        d[i] = w_sorted[rank]
    # 2.
    sigma = np.sqrt(var)
    phi_bar = phi.mean(axis=0)
    m_old = W @ phi_bar
    Y = [(theta[i] - W @ phi[i]) / sigma for i in range(N)]
    # 3.
    lhs = sum(d[i] * np.outer(phi[i], phi[i]) for i in range(N)) + ridge * np.eye(F)
    rhs = sum(d[i] * np.outer(phi[i], theta[i]) for i in range(N))
    W_new = np.linalg.solve(lhs, rhs).T
    # 4.
    delta = (W_new @ phi_bar - m_old) / sigma
    lam, B = np.linalg.eigh(C)
    C_inv_sqrt = B @ np.diag(1 / np.sqrt(lam)) @ B.T
    p_s = (1 - c_s) * state["p_sigma"] + np.sqrt(c_s * (2 - c_s) * mu_eff) * C_inv_sqrt @ delta
    g = state["g"] + 1
    # 5.
    h_s = 1.0 if (p_s @ p_s) / n / np.sqrt(1 - (1 - c_s) ** (2 * g)) < 2 + 4 / (n + 1) else 0.0
    # 6.
    p_c = (1 - c_c) * state["p_c"] + h_s * np.sqrt(c_c * (2 - c_c) * mu_eff) * delta
    # 7.
    c_1a = c_1 * (1 - (1 - h_s) * c_c * (2 - c_c))
    rank_mu = sum(d[i] * np.outer(Y[i], Y[i]) for i in range(N))
    C_new = (1 - c_1a - c_mu) * C + c_mu * rank_mu + c_1 * np.outer(p_c, p_c)
    # 8.
    var_new = var * np.exp(min(0.6, (c_s / d_s) * (np.linalg.norm(p_s) / chi_n - 1))) ** 2
    new = dict(W=W_new, C=C_new, var=var_new, p_sigma=p_s, p_c=p_c, g=g)
    return new, h_s


def continuous_ucb(candidates, mem_s, mem_rho, mem_w, width, B, xi):
    """The continuous selection's bound at each candidate, loop by loop (issue 20):
    K(c) = Σ_j w_j k(c, s_j), X(c) = Σ_j w_j k ρ_j / K(c), soft count N(c) = K(c) / m(c)
    with m the kernel's mass in the box (erf), bonus 2B √(ξ log max(Σ w, 1) / N(c));
    +inf where N(c) is 0."""
    from scipy.special import erf

    n = max(float(np.sum(mem_w)), 1.0)
    r = np.sqrt(width)
    out = []
    for c in candidates:
        K = S = 0.0
        for s, rho, w in zip(mem_s, mem_rho, mem_w, strict=True):
            k = np.exp(-width * np.sum((c - s) ** 2))
            K += w * k
            S += w * k * rho
        mass = 1.0  # ∫ over the box of the kernel at c, relative to the centre's
        for x in c:
            mass *= (erf(r * (1 - x)) + erf(r * x)) / (2 * erf(r / 2))
        N = K / mass
        out.append(np.inf if N <= 1e-30 else S / K + 2 * B * np.sqrt(xi * np.log(n) / N))
    return np.array(out)


# Stored oracles ---------------------------------------------------------------------
# An oracle on fixed data is computed once, stored with its inputs in
# tests/oracle_data/NAME.npz ("in/…" and "out/…" arrays) and read by the tests;
# `python -m tests.oracles --regenerate [NAME …]` recomputes and rewrites them, and
# tests/test_oracles.py (slow tier) checks that a recomputation gives the stored values.

ORACLE_DATA = Path(__file__).with_name("oracle_data")
TEST_DATA = Path(__file__).with_name("data")

# test_creps.test_dual_matches_lbfgsb's cases: (scale, n, F, ε)
CREPS_DUAL_CASES = [
    (scale, n, F, epsilon)
    for epsilon in (0.1, 1.0)
    for n, F in ((20, 1), (200, 3), (200, 11), (500, 6))
    for scale in (1e-3, 1.0, 1e4)
]


def creps_problem(seed, n, F, scale):
    """Rewards linear in uniform features plus noise, times ``scale``; φ = [1, u]."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(size=(n, F - 1))
    phi = np.concatenate([np.ones((n, 1)), u], axis=1)
    R = scale * (rng.normal(size=n) + 2.0 * u.sum(1) + 3.0)
    return R, phi


def case_key(scale, n, F, epsilon):
    return f"scale{scale:g}_n{n}_F{F}_eps{epsilon:g}"


def _creps_dual_cases():
    inputs, outputs = {}, {}
    for scale, n, F, epsilon in CREPS_DUAL_CASES:
        key = case_key(scale, n, F, epsilon)
        R, phi = creps_problem(n * F, n, F, scale)
        inputs |= {f"{key}/R": R, f"{key}/phi": phi, f"{key}/epsilon": np.float64(epsilon)}
        eta, _, d, g = solve_creps_dual(R, phi, epsilon)
        outputs |= {f"{key}/eta": np.float64(eta), f"{key}/d": d, f"{key}/g": np.float64(g)}
    return inputs, outputs


def _creps_dual_stalls():
    """L-BFGS-B's dual value on tests/data/creps_dual_stalls.npz (float32 inputs, solved
    in float64, ε = 2): test_creps.test_updates_where_the_weights_collapse_…"""
    data = np.load(TEST_DATA / "creps_dual_stalls.npz")
    inputs = {"R": data["R"], "phi": data["phi"], "epsilon": np.float64(2.0)}
    g = [
        solve_creps_dual(R.astype(float), phi.astype(float), 2.0)[3]
        for R, phi in zip(data["R"], data["phi"], strict=True)
    ]
    return inputs, {"g": np.array(g)}


# name: (computation, rtol, atol of a recomputation against the stored outputs). L-BFGS-B
# is deterministic on one machine; another BLAS may round its line searches otherwise,
# so the recomputation must agree to far tighter than the tests' own tolerances
# (test_creps: weights 1e-6 at scale 1 and 1e-3 otherwise, dual values 1e-9 relative).
ORACLES = {
    "creps_dual_cases": (_creps_dual_cases, 1e-8, 1e-10),
    "creps_dual_stalls": (_creps_dual_stalls, 1e-10, 1e-12),
}


def compute_oracle(name):
    """(inputs, outputs) of one oracle, computed now."""
    if name not in ORACLES:
        raise ValueError(f"unknown oracle {name!r}; known: {sorted(ORACLES)}")
    return ORACLES[name][0]()


def stored_oracle(name):
    """(inputs, outputs) of one oracle as stored in tests/oracle_data/NAME.npz."""
    path = ORACLE_DATA / f"{name}.npz"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run python -m tests.oracles --regenerate")
    with np.load(path) as data:
        split = {"in": {}, "out": {}}
        for key in data.files:
            side, rest = key.split("/", 1)
            split[side][rest] = data[key]
    return split["in"], split["out"]


def write_oracle(name):
    """Compute one oracle and store it with its inputs; returns the file's path."""
    inputs, outputs = compute_oracle(name)
    ORACLE_DATA.mkdir(exist_ok=True)
    path = ORACLE_DATA / f"{name}.npz"
    arrays = {f"in/{k}": v for k, v in inputs.items()} | {f"out/{k}": v for k, v in outputs.items()}
    np.savez_compressed(path, **arrays)
    return path


def main(argv=None):
    import argparse

    parser = argparse.ArgumentParser(prog="python -m tests.oracles", description=__doc__)
    parser.add_argument("--regenerate", nargs="*", metavar="NAME", help="all when no name")
    args = parser.parse_args(argv)
    if args.regenerate is None:
        for name in sorted(ORACLES):
            print(name, ORACLE_DATA / f"{name}.npz")
        return 0
    for name in args.regenerate or sorted(ORACLES):
        print(f"wrote {write_oracle(name)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
