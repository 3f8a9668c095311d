"""Which defaults learn a user's task without drift? ``python -m benchmarks.defaults_study``.

User-style tasks (none of them the paper's tuned experiments), each learned with every
setting at its default except the one studied: the policy fit's ridge λ. Per task,
method and ridge: the median over runs of the test error after each update, and the
drift statistic the issue asks about: the median error at the end against its
minimum over the run (a ratio near 1 means the curve kept improving or stayed at its
floor; a ratio well above 1 means it rose again).

Tasks:
- ``quadratic``: θ*(s) = [s, s²/2 − 1], s ∈ [−1, 1], reward −‖θ − θ*(s)‖² (the toy of
  the issue that found the drift);
- ``sine``: θ*(s) = [sin(2s), 0.5 cos(3s)], s ∈ [−1, 1] (not exactly representable by
  quadratic features: the floor is the features' bias);
- ``reaching``: examples/reaching (a two-link arm reaching targets in 2-D contexts);
- ``catapult``: the catapult with quadratic features (not the paper's Nyström ones),
  σ0 = 1.

Then richer features (cubic, Nyström) at the old and the new default ridge
(``FEATURE_CASES``), and C-REPS's KL bound ε on two of the tasks.

Writes results/bench/defaults_study.json and .png (with the commit and the machine).

``--candidates NAME ...`` measures candidate settings against the late rise instead
(``parse`` names them: ``base`` (today's defaults), ``vf:policy`` (the value baseline
on the policy's features alone, the default before), ``eps:0.5``, ``n:400/200``,
``cov:new``, ``A,B``), on ``--tasks`` (the study's and the held-out ones of
``heldout_tasks``), writing ``defaults_candidates.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jcps import envs
from jcps.core.features import FeatureSpec
from jcps.engine import runner, schema
from jcps.envs.base import Env
from jcps.experiment import provenance

RIDGES = (1e-4, 1e-6, 1e-8, 1e-10)
OUT = Path("results/bench")


def _grid(n: int, m: int) -> np.ndarray:
    axes = np.meshgrid(*([np.linspace(-1, 1, n)] * m), indexing="ij")
    return np.stack([a.ravel() for a in axes], axis=1)


def target_task(name: str, target, n_dims: int = 1, scale: float = 1.0, weights=None) -> Env:
    """Reward −scale · Σ_k w_k (θ_k − θ*_k(s))² on s ∈ [−1, 1]^n_dims (optimum 0; w = 1
    unless ``weights``)."""
    test = _grid(21 if n_dims == 1 else 7, n_dims)
    n = len(target(jnp.zeros(n_dims)))
    w = jnp.ones(n) if weights is None else jnp.asarray(weights)
    return Env(
        name=name,
        context_low=np.full(n_dims, -1.0),
        context_high=np.full(n_dims, 1.0),
        action_low=np.full(n, -5.0),
        action_high=np.full(n, 5.0),
        initial_mean=np.zeros(n),
        test_contexts=test,
        test_optimum=np.zeros(len(test)),
        reward_fn=lambda s, a: -scale * jnp.sum(w * (a - target(s)) ** 2),
    )


def tasks() -> dict[str, Env]:
    return {
        "quadratic": target_task("quadratic", lambda s: jnp.stack([s[0], s[0] ** 2 / 2 - 1])),
        "sine": target_task(
            "sine", lambda s: jnp.stack([jnp.sin(2 * s[0]), 0.5 * jnp.cos(3 * s[0])])
        ),
        "reaching": envs.make("examples.reaching.task:make_task"),
        "catapult": envs.make("catapult", n_test=21),
    }


def curves(
    env: Env,
    method: str,
    n_runs: int,
    n_updates: int,
    update_every: int,
    spec: FeatureSpec | None = None,
    name: str = "ridge",
    values=RIDGES,
):
    """Median test error per update [values, U+1] over ``n_runs`` seeds, with the
    traced hyperparameter ``name`` at each of ``values`` (vmapped) and every other
    setting at its default."""
    spec = spec or FeatureSpec("quadratic", env.n_context_dims)
    static = schema.make_static(
        spec, n_updates=n_updates, update_every=update_every, method=method, svr_max_samples=2000
    )
    run = runner.make_run(static, env)
    hyper = schema.make_hyper(**{name: jnp.asarray(values, jnp.float32)})
    group, field = schema.flat_hyper_names()[name]
    axes = jax.tree.map(lambda _: None, hyper)
    axes = axes._replace(**{group: getattr(axes, group)._replace(**{field: 0})})
    sweep = jax.jit(jax.vmap(jax.vmap(run, in_axes=(None, 0)), in_axes=(axes, None)))
    keys = jax.random.split(jax.random.key(0), n_runs)
    _, metrics = sweep(hyper, keys)
    return np.median(np.asarray(metrics.test_error), axis=1)


def _rows(values, med) -> dict:
    return {
        f"{v:g}": {
            "median_curve": curve.tolist(),
            "final": float(curve[-1]),
            "best": float(curve.min()),
            "final_over_best": float(curve[-1] / max(curve.min(), 1e-30)),
            "at_third": float(curve[len(curve) // 3]),
        }
        for v, curve in zip(values, med, strict=True)
    }


# (task, features) beyond the quadratic ones, at the old and the new default ridge
FEATURE_CASES = (
    ("sine", FeatureSpec("cubic", 1)),
    ("sine", FeatureSpec("nystroem", 1, n_components=10, gamma=10.0)),
    ("catapult", FeatureSpec("nystroem", 1, n_components=10, gamma=10.0)),
)
EPSILONS = (0.5, 1.0, 2.0)


def heldout_tasks() -> dict[str, Env]:
    """User-style tasks the defaults study does not contain."""
    return {
        # smooth, exactly representable by quadratic features, 2-D contexts
        "cross2d": target_task(
            "cross2d", lambda s: jnp.stack([s[0] * s[1], 0.5 * s[0] ** 2 - s[1]]), n_dims=2
        ),
        # feature-limited, reward scale 1e3
        "tanh1e3": target_task(
            "tanh1e3", lambda s: jnp.stack([jnp.tanh(3 * s[0]), 0.3 * s[0] ** 3]), scale=1e3
        ),
        # discontinuous optimum (a step)
        "step": target_task(
            "step", lambda s: jnp.stack([jnp.where(s[0] > 0.3, 1.0, -0.5), jnp.abs(s[0])])
        ),
        # added after value_features was chosen: 3-D contexts, a smooth optimum that is
        # no polynomial
        "gauss3d": target_task(
            "gauss3d",
            lambda s: jnp.stack(
                [jnp.exp(-jnp.sum(s**2)), s[0] * s[1] - s[2], jnp.sin(s[0] + s[2]), s[1] ** 2 / 2]
            ),
            n_dims=3,
        ),
        # added after value_features was chosen: five parameters, reward weights over two
        # decades (an ill-conditioned bowl)
        "aniso5": target_task(
            "aniso5",
            lambda s: jnp.stack(
                [s[0], jnp.cos(2 * s[0]), s[0] ** 3, 0.2 * jnp.sin(4 * s[0]), -(s[0] ** 2)]
            ),
            weights=[1.0, 10.0, 0.1, 3.0, 1.0],
        ),
    }


# Candidates measured in earlier batches of defaults_candidates.json that are no longer
# settings: their rows name the commit whose code ran them.
RETIRED = {
    "v": "the value baseline's features are the setting value_features now (vf:policy, "
    "vf:policy+nystroem); v:cubic, v:nys10 and v:nys20 ran at the commits their batches name",
    "floor": "the Σ floor was not adopted (docs/tuning.md); it ran at the commits its batches name",
}


def parse(name: str) -> tuple[dict, dict]:
    """A candidate's (static settings, traced values); ``a,b``: both."""
    if "," in name:
        parts = [parse(part) for part in name.split(",")]
        return tuple({k: v for p in parts for k, v in p[i].items()} for i in range(2))
    kind, _, arg = name.partition(":")
    if kind == "base":  # every setting at today's default
        return {}, {}
    if kind == "vf":
        return {"value_features": arg}, {}
    if kind == "eps":
        return {}, {"epsilon": float(arg)}
    if kind == "n":
        n, u = arg.split("/")
        return {"n_samples_per_update": int(n), "update_every": int(u)}, {}
    if kind == "cov":
        return {"covariance_mean": arg}, {}
    if kind in RETIRED:
        raise ValueError(f"candidate {name!r}: {RETIRED[kind]}")
    raise ValueError(f"unknown candidate {name!r}")


def candidate_curve(env: Env, method: str, name: str, n_runs: int, episodes: int, base_every: int):
    """Median test error per update over ``n_runs`` seeds for one candidate."""
    settings, values = parse(name)
    every = settings.pop("update_every", base_every)
    spec = FeatureSpec("quadratic", env.n_context_dims)
    static = schema.make_static(spec, n_updates=episodes // every, update_every=every,
                                method=method, svr_max_samples=2000, **settings)  # fmt: skip
    hyper = schema.make_hyper(**values)
    run = runner.make_run(static, env)
    sweep = jax.jit(jax.vmap(run, in_axes=(None, 0)))
    _, metrics = sweep(hyper, jax.random.split(jax.random.key(0), n_runs))
    err = np.asarray(metrics.test_error)
    return np.median(err, axis=0), every


def run_candidates(args) -> int:
    """``--candidates``: per (task, method, candidate) best → final of the median test
    error over ``--runs`` seeds and ``--updates`` · ``--update-every`` episodes."""
    all_tasks = tasks() | heldout_tasks()
    rows, episodes = [], args.updates * args.update_every
    for task, method, name in itertools.product(args.tasks, args.methods, args.candidates):
        t0 = time.perf_counter()
        med, every = candidate_curve(all_tasks[task], method, name, args.runs, episodes,
                                     args.update_every)  # fmt: skip
        best, final = float(med.min()), float(med[-1])
        row = dict(
            task=task,
            method=method,
            candidate=name,
            update_every=every,
            best=best,
            final=final,
            ratio=final / max(best, 1e-30),
            median_curve=med.tolist(),
        )
        rows.append(row)
        took = time.perf_counter() - t0
        print(f"{task:10s} {method:7s} {name:12s} best {row['best']:.3g} → final "
              f"{row['final']:.3g} (x{row['ratio']:.2f}) [{took:.0f} s]", flush=True)  # fmt: skip
    out = {"runs": args.runs, "episodes": episodes, "rows": rows, "provenance": _provenance()}
    return _write(out, Path(args.out), "defaults_candidates", _candidates_figure)


def _write(out: dict, folder: Path, stem: str, figure) -> int:
    """``folder/stem.json`` and the figure ``folder/stem.png`` drawn from it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{stem}.json").write_text(json.dumps(out, indent=1) + "\n")
    figure(out, folder / f"{stem}.png")
    print(f"wrote {folder / stem}.json and {stem}.png")
    return 0


def _candidates_figure(out: dict, path: Path) -> None:
    """Median test error per update, one panel per task (columns) and method (rows), one
    line per candidate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = out["rows"]
    names = list(dict.fromkeys(r["task"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    size = (2.4 * len(names), 2.2 * len(methods))
    fig, axes = plt.subplots(len(methods), len(names), figsize=size, squeeze=False)
    for r in rows:
        ax = axes[methods.index(r["method"]), names.index(r["task"])]
        episodes = np.arange(len(r["median_curve"])) * r["update_every"]
        label = {"base": "defaults", "vf:policy": "value_features = policy"}.get(r["candidate"])
        ax.semilogy(episodes, r["median_curve"], label=label or r["candidate"], lw=1.1)
        ax.set_title(f"{r['task']}, {r['method']}", fontsize=8)
        ax.tick_params(which="both", labelsize=6)
    for ax in axes[-1]:
        ax.set_xlabel("episodes", fontsize=7)
    axes[0, 0].set_ylabel("median test error", fontsize=7)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(f"candidate defaults: median over {out['runs']} runs", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def _provenance() -> dict:
    return {
        "git": provenance.git_provenance(),
        "cpu": provenance.host_cpu(),
        "versions": provenance.package_versions(),
        "device": str(jax.devices()[0].device_kind),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.defaults_study")
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--updates", type=int, default=60)
    parser.add_argument("--update-every", type=int, default=100)
    parser.add_argument("--methods", nargs="*", default=["creps", "acreps"])
    parser.add_argument("--out", default=str(OUT))
    parser.add_argument("--candidates", nargs="*", help="compare these candidates instead")
    parser.add_argument("--tasks", nargs="*", default=["sine", "catapult", "quadratic"])
    args = parser.parse_args(argv)
    if args.candidates:
        return run_candidates(args)
    out = {"ridges": list(RIDGES), "runs": args.runs, "updates": args.updates,
           "update_every": args.update_every, "tasks": {}}  # fmt: skip
    all_tasks = tasks()
    for name, env in all_tasks.items():
        for method in args.methods:
            t0 = time.perf_counter()
            rows = _rows(RIDGES, curves(env, method, args.runs, args.updates, args.update_every))
            out["tasks"].setdefault(name, {})[method] = rows
            _print(f"{name} {method}", "λ", rows, t0)
    out["features"] = {}
    for name, spec in FEATURE_CASES:
        for method in args.methods:
            t0 = time.perf_counter()
            values = (1e-4, 1e-10)
            med = curves(all_tasks[name], method, args.runs, args.updates, args.update_every, spec,
                         values=values)  # fmt: skip
            key = f"{name} {spec.name} {method}"
            out["features"][key] = _rows(values, med)
            _print(key, "λ", out["features"][key], t0)
    out["epsilon"] = {}
    for name in ("sine", "reaching"):
        t0 = time.perf_counter()
        med = curves(all_tasks[name], "creps", args.runs, args.updates, args.update_every,
                     name="epsilon", values=EPSILONS)  # fmt: skip
        out["epsilon"][f"{name} creps"] = _rows(EPSILONS, med)
        _print(f"{name} creps", "ε", out["epsilon"][f"{name} creps"], t0)
    out["provenance"] = _provenance()
    return _write(out, Path(args.out), "defaults_study", _figure)


def _print(what: str, symbol: str, rows: dict, t0: float) -> None:
    line = ", ".join(
        f"{symbol}={k}: final {v['final']:.3g} (x{v['final_over_best']:.2f} its best)"
        for k, v in rows.items()
    )
    print(f"{what:28s} [{time.perf_counter() - t0:5.1f} s] {line}", flush=True)


def _figure(out: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(out["tasks"])
    methods = list(next(iter(out["tasks"].values())))
    size = (3.2 * len(names), 2.6 * len(methods))
    fig, axes = plt.subplots(len(methods), len(names), figsize=size, squeeze=False, sharex=True)
    episodes = np.arange(out["updates"] + 1) * out["update_every"]
    for j, name in enumerate(names):
        for i, method in enumerate(methods):
            ax = axes[i, j]
            for ridge, row in out["tasks"][name][method].items():
                ax.semilogy(episodes, row["median_curve"], label=f"ridge {ridge}", lw=1.2)
            ax.set_title(f"{name}, {method}", fontsize=9)
            ax.set_xlabel("episodes", fontsize=8)
    axes[0, 0].set_ylabel("median test error", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(
        f"defaults study: {out['runs']} runs, every other setting at its default", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
