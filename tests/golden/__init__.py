"""Golden outputs of the solvers, stored per version label (tests/test_golden_solvers.py).

Each case runs one solver on fixed small inputs, in float32 (the experiments'
dtype), the way a run calls it (its settings at their defaults): the C-REPS dual,
PUBSVE's V̂ over two incremental fits, the SVR on Nyström landmarks, aC-REPS's
training-set draw and D-UCB over 40 rounds. ``tests/golden/<case>_v<version>.json``
holds the inputs, the outputs and, for the tolerance, how far the float32 outputs
lie from the same computation in float64 (``python -m tests.golden`` writes the
files of versions that have none; ``--overwrite CASE`` replaces one on purpose).

Inputs are stored, not regenerated: a new NumPy cannot change them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

FOLDER = Path(__file__).resolve().parent
# Every float output array x is compared with its golden value g as
#   max |x − g| <= max(FLOOR, FACTOR * gap) * max |g|,
# gap = max |g − g64| / max |g64|, g64 the same computation in float64 (stored with the
# golden data): how far float32 rounding moves that output. Another CPU's float32
# rounding (other vector widths, FMA contraction, reduction order) moves it by about
# as much again, so twice the gap at most in the typical case; FACTOR = 10 leaves a
# margin of 5, and FLOOR (84 float32 ulps) covers outputs whose gap happens to be ~0.
# Integer and boolean outputs (sweeps, support vectors kept, drawn indices, arms)
# compare exactly: their decisions are far from ties on these inputs (tests/golden's
# docstring in docs/architecture.md, "Solver digests and golden outputs").
FACTOR = 10.0
FLOOR = 1e-5


def _creps_inputs(rng) -> dict:
    s = rng.uniform(-1, 1, 40)
    R = -((s - 0.3) ** 2) + 0.05 * rng.standard_normal(40)
    mask = np.ones(40, bool)
    mask[[5, 17]] = False  # masked samples: their weights must stay 0
    return {"s": s, "R": R, "mask": mask, "epsilon": 0.5}


def _creps(x, dtype) -> dict:
    import jax
    import jax.numpy as jnp

    from jcps.core import reps_dual

    settings = reps_dual.CrepsSettings(eta_floor="absolute")  # the paper's experiments'

    @jax.jit
    def run(s, R, mask, epsilon):
        phi = jnp.stack([jnp.ones_like(s), s, s**2], -1)  # quadratic features of a 1-D context
        sol, info = reps_dual.solve_dual(
            R,
            phi,
            mask,
            epsilon,
            reps_dual.CrepsHyper().eta_min,
            settings.dual_iters,
            settings.eta_floor,
        )
        return {
            "eta": sol.eta,
            "nu": sol.nu,
            "d": sol.d,
            "kl": info.kl,
            "dual_value": info.dual_value,
        }  # not n_iter: its stop is at rounding level

    return run(
        _arr(x["s"], dtype), _arr(x["R"], dtype), jnp.asarray(x["mask"]), _arr(x["epsilon"], dtype)
    )


def _pubsve_inputs(rng) -> dict:
    # rewards close below a boundary; a narrow kernel (γ = 50, 15 times the rule's):
    # many support vectors, and the sweep budget binds
    s = rng.uniform(0, 1, (2, 40))  # two incremental fits of 40 new samples each
    r = 1.0 + 0.5 * np.sin(2 * np.pi * s) - rng.uniform(0, 0.2, (2, 40))
    return {"s": s, "r": r, "gamma": 50.0, "grid": np.linspace(0, 1, 11)}


def _pubsve(x, dtype) -> dict:
    import jax
    import jax.numpy as jnp

    from jcps.core import pubsve

    st, hy = pubsve.PubsveSettings(), pubsve.PubsveHyper()

    def step(model, new):  # one incremental fit (a scan: the solver compiles once)
        s_new, r_new = new[0][:, None], new[1]
        ok = jnp.ones(r_new.shape[0], bool)
        carried = model.mask & (model.lam > 0)
        rule = pubsve.kernel_width(
            jnp.concatenate([model.s, s_new]), jnp.concatenate([carried, ok])
        )
        # the XLA loop itself (the native kernel gives it bit for bit, and costs a build)
        model, info = pubsve._incremental_fit(
            model,
            s_new,
            r_new,
            ok,
            hy.H,
            gamma,
            hy.omega,
            st.tol,
            st.max_sweeps,
            impl="xla",
            active_sweeps=st.active_sweeps,
            active_size=st.active_size,
        )
        return model, {
            "V_train": pubsve.predict(model, s_new),
            "lam": model.lam,
            "kept": model.mask,
            "rule_gamma": rule,
            "sweeps": info.sweeps,
            "n_sv": info.n_sv,
            "V_grid": pubsve.predict(model, grid[:, None]),
        }

    grid, gamma = _arr(x["grid"], dtype), _arr(x["gamma"], dtype)
    run = jax.jit(
        lambda s, r: jax.lax.scan(step, pubsve.empty(st.capacity, 1, hy.H, dtype=dtype), (s, r))[1]
    )
    return run(_arr(x["s"], dtype), _arr(x["r"], dtype))


def _svr_inputs(rng) -> dict:
    s = rng.uniform(0, 1, 60)
    y = np.cos(3 * s) + 0.1 * rng.standard_normal(60)
    return {"s": s, "y": y, "gamma": 10.0, "grid": np.linspace(0, 1, 11)}


def _svr(x, dtype) -> dict:
    import jax
    import jax.numpy as jnp

    from jcps.core import kernels, svr

    st, hy = svr.SvrSettings(), svr.SvrHyper()

    @jax.jit
    def run(s, y, gamma, grid):
        marks = kernels.box_grid(svr.default_landmarks(1), 1, y.dtype)  # as aC-REPS's
        mask = jnp.ones(y.shape[0], bool)
        model, info = svr.fit(s[:, None], y, mask, gamma, hy.C, hy.epsilon, st.iters, None, marks)
        return {
            "level_grid": svr.predict(model, grid[:, None]),
            "w": model.w,
            "b": model.b,
            "beta": model.beta,
            "kkt_violation": info.kkt_violation,
        }

    return run(
        _arr(x["s"], dtype), _arr(x["y"], dtype), _arr(x["gamma"], dtype), _arr(x["grid"], dtype)
    )


def _training_set_inputs(rng) -> dict:
    r = rng.uniform(-2, 0, 60)
    level = r + rng.uniform(-0.5, 0.5, 60)
    upper = np.maximum(r, level) + rng.uniform(0.01, 0.5, 60)
    mask = np.ones(60, bool)
    mask[50:] = False  # history rows not filled yet
    return {"r": r, "upper": upper, "level": level, "mask": mask, "tau": 10.0, "seed": 3}


def _training_set(x, dtype) -> dict:
    import jax
    import jax.numpy as jnp

    from jcps.core import training_set

    @jax.jit
    def run(key, r, upper, level, mask, tau):
        r_bar = training_set.normalised_rewards(r, upper, level, mask)
        idx, ok = training_set.select(key, r_bar, mask, tau, 20)
        slots, changed = training_set.reservoir(key, jnp.full(8, -1, jnp.int32), 30, 10)
        return {"r_bar": r_bar, "idx": idx, "ok": ok, "reservoir": slots, "changed": changed}

    return run(
        jax.random.key(int(x["seed"])),
        _arr(x["r"], dtype),
        _arr(x["upper"], dtype),
        _arr(x["level"], dtype),
        jnp.asarray(x["mask"]),
        _arr(x["tau"], dtype),
    )


def _ducb_inputs(rng) -> dict:
    return {"rho": rng.exponential(0.05, (40, 5)) * (rng.uniform(size=(40, 5)) < 0.4)}


def _ducb(x, dtype) -> dict:
    import jax

    from jcps.core import bandit

    hy = bandit.DUCB()

    @jax.jit
    def run(rho):  # rho[t, arm]: the intrinsic reward arm would earn in round t
        def step(state, rho_t):
            arm = bandit.select(state, hy)
            return bandit.update(state, arm, rho_t[arm], hy), (arm, bandit.ucb(state, hy))

        state, (arms, ucb) = jax.lax.scan(step, bandit.init(rho.shape[1], rho.dtype), rho)
        return {"arms": arms, "ucb_last": ucb[-1], "N": state.N, "S": state.S}

    return run(_arr(x["rho"], dtype))


def _arr(v, dtype):
    import jax.numpy as jnp

    return jnp.asarray(np.asarray(v, np.float64), dtype)


# case: (the component whose version labels it, inputs from a seeded generator, compute)
CASES = {
    "creps_dual": ("jcps.core.reps_dual", _creps_inputs, _creps),
    "pubsve": ("jcps.core.pubsve", _pubsve_inputs, _pubsve),
    "svr": ("jcps.core.svr", _svr_inputs, _svr),
    "training_set": ("jcps.core.training_set", _training_set_inputs, _training_set),
    "ducb": ("jcps.core.bandit", _ducb_inputs, _ducb),
}


def version(case: str) -> int | None:
    """The version label of the case's component in the code here (None: unversioned)."""
    from jcps.experiment import solver_code

    return solver_code.current(CASES[case][0])["version"]


def path(case: str, label: int | None) -> Path:
    return FOLDER / f"{case}_v{'unversioned' if label is None else label}.json"


def compute(case: str, inputs: dict, dtype: str = "float32") -> dict[str, np.ndarray]:
    """The case's outputs as NumPy arrays (float32 by default: the experiments' dtype)."""
    import jax
    import jax.numpy as jnp

    out = CASES[case][2](inputs, jnp.dtype(dtype))
    return {k: np.asarray(v) for k, v in jax.device_get(out).items()}


def load(case: str, label: int | None) -> dict | None:
    """The stored golden record of ``case`` at version ``label``, its arrays as NumPy."""
    f = path(case, label)
    if not f.exists():
        return None
    rec = json.loads(f.read_text())
    rec["inputs"] = {k: _decode(v) for k, v in rec["inputs"].items()}
    rec["outputs"] = {k: _decode(v) for k, v in rec["outputs"].items()}
    return rec


def _encode(a) -> dict:
    a = np.asarray(a)
    return {"dtype": str(a.dtype), "shape": list(a.shape), "values": a.ravel().tolist()}


def _decode(d: dict) -> np.ndarray:
    return np.asarray(d["values"], d["dtype"]).reshape(d["shape"])


def tolerance(gap: float) -> float:
    """The relative tolerance of an output whose float32 value lies ``gap`` (relative)
    from its float64 value."""
    return max(FLOOR, FACTOR * gap)


def compare(outputs: dict, golden: dict, gaps: dict) -> list[str]:
    """Every output that differs from its golden value beyond its tolerance, in words."""
    bad = []
    for name, g in golden.items():
        x = outputs.get(name)
        if x is None or np.shape(x) != g.shape:
            bad.append(f"{name}: shape {None if x is None else np.shape(x)}, golden {g.shape}")
        elif g.dtype.kind in "biu":
            if not np.array_equal(x, g):
                bad.append(f"{name}: {x.ravel()[:8].tolist()} != golden {g.ravel()[:8].tolist()}")
        else:
            err = float(np.max(np.abs(x.astype(np.float64) - g), initial=0.0))
            scale = max(float(np.max(np.abs(g), initial=0.0)), 1e-30)
            rtol = tolerance(gaps[name])
            if not err <= rtol * scale:  # NaN fails too
                bad.append(f"{name}: max |Δ| = {err:.3g} > {rtol:.2g} × {scale:.3g}")
    return bad


def check(case: str, outputs: dict, rec: dict, label: int | None) -> str | None:
    """None where ``outputs`` match the golden record ``rec`` of ``case`` at version
    ``label``; else what to do about it (bump the version) and what differs."""
    bad = compare(outputs, rec["outputs"], rec["float64_gap"])
    if not bad:
        return None
    module = CASES[case][0]
    if label is not None:
        hint = (
            f"{module} changed its outputs under the same version label {label}: bump its "
            "VERSION (then `python -m tests.golden` stores the new version's outputs), or "
            "undo the change"
        )
    else:
        hint = (
            f"{module} changed its outputs and has no version label, so results before "
            "and after share their configuration hashes: give it a VERSION (declared "
            f"through its PARAMS), or for an intended change `python -m tests.golden "
            f"--overwrite {case}`"
        )
    return hint + ":\n  " + "\n  ".join(bad)
