"""Data for the paper's illustrations, from the real code: incremental PUBSVE
(Fig. 1) and the arm's learned throws (Fig. 4(a)).

Fig. 1's toy task: the best reward V(s) = 1 + ½ sin(2πs) on s ∈ [0, 1]; each iteration draws
new samples uniformly from the band of width 1.5 below V (the figure's "white area").
Every iteration fits PUBSVE on the new samples plus the previous support vectors
(``pubsve.incremental_fit``) and the SVR on all samples so far (``svr.fit``).

Fig. 4(a)'s learned throws: the final policy mean of the best arm run at a few
targets, replayed in C MuJoCo (``jcps.envs.arm.throw_record``) for
``jcps.paper.render``; computed after the arm sweep, because the figures never compute.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jcps.core import features, pubsve, svr
from jcps.experiment import provenance, results

# Fig. 4(a)'s targets of the learned throws, inside the target area [-3, 3] x [3, 6]
# and away from the initial throw's landing point near its centre; the first is
# animated.
ARM_TARGETS = np.array([[1.5, 5.25], [-1.5, 5.25], [-1.5, 3.75], [1.5, 3.75]])


# The toy's fits run to convergence (the figure shows the estimators, not a budget).
TOY_TOL, TOY_MAX_SWEEPS, TOY_SVR_ITERS = 1e-8, 5000, 2000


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
            tol=TOY_TOL,
            max_sweeps=TOY_MAX_SWEEPS,
        )
        forgotten = ~np.isin(seen_s, carried_s)
        seen_s, seen_r = np.concatenate([seen_s, s_new]), np.concatenate([seen_r, r_new])
        level, _ = svr.fit(
            jnp.asarray(seen_s[:, None]),
            jnp.asarray(seen_r),
            jnp.ones(len(seen_s), bool),
            gamma,
            n_iter=TOY_SVR_ITERS,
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
            # V̂ on this fit's own training data, carried then new (the report checks
            # V̂ ≥ r there)
            f"k{k}_upper_train": np.asarray(pubsve.predict(model, jnp.asarray(train_s[:, None]))),
            f"k{k}_level": np.asarray(svr.predict(level, g)),
            f"k{k}_gamma": np.array(gamma),
        }
    out["n_iterations"] = np.array(n_iterations)
    return out


# What Fig. 1's toy calls, whose versions and code digests its manifest records.
TOY_SOLVERS = ["jcps.core.pubsve", "jcps.core.svr"]
TOY_MANIFEST = provenance.COMPUTED_MANIFEST


def write(folder, **kwargs) -> None:
    """Compute the illustration and store it as ``folder/iterations.npz`` with its
    manifest ``TOY_MANIFEST`` (code, packages, machine, solver versions and code digests:
    ``jcps.experiment.provenance.computed_manifest``, as a sweep records them)."""
    import inspect

    from jcps.core.pubsve import sor_native

    with jax.default_matmul_precision("highest"):
        data = pubsve_iterations(**kwargs)
    settings = {
        k: p.default for k, p in inspect.signature(pubsve_iterations).parameters.items()
    } | kwargs
    device = jax.devices()[0]
    config = {
        "kind": "Fig. 1: incremental PUBSVE on 1-D toy data",
        "writer": "jcps.paper.illustrations.pubsve_iterations",
        **settings,
        "dtype": str(data["k0_upper"].dtype),
        "pubsve": {"tol": TOY_TOL, "max_sweeps": TOY_MAX_SWEEPS, "native": sor_native.enabled()},
        "svr": {"n_iter": TOY_SVR_ITERS, "landmarks": "none (the exact kernel)"},
    }
    manifest = provenance.computed_manifest(
        config, TOY_SOLVERS, {"platform": device.platform, "kind": device.device_kind}
    )
    results.save_npz(Path(folder) / "iterations.npz", **data)
    results.save_json(Path(folder) / TOY_MANIFEST, manifest)  # after the data it describes


def write_on_cpu(folder) -> None:
    """``write`` on the CPU, from a worker process (``jcps.paper.reproduce``'s): where JAX has
    not started yet, without starting an accelerator's backend at all."""
    from jax._src import xla_bridge

    if not xla_bridge.backends_are_initialized():
        jax.config.update("jax_platforms", "cpu")
    with jax.default_device(jax.devices("cpu")[0]):
        write(folder)


def arm_best_run(folder: Path) -> dict | None:
    """The arm run whose policy Fig. 4(a) shows learned: of each method's picked
    configuration (the selection protocol, as in Fig. 4(b)), the run with the
    lowest final test error; the lowest over the methods. None without runs.

    Returns:
        The configuration's row (method, update_every, grid values) with ``run``,
        ``final_test_error`` and its final policy's ``W`` [N, F].
    """
    manifest, runs = results.load_runs(folder)
    picks = [r for r in results.summarise(manifest, runs) if r["best"]]
    best = None
    for row, err, _, g in results.config_rows(manifest, runs):
        if not any(all(p[k] == v for k, v in row.items()) for p in picks):
            continue
        final = err[:, -1]
        i = int(np.nanargmin(final))
        if best is None or final[i] < best["final_test_error"]:
            W = runs[(row["method"], row["update_every"])]["W"][g, i]
            best = dict(row, run=i, final_test_error=float(final[i]), W=np.asarray(W))
    return best


def arm_learned_throws(folder: Path, targets: np.ndarray = ARM_TARGETS) -> dict[str, np.ndarray]:
    """The best arm run's throws at ``targets`` [K, 2], stacked ``throw_record``s.

    The policy mean W φ(s) with the run's own feature map on the normalised
    target, clipped to the action box as in the runner, then the whole 200 ms
    movement replayed in C MuJoCo.

    Raises:
        ValueError: for Nyström features (their landmarks are not stored) or a
            folder without runs.
    """
    from jcps.envs import arm

    manifest = results.load_json(Path(folder) / "manifest.json")
    f = manifest["config"]["features"]
    spec = features.FeatureSpec(
        f["name"], arm.CONTEXT_LOW.shape[0], f.get("n_components", 10), f.get("gamma", 10.0)
    )
    if spec.name == "nystroem":
        raise ValueError("arm: Nyström landmarks are not stored; no learned throw to replay")
    best = arm_best_run(folder)
    if best is None:
        raise ValueError(f"{folder}: no arm runs")
    W = best.pop("W").astype(np.float64)
    model = arm.load_model()
    records = []
    for s in np.asarray(targets, float):
        u = (s - arm.CONTEXT_LOW) / (arm.CONTEXT_HIGH - arm.CONTEXT_LOW)
        phi = np.asarray(features.apply(spec, None, jnp.asarray(u)), np.float64)
        w = np.clip(W @ phi, -arm.WEIGHT_LIMIT, arm.WEIGHT_LIMIT)
        records.append(arm.throw_record(w, model))
    out = {k: np.stack([r[k] for r in records]) for k in records[0]}
    return out | dict(target=np.asarray(targets, float), run=np.array(json.dumps(best)))


def write_arm_throws(folder: Path) -> Path | None:
    """Store ``arm_learned_throws`` as ``folder/arm_learned_throw.npz``; None (and
    a note on stderr) where there is nothing to replay."""
    import sys

    try:
        data = arm_learned_throws(folder)
    except (ValueError, FileNotFoundError) as err:
        print(f"Fig. 4(a): no learned throw: {err}", file=sys.stderr)
        return None
    path = Path(folder) / "arm_learned_throw.npz"
    results.save_npz(path, **data)
    return path


if __name__ == "__main__":  # python -m jcps.paper.illustrations FOLDER: Fig. 1's data only
    import sys

    if len(sys.argv) != 2:
        sys.exit("usage: python -m jcps.paper.illustrations FOLDER (e.g. results/paper/pubsve_toy)")
    write_on_cpu(sys.argv[1])
    print(f"{sys.argv[1]}: iterations.npz, {TOY_MANIFEST}")
