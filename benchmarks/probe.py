"""Does PUBSVE's Pallas SOR kernel compile and agree with the XLA loop on this GPU?

``python -m benchmarks.probe`` exits 0 if it does (to convergence; largest |Δλ| within 1e-3 of the
largest λ), 1 otherwise; ``benchmarks/device.sh`` then sets ``JCPS_PUBSVE_IMPL=xla``
so that a paper-scale run falls back to the loop instead of failing.
"""

from __future__ import annotations

import os
import sys
import time

import jax
import jax.numpy as jnp

N_RUNS = int(os.environ.get("PROBE_RUNS", 64))


def main() -> int:
    from jcps import pubsve

    key = jax.random.key(0)
    s = jax.random.uniform(key, (N_RUNS, 264, 2))
    r = -jnp.sum((s - 0.5) ** 2, -1) - 0.3 * jax.random.exponential(key, (N_RUNS, 264))
    mask = jax.random.uniform(jax.random.key(1), (N_RUNS, 264)) < 0.9

    def solve(impl):
        fn = jax.jit(
            jax.vmap(lambda s, r, m: pubsve.fit(s, r, m, 100.0, 3.3, 1.0, 1e-5, 2000, impl=impl))
        )
        t = time.perf_counter()
        model, info = jax.block_until_ready(fn(s, r, mask))
        return model.lam, info.sweeps, time.perf_counter() - t

    lam_x, k_x, t_x = solve("xla")
    try:
        lam_p, k_p, t_p = solve("pallas")
    except Exception as err:  # a lowering or Triton failure: report it, fall back
        print(f"probe: the Pallas SOR kernel failed on {jax.devices()[0]}: {err!r}"[:2000])
        return 1
    diff = float(jnp.max(jnp.abs(lam_p - lam_x)))
    scale = float(jnp.max(jnp.abs(lam_x)))
    ok = diff <= 1e-3 * max(scale, 1e-30)
    print(
        f"probe on {jax.devices()[0].device_kind}: Pallas SOR {'agrees' if ok else 'DISAGREES'}"
        f" with the XLA loop: largest |Δλ| {diff:.2e}, largest λ {scale:.2e}, sweeps "
        f"{int(k_p.max())} vs {int(k_x.max())}; first call (with compile) {t_p:.1f} s "
        f"vs {t_x:.1f} s"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
