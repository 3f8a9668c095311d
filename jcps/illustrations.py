"""Data for the paper's illustration of incremental PUBSVE (Fig. 1), from the real code.

Toy task: the best reward V(s) = 1 + ½ sin(2πs) on s ∈ [0, 1]; each iteration draws
new samples uniformly from the band of width 1.5 below V (the figure's "white area").
Every iteration fits PUBSVE on the new samples plus the previous support vectors
(``pubsve.incremental_fit``) and the SVR on all samples so far (``svr.fit``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jcps import pubsve, svr


def true_boundary(s):
    return 1.0 + 0.5 * np.sin(2 * np.pi * s)


def pubsve_iterations(
    seed: int = 0, n_iterations: int = 4, n_new: int = 15, H: float = 100.0
) -> dict[str, np.ndarray]:
    """Arrays per iteration k (prefix ``k<i>_``): new samples, the support vectors
    carried into the fit, the forgotten samples, and V̂ and r̃ on a grid."""
    rng = np.random.default_rng(seed)
    grid = np.linspace(0, 1, 201)
    model = pubsve.empty(64, 1, H=H)
    seen_s, seen_r = np.zeros(0), np.zeros(0)
    out: dict[str, np.ndarray] = {"grid": grid, "V": true_boundary(grid)}
    for k in range(n_iterations):
        s_new = rng.uniform(0, 1, n_new)
        r_new = true_boundary(s_new) - rng.uniform(0, 1.5, n_new)
        carried = np.asarray(model.mask & (model.lam > 0))
        carried_s, carried_r = np.asarray(model.s)[carried, 0], np.asarray(model.r)[carried]
        train_s = np.concatenate([carried_s, s_new])
        gamma = float(
            pubsve.kernel_width(jnp.asarray(train_s[:, None]), jnp.ones(len(train_s), bool))
        )
        model, _ = pubsve.incremental_fit(
            model,
            jnp.asarray(s_new[:, None]),
            jnp.asarray(r_new),
            jnp.ones(n_new, bool),
            H,
            gamma,
            tol=1e-8,
            max_sweeps=5000,
        )
        forgotten = ~np.isin(seen_s, carried_s)
        seen_s, seen_r = np.concatenate([seen_s, s_new]), np.concatenate([seen_r, r_new])
        level, _ = svr.fit(
            jnp.asarray(seen_s[:, None]),
            jnp.asarray(seen_r),
            jnp.ones(len(seen_s), bool),
            gamma,
            n_iter=2000,
        )
        g = jnp.asarray(grid[:, None])
        out |= {
            f"k{k}_new_s": s_new,
            f"k{k}_new_r": r_new,
            f"k{k}_carried_s": carried_s,
            f"k{k}_carried_r": carried_r,
            f"k{k}_forgotten_s": seen_s[: len(forgotten)][forgotten],
            f"k{k}_forgotten_r": seen_r[: len(forgotten)][forgotten],
            f"k{k}_upper": np.asarray(pubsve.predict(model, g)),
            # V̂ on this fit's own training data (the report checks V̂ ≥ r there)
            f"k{k}_upper_train": np.asarray(pubsve.predict(model, jnp.asarray(train_s[:, None]))),
            f"k{k}_level": np.asarray(svr.predict(level, g)),
            f"k{k}_gamma": np.array(gamma),
        }
    out["n_iterations"] = np.array(n_iterations)
    return out


def write(folder, **kwargs) -> None:
    """Compute the illustration and store it as ``folder/iterations.npz``."""
    from pathlib import Path

    from jcps import results

    with jax.default_matmul_precision("highest"):
        data = pubsve_iterations(**kwargs)
    results.save_npz(Path(folder) / "iterations.npz", **data)
