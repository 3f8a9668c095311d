"""Does PUBSVE's Pallas SOR kernel compile and agree with the XLA loop on this GPU?

``python -m benchmarks.probe`` fits the same 64 problems (264 samples, 50 sweeps, as
in an aC-REPS update) both ways and compares the fitted V̂ on 100 test contexts each:
it exits 0 if they agree to 1e-3 of the rewards' range, 1 otherwise (or if the kernel
fails to compile); ``benchmarks/device.sh`` then passes ``--pubsve-impl xla`` to the
later sweeps, so that a paper-scale run falls back to the loop instead of failing (and
the manifests and hashes say so).

V̂, not λ, is compared: on 264 points in 2-D the kernel matrix is so ill-conditioned
that float32 λ drift along near-null directions. Run to 2000 sweeps, λ of the two
implementations differed by up to 3 % (CPU) and 4 % (H100) where a run did not
converge, while V̂ differed by 3e-4 of the reward range (CPU).
"""

from __future__ import annotations

import os
import sys
import time

import jax
import jax.numpy as jnp

N_RUNS = int(os.environ.get("PROBE_RUNS", 64))


def main() -> int:
    from jcps.core import pubsve

    key = jax.random.key(0)
    s = jax.random.uniform(key, (N_RUNS, 264, 2))
    r = -jnp.sum((s - 0.5) ** 2, -1) - 0.3 * jax.random.exponential(key, (N_RUNS, 264))
    mask = jax.random.uniform(jax.random.key(1), (N_RUNS, 264)) < 0.9
    test = jax.random.uniform(jax.random.key(2), (N_RUNS, 100, 2))

    def solve(impl):
        def one(s, r, m, x):
            model, info = pubsve.fit(s, r, m, 100.0, 3.3, 1.0, 1e-4, 50, impl=impl)
            return pubsve.predict(model, x), info.sweeps

        t = time.perf_counter()
        v, k = jax.block_until_ready(jax.jit(jax.vmap(one))(s, r, mask, test))
        return v, k, time.perf_counter() - t

    v_x, k_x, t_x = solve("xla")
    try:
        v_p, k_p, t_p = solve("pallas")
    except Exception as err:  # a lowering or Triton failure: report it, fall back
        print(f"probe: the Pallas SOR kernel failed on {jax.devices()[0]}: {err!r}"[:2000])
        return 1
    diff = float(jnp.max(jnp.abs(v_p - v_x)))
    scale = float(jnp.max(r) - jnp.min(r))
    ok = diff <= 1e-3 * scale
    print(
        f"probe on {jax.devices()[0].device_kind}: Pallas SOR {'agrees' if ok else 'DISAGREES'}"
        f" with the XLA loop: largest |ΔV̂| {diff:.2e} (reward range {scale:.2e}), sweeps "
        f"{int(k_p.max())} vs {int(k_x.max())}; first call (with compile) {t_p:.1f} s "
        f"vs {t_x:.1f} s"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
