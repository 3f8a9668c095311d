"""The benchmark's baseline: C-REPS, aC-REPS and C-CMA-ES loops in NumPy/SciPy, one run
at a time.

Written from the formulas (docs/algorithms.md §1, §2), not from jcps's code: SciPy's L-BFGS-B
on the C-REPS dual in the rewards' own units, NumPy least squares for the
weighted fit, and a one-episode-at-a-time C-REPS loop as the authors' library
runs it (a deque of samples, one update every ``update_every`` episodes).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from tests.oracles import (
    ccmaes_update,
    rastrigin_reward,
    rbf,
    solve_creps_dual,
    sor_pubsve,
    weighted_fit,
)

__all__ = [
    "acreps_loop",
    "catapult_reward",
    "ccmaes_loop",
    "creps_loop",
    "nystroem_features",
    "quadratic_features",
    "rastrigin_reward",
]


def quadratic_features(s):
    """[1, s, s²] for a 1-D normalised context."""
    return np.array([1.0, s, s * s])


def nystroem_features(n_components=10, gamma=10.0):
    """φ(u) = [1, k(u, c) K_cc^{-1/2}] on 1-D normalised contexts with evenly spaced
    landmarks (docs/algorithms.md §1; eigenvalues below 1e-12 of the largest dropped)."""
    c = np.linspace(0.0, 1.0, n_components)
    evals, evecs = np.linalg.eigh(np.exp(-gamma * (c[:, None] - c[None, :]) ** 2))
    keep = evals > 1e-12 * evals.max()
    inv_sqrt = (evecs[:, keep] / np.sqrt(evals[keep])) @ evecs[:, keep].T
    return lambda u: np.concatenate([[1.0], np.exp(-gamma * (u - c) ** 2) @ inv_sqrt])


CATAPULT_TERRAIN = np.array(
    [[0, 0], [2, -0.5], [3, 0.5], [4, 0.25], [5, 2.5], [7, 0], [10, 0.5], [15, 0]], dtype=float
)


_X0 = CATAPULT_TERRAIN[:, 0]
_Y0 = CATAPULT_TERRAIN[:, 1]
_X1 = np.append(_X0[1:], np.inf)  # flat ground beyond the terrain's last point
_SLOPE = np.append(np.diff(_Y0) / np.diff(_X0), 0.0)


def catapult_reward(s, a, velocity_penalty=0.5, g=9.8):
    """r = −|s − x_h| − 0.5 v: where the shot (θ, v) meets the piecewise-linear terrain,
    in NumPy over all segments at once (each segment's quadratic, cancellation-free
    roots; docs/algorithms.md §7.2)."""
    theta = np.clip(a[0], 0.0, np.pi / 2)
    v = np.clip(a[1], 5.0, 10.0)
    cos = max(np.cos(theta), 1e-12)
    c, tan = g / (2 * v**2 * cos**2), np.sin(theta) / cos
    B, C0 = _SLOPE - tan, _Y0 - _SLOPE * _X0  # c x² + B x + C0 = 0 per segment
    disc = B * B - 4 * c * C0
    q = -0.5 * (B + np.copysign(np.sqrt(np.maximum(disc, 0.0)), B))
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = np.stack([q / c, np.where(q != 0, C0 / q, np.inf)])
    eps = 1e-9 * (1 + np.abs(roots))
    ok = (disc >= 0) & (roots > _X0 - eps) & (roots <= _X1 + eps) & (roots > 1e-9)
    x_hit = np.min(np.where(ok, roots, np.inf))
    x_hit = max(x_hit, 0.0) if np.isfinite(x_hit) else 0.0
    return -abs(float(np.ravel(s)[0]) - x_hit) - velocity_penalty * v


def _initial_policy(features, initial_mean, sigma0):
    mean0 = np.asarray(initial_mean, dtype=float)
    W = np.zeros((len(mean0), len(features(0.5))))
    W[:, 0] = mean0
    return W, np.eye(len(mean0)) * sigma0**2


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
    features=quadratic_features,
    initial_mean=(0.0,),
):
    """C-REPS on a 1-D-context task, one episode at a time (the baseline).

    ``reward(s, a)`` is a plain Python/NumPy function, ``features(u)`` the context
    features of a normalised context, ``initial_mean`` the policy's first mean [N].
    Returns the final (W, Σ).
    """
    lo, hi = context_box
    W, Sigma = _initial_policy(features, initial_mean, sigma0)
    n = W.shape[0]
    buffer: deque = deque(maxlen=n_samples_per_update)
    for episode in range(1, n_episodes + 1):
        s = rng.uniform(lo, hi)
        phi = features((s - lo) / (hi - lo))
        a = np.clip(rng.multivariate_normal(W @ phi, Sigma), *action_box)
        buffer.append((phi, a, reward(s, a)))
        if episode % update_every == 0:
            P = np.array([b[0] for b in buffer])
            T = np.array([b[1] for b in buffer])
            R = np.array([b[2] for b in buffer])
            _, _, d, _ = solve_creps_dual(R, P, epsilon)
            W, Sigma = weighted_fit(P, T, d, ridge, P @ W.T)
            Sigma += 1e-12 * np.eye(n)
    return W, Sigma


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
    features=quadratic_features,
    initial_mean=(0.0,),
):
    """aC-REPS on a 1-D-context task, one episode at a time (the baseline):
    NumPy SOR for PUBSVE on new samples + support vectors, sklearn's SVR on the history
    (subsampled), the softmax draw without replacement, then C-REPS. Returns (W, Σ)."""
    from sklearn.svm import SVR

    lo, hi = context_box
    W, Sigma = _initial_policy(features, initial_mean, sigma0)
    n = W.shape[0]
    S, P, T, R = [], [], [], []
    sv_s, sv_r, sv_lam = np.zeros((0, 1)), np.zeros(0), np.zeros(0)
    for episode in range(1, n_episodes + 1):
        s = rng.uniform(lo, hi)
        u = (s - lo) / (hi - lo)
        phi = features(u)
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
        Sigma += 1e-12 * np.eye(n)
    return W, Sigma


def ccmaes_loop(
    reward,
    n_episodes,
    update_every,
    rng,
    ridge=1e-10,
    sigma0=1.0,
    context_box=(-5.0, 5.0),
    action_box=(-5.0, 5.0),
    **_,
):
    """C-CMA-ES on a 1-D-context, 1-D-action task, one episode at a time: the last
    N = ``update_every`` episodes, one update (docs/algorithms.md §9, ``tests.oracles``)
    after each N.
    Returns the final (W, Σ)."""
    lo, hi = context_box
    state = dict(W=np.zeros((1, 3)), C=np.eye(1), var=sigma0**2, p_sigma=np.zeros(1))
    state |= dict(p_c=np.zeros(1), g=0)
    buffer: deque = deque(maxlen=update_every)
    for episode in range(1, n_episodes + 1):
        s = rng.uniform(lo, hi)
        phi = quadratic_features((s - lo) / (hi - lo))
        Sigma = state["var"] * state["C"]
        a = np.clip(rng.multivariate_normal(state["W"] @ phi, Sigma), *action_box)
        buffer.append((s, phi, a, reward(s, a)))
        if episode % update_every == 0:
            S = np.array([[b[0]] for b in buffer])
            P, T, R = (np.array([b[i] for b in buffer]) for i in (1, 2, 3))
            state, _ = ccmaes_update(state, S, P, T, R, ridge, 1)
    return state["W"], state["var"] * state["C"]
