"""The benchmark's baseline: C-REPS, aC-REPS and C-CMA-ES loops in NumPy/SciPy, one run
at a time.

Written from the formulas (SPEC §1, §2), not from jcps's code: SciPy's L-BFGS-B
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

__all__ = ["acreps_loop", "ccmaes_loop", "creps_loop", "quadratic_features", "rastrigin_reward"]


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
    N = ``update_every`` episodes, one update (SPEC §9, ``tests.oracles``) after each N.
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
