"""Independent NumPy/SciPy references: test oracles and the benchmark's baseline loop.

Written from the formulas (SPEC §1, §2), not from jcps's code: SciPy's L-BFGS-B
on the C-REPS dual in the rewards' own units, NumPy least squares for the
weighted fit, and a one-episode-at-a-time C-REPS loop as the authors' library
runs it (a deque of samples, one update every ``update_every`` episodes).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.optimize import minimize
from scipy.special import logsumexp


def creps_dual(x, R, phi, epsilon):
    """g(η, ν) and its gradient (SPEC §2)."""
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


def quadratic_features(s):
    """[1, s, s²] for a 1-D normalised context."""
    return np.array([1.0, s, s * s])


def creps_loop(
    reward,
    n_episodes,
    update_every,
    epsilon,
    rng,
    n_samples_per_update=200,
    ridge=1e-10,
    sigma0=1.0,
    context_box=(-5.0, 5.0),
    action_box=(-5.0, 5.0),
):
    """C-REPS on a 1-D-context, 1-D-action task, one episode at a time (the baseline).

    ``reward(s, a)`` is a plain Python/NumPy function. Returns the final (W, Σ).
    """
    lo, hi = context_box
    W = np.zeros((1, 3))
    Sigma = np.eye(1) * sigma0**2
    buffer: deque = deque(maxlen=n_samples_per_update)
    for episode in range(1, n_episodes + 1):
        s = rng.uniform(lo, hi)
        phi = quadratic_features((s - lo) / (hi - lo))
        a = np.clip(rng.multivariate_normal(W @ phi, Sigma), *action_box)
        buffer.append((phi, a, reward(s, a)))
        if episode % update_every == 0:
            P = np.array([b[0] for b in buffer])
            T = np.array([b[1] for b in buffer])
            R = np.array([b[2] for b in buffer])
            _, _, d, _ = solve_creps_dual(R, P, epsilon)
            W, Sigma = weighted_fit(P, T, d, ridge, P @ W.T)
            Sigma += 1e-12 * np.eye(1)
    return W, Sigma


def rastrigin_reward(params, s, a):
    """NumPy contextual Rastrigin r(a, s) for M = N = 1 (SPEC §7.1), via cma-free f3."""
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


def sor_pubsve(s, r, H, gamma, omega=1.0, tol=1e-4, max_sweeps=50, lam0=None):
    """Projected SOR on the PUBSVE dual, one coordinate at a time in Python (SPEC §3).

    Returns (λ, shift, sweeps)."""
    shift = r.min()
    rs = r - shift
    Q = rbf(gamma, s, s) + 1.0 / H
    lam = np.zeros(len(r)) if lam0 is None else np.maximum(lam0, 0.0).copy()
    Qlam = Q @ lam
    scale = max(rs.max(), 1e-30)
    sweeps = 0
    while sweeps < max_sweeps:
        sweeps += 1
        change = 0.0
        for i in range(len(r)):
            new = max(0.0, lam[i] - omega * (Qlam[i] - rs[i]) / Q[i, i])
            delta = new - lam[i]
            if delta != 0.0:
                lam[i] = new
                Qlam += delta * Q[:, i]
                change = max(change, abs(delta))
        if change <= tol * scale:
            break
    return lam, shift, sweeps


def acreps_loop(
    reward,
    n_episodes,
    update_every,
    epsilon,
    rng,
    n_samples_per_update=200,
    ridge=1e-10,
    sigma0=1.0,
    tau=10.0,
    H=100.0,
    svr_max_samples=5000,
    context_box=(-5.0, 5.0),
    action_box=(-5.0, 5.0),
):
    """aC-REPS on a 1-D-context, 1-D-action task, one episode at a time (the baseline):
    NumPy SOR for PUBSVE on new samples + support vectors, sklearn's SVR on the history
    (subsampled), the softmax draw without replacement, then C-REPS. Returns (W, Σ)."""
    from sklearn.svm import SVR

    lo, hi = context_box
    W = np.zeros((1, 3))
    Sigma = np.eye(1) * sigma0**2
    S, P, T, R = [], [], [], []
    sv_s, sv_r, sv_lam = np.zeros((0, 1)), np.zeros(0), np.zeros(0)
    for episode in range(1, n_episodes + 1):
        s = rng.uniform(lo, hi)
        u = (s - lo) / (hi - lo)
        phi = quadratic_features(u)
        a = np.clip(rng.multivariate_normal(W @ phi, Sigma), *action_box)
        S.append([u]), P.append(phi), T.append(a), R.append(reward(s, a))
        if episode % update_every:
            continue
        s_all, r_all = np.array(S), np.array(R)
        s_train = np.vstack([sv_s, s_all[-update_every:]])
        r_train = np.concatenate([sv_r, r_all[-update_every:]])
        d = np.sqrt(((s_train[:, None] - s_train[None]) ** 2).sum(-1))
        gamma = 10.0 * d[~np.eye(len(d), dtype=bool)].mean()
        lam0 = np.concatenate([sv_lam, np.zeros(update_every)])
        lam, shift, _ = sor_pubsve(s_train, r_train, H, gamma, lam0=lam0)
        keep = lam > 0
        sv_s, sv_r, sv_lam = s_train[keep], r_train[keep], lam[keep]
        upper = shift + lam.sum() / H + rbf(gamma, s_all, s_train) @ lam
        sub = rng.choice(len(r_all), min(len(r_all), svr_max_samples), replace=False)
        mean, std = r_all[sub].mean(), max(r_all[sub].std(), 1e-12)
        model = SVR(kernel="rbf", gamma=gamma, C=1.0, epsilon=0.1)
        model.fit(s_all[sub], (r_all[sub] - mean) / std)
        level = mean + std * model.predict(s_all)
        r_bar = (r_all - level) / np.maximum(upper - level, 1e-12)
        logits = tau * r_bar
        p = np.exp(logits - logits.max())
        k = min(len(r_all), n_samples_per_update)
        idx = rng.choice(len(r_all), k, replace=False, p=p / p.sum())
        Pt, Tt, Rt = np.array(P)[idx], np.array(T)[idx], r_all[idx]
        _, _, w, _ = solve_creps_dual(Rt, Pt, epsilon)
        W, Sigma = weighted_fit(Pt, Tt, w, ridge, Pt @ W.T)
        Sigma += 1e-12 * np.eye(1)
    return W, Sigma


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
