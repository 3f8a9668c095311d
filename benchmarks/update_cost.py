"""Where one policy update's time goes: ``python -m benchmarks.update_cost [--out F]``.

Times the linear algebra and the C-REPS dual of one update, each vmapped over
``--runs`` runs (float32, 200 training samples, F context features), on the default
device, and the whole runner per update (update every 50: the catapult's and the
Rastrigin's C-REPS, the catapult's aC-REPS), each with both of C-REPS's basis routes
(``creps.thin_svd`` and the tall SVD it replaced on accelerators). On a GPU a
paper-scale update is latency, not arithmetic: these rows say which step costs it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.run import add_pubsve_impl_flag, provenance, pubsve_impl, set_pubsve_impl


def _time(fn, *args, repeat: int = 5) -> float:
    compiled = jax.jit(fn).lower(*args).compile()
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def kernels(n_runs: int, n: int = 200, feature_dims=(3, 11)) -> dict:
    from jcps.core import reps_dual as creps
    from jcps.core.kernels import full_precision

    out = {}
    key = jax.random.key(0)
    for F in feature_dims:
        k1, k2 = jax.random.split(jax.random.fold_in(key, F))
        phi = jax.random.uniform(k1, (n_runs, n, F))
        R = -(jnp.sum(phi, -1) ** 2) + 0.1 * jax.random.normal(k2, (n_runs, n))
        mask = jnp.ones((n_runs, n), bool)
        H = jnp.einsum("bnf,bng->bfg", phi, phi)[:, :F, :F] + jnp.eye(F)
        small = phi[:, :F, :F]
        row = {
            "svd": _time(jax.vmap(creps.direct_svd), phi),
            "householder_svd": _time(jax.vmap(full_precision(creps.householder_svd)), phi),
            "svd_small": _time(jax.vmap(creps.direct_svd), small),
            "qr": _time(jax.vmap(lambda p: jnp.linalg.qr(p)), phi),
            "eigh": _time(jax.vmap(jnp.linalg.eigh), H),
            "cholesky": _time(jax.vmap(jnp.linalg.cholesky), H),
        }
        for route, thin_svd in _routes().items():
            with _basis(thin_svd):
                for iters in (1, 20):
                    solve = jax.vmap(
                        lambda R, p, m, it=iters: creps.solve_dual(R, p, m, 1.0, n_iter=it)
                    )
                    row[f"solve_dual_{iters}{route}"] = _time(solve, R, phi, mask)
        out[f"F={F}"] = row
    return out


def _routes() -> dict:
    """The C-REPS basis routes compared: jcps's (``creps.thin_svd``), and the SVD of
    the tall matrix (what jcps used on every platform before; cuSOLVER on a GPU)."""
    from jcps.core import reps_dual as creps

    return {"": creps.thin_svd, " (tall svd)": creps.direct_svd}


@contextlib.contextmanager
def _basis(thin_svd):
    from jcps.core import reps_dual as creps

    saved, creps.thin_svd = creps.thin_svd, thin_svd
    jax.clear_caches()  # solve_dual is jitted: its cached trace has the old route
    try:
        yield
    finally:
        creps.thin_svd = saved
        jax.clear_caches()


def runner_per_update(n_runs: int, env_name: str, method: str, n_updates: int = 40) -> dict:
    from benchmarks.run import bench_jcps

    ue = 50
    r = bench_jcps(n_runs, n_updates * ue, ue, method, env_name)
    return {"per_update_s": r["seconds"] / n_updates, "compile_s": r["compile_s"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.update_cost")
    parser.add_argument("--runs", type=int, default=250)
    parser.add_argument("--out", default=None)
    add_pubsve_impl_flag(parser)
    args = parser.parse_args(argv)
    set_pubsve_impl(args)
    device = jax.devices()[0]
    out = {
        "device": device.device_kind,
        "platform": device.platform,
        "runs": args.runs,
        "pubsve_impl": pubsve_impl(),  # of the aC-REPS runner row
        **provenance(),  # the commit, host, processor and versions
    }

    def save():  # after every row: a device call cut short keeps what it measured
        if args.out:
            with open(args.out, "w") as f:
                f.write(json.dumps(out, indent=1))

    out["runner"] = {}

    def runners(*cases):
        for env, method in cases:
            for route, thin_svd in _routes().items():
                with _basis(thin_svd):
                    row = runner_per_update(args.runs, env, method)
                out["runner"][f"{env}/{method}{route}"] = row
                print(f"{env}/{method}{route}: {json.dumps(row)}", flush=True)
                save()

    runners(("catapult", "creps"))  # the most telling row first
    out["kernels"] = kernels(args.runs)
    print(json.dumps(out["kernels"]), flush=True)
    save()
    runners(("rastrigin", "creps"), ("catapult", "acreps"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
