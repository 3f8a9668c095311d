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
"""

from __future__ import annotations

import argparse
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


def target_task(name: str, target) -> Env:
    """A task whose reward is −‖θ − θ*(s)‖² on s ∈ [−1, 1] (the optimum is 0)."""
    test = np.linspace(-1, 1, 21)[:, None]
    n = len(target(jnp.zeros(1)))
    return Env(
        name=name,
        context_low=np.array([-1.0]),
        context_high=np.array([1.0]),
        action_low=np.full(n, -5.0),
        action_high=np.full(n, 5.0),
        initial_mean=np.zeros(n),
        test_contexts=test,
        test_optimum=np.zeros(len(test)),
        reward_fn=lambda s, a: -jnp.sum((a - target(s)) ** 2),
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.defaults_study")
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--updates", type=int, default=60)
    parser.add_argument("--update-every", type=int, default=100)
    parser.add_argument("--methods", nargs="*", default=["creps", "acreps"])
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args(argv)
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
    out["provenance"] = {
        "git": provenance.git_provenance(),
        "cpu": provenance.host_cpu(),
        "versions": provenance.package_versions(),
        "device": str(jax.devices()[0].device_kind),
    }
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "defaults_study.json").write_text(json.dumps(out, indent=1) + "\n")
    _figure(out, folder / "defaults_study.png")
    print(f"wrote {folder / 'defaults_study.json'} and defaults_study.png")
    return 0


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
