"""PUBSVE's projected SOR as one Pallas (Triton) kernel: every sweep in one launch.

The SOR sweep is sequential: coordinate i needs the λ that coordinate i − 1 just
wrote. In XLA each coordinate step is at least one kernel launch, so on a GPU the
13,200 dependent steps of one update (264 samples × 50 sweeps) cost ~7 µs each
whatever the batch (docs/decisions.md, "GPU costs"). Here one program per
problem (one run, under ``vmap`` one grid cell per run) keeps λ and Qλ in
registers for the whole solve and reads one row of Q per step; the only
synchronisation left is inside one warp.

The arithmetic is that of the XLA loop's coordinate step (``sor_xla._step``),
rearranged:

    λ_i ← max(0, λ_i − w_i (Qλ)_i + v_i),   w = ω / Q_ii,   v = ω r_i / Q_ii,

with w = v = 0 on masked rows (whose λ is 0 and stays 0). Off a GPU the kernel
runs in Pallas's interpreter, which is how the tests check it against the XLA
loop on a CPU.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp


def _next_pow2(n: int) -> int:
    return 1 << max(0, (n - 1).bit_length())


# Rows of Q in flight: the row for step i + AHEAD is requested at step i, so a load's
# latency overlaps the steps before it (the rows do not depend on λ).
AHEAD = 2


def _kernel(
    q_ref,
    w_ref,
    v_ref,
    lam0_ref,
    qlam0_ref,
    par_ref,
    lam_ref,
    info_ref,
    *,
    n,
    max_sweeps,
    active_sweeps,
    active_size,
):
    """One problem's whole solve (one grid cell): λ into ``lam_ref``, the full sweeps
    used and the last one's largest |Δλ_i| into ``info_ref``."""
    width = lam0_ref.shape[0]
    iota = jax.lax.broadcasted_iota(jnp.int32, (width,), 0)
    in_row = iota < n
    w, v = w_ref[...], v_ref[...]
    tol = par_ref[0]
    dtype = w.dtype
    solve = _Solve(q_ref, w, v, tol, iota, in_row, n, width, max_sweeps, active_sweeps, active_size)
    init = (lam0_ref[...], qlam0_ref[...], jnp.asarray(jnp.inf, dtype), jnp.zeros((), jnp.int32))
    lam, _, change, k = jax.lax.while_loop(solve.not_done, solve.round_, init)
    lam_ref[...] = lam
    info_ref[0] = k.astype(dtype)
    info_ref[1] = change


@dataclasses.dataclass(frozen=True, eq=False)
class _Solve:
    """The kernel's loops for one problem: λ and Qλ as ``width``-vectors (the first n
    entries live), Q read a row per coordinate step; the carries are
    (λ, Qλ, the last sweep's largest |Δλ_i|, sweeps done)."""

    q_ref: Any
    w: Any  # [width] ω/Q_ii (0 where masked or padding)
    v: Any  # [width] ω r_i/Q_ii
    tol: Any  # the stopping threshold (a traced scalar)
    iota: Any  # [width] 0, 1, …
    in_row: Any  # [width] iota < n
    n: int
    width: int
    max_sweeps: int
    active_sweeps: int
    active_size: int

    @property
    def dtype(self):
        return self.w.dtype

    def row(self, i):
        """Row i of the flattened Q: n values, read as a power-of-2 vector."""
        from jax.experimental import pallas as pl
        from jax.experimental.pallas import triton as plgpu

        i = jnp.minimum(i, self.n - 1)
        return plgpu.load(self.q_ref.at[pl.ds(i * self.n, self.width)], mask=self.in_row, other=0.0)

    def step(self, i, q_row, lam, qlam, change):
        """The projected coordinate step on λ_i, with Qλ kept up to date."""
        here = self.iota == i.astype(jnp.int32)
        lam_i = jnp.sum(jnp.where(here, lam, 0.0))
        u_i = jnp.sum(jnp.where(here, lam - self.w * qlam + self.v, 0.0))
        delta = jnp.maximum(u_i, 0.0) - lam_i
        lam = jnp.where(here, lam_i + delta, lam)
        return lam, qlam + delta * q_row, jnp.maximum(change, jnp.abs(delta))

    def coordinate(self, i, carry):
        """Step i of a full sweep, with the rows of the next AHEAD steps in flight."""
        lam, qlam, rows, change = carry
        rows = (*rows, self.row(i + AHEAD))
        lam, qlam, change = self.step(i, rows[0], lam, qlam, change)
        return lam, qlam, rows[1:], change

    def full_sweep(self, lam, qlam):
        rows = tuple(self.row(j) for j in range(AHEAD))
        lam, qlam, _, change = jax.lax.fori_loop(
            0, self.n, self.coordinate, (lam, qlam, rows, jnp.zeros((), self.dtype))
        )
        return lam, qlam, change

    def collect(self, i, carry, lam):
        """Appends i to the list of support vectors where λ_i > 0 and there is room."""
        idx, count = carry
        take = (jnp.sum(jnp.where(self.iota == i, lam, 0.0)) > 0) & (count < self.active_size)
        idx = jnp.where((self.iota == count) & take, jnp.asarray(i, jnp.int32), idx)
        return idx, count + take.astype(jnp.int32)

    def active_step(self, j, carry, idx):
        """Step j of an active sweep: on the j-th listed support vector."""
        lam, qlam, change = carry
        i = jnp.sum(jnp.where(self.iota == j.astype(jnp.int32), idx, 0))
        return self.step(i, self.row(i), lam, qlam, change)

    def active_sweep(self, carry, idx, count):
        lam, qlam, _, k = carry
        lam, qlam, change = jax.lax.fori_loop(
            0,
            count,
            functools.partial(self.active_step, idx=idx),
            (lam, qlam, jnp.zeros((), self.dtype)),
        )
        return lam, qlam, change, k + 1

    def more_active(self, carry):
        _, _, change, k = carry
        return (k < self.active_sweeps) & (change > self.tol)

    def active_sweeps_of(self, lam, qlam):
        """The sweeps over the first ``active_size`` support vectors by index: (λ, Qλ)."""
        idx, count = jax.lax.fori_loop(
            0,
            self.n,
            functools.partial(self.collect, lam=lam),
            (jnp.zeros((self.width,), jnp.int32), jnp.zeros((), jnp.int32)),
        )
        init = (lam, qlam, jnp.asarray(jnp.inf, self.dtype), jnp.zeros((), jnp.int32))
        sweep = functools.partial(self.active_sweep, idx=idx, count=count)
        lam, qlam, _, _ = jax.lax.while_loop(self.more_active, sweep, init)
        return lam, qlam

    def round_(self, carry):
        """The active sweeps (where there are any), then a full sweep."""
        lam, qlam, _, k = carry
        if self.active_sweeps > 0:
            lam, qlam = self.active_sweeps_of(lam, qlam)
        lam, qlam, change = self.full_sweep(lam, qlam)
        return lam, qlam, change, k + 1

    def not_done(self, carry):
        _, _, change, k = carry
        return (k < self.max_sweeps) & (change > self.tol)


def sor(
    Q,
    w,
    v,
    lam0,
    tol_abs,
    max_sweeps: int,
    active_sweeps: int = 0,
    active_size: int = 1,
    interpret: bool | None = None,
):
    """Projected SOR sweeps until the largest |Δλ_i| of a sweep is ≤ ``tol_abs``, each
    full sweep preceded by at most ``active_sweeps`` sweeps over the first
    ``active_size`` support vectors (``jcps.core.pubsve``'s module docstring).

    Args:
        Q: [n, n] symmetric, zero on masked rows and columns.
        w, v: [n] the step's scale ω/Q_ii and offset ω r_i/Q_ii (0 where masked).
        lam0: [n] the start (0 where masked); tol_abs: the stopping threshold.
        max_sweeps: the budget of full sweeps.
        active_sweeps, active_size: the sweeps over the support vectors (static).
        interpret: run in Pallas's interpreter (default: when not on a GPU).

    Returns:
        ``(λ [n], full sweeps used, largest |Δλ_i| of the last full sweep)``.
    """
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as plgpu

    n = Q.shape[-1]
    width = _next_pow2(max(n, 2))
    dtype = Q.dtype
    pad = width - n
    # Flat, with room after the last row for a power-of-2 read (masked to n values).
    Qp = jnp.pad(jnp.reshape(Q, (n * n,)), (0, width))
    wp, vp, lp = (jnp.pad(x, (0, pad)) for x in (w, v, lam0))
    qlam0 = jnp.pad(Q @ lam0, (0, pad))
    # Traced scalars travel as a small array (the second slot is unused padding).
    par = jnp.stack([jnp.asarray(tol_abs, dtype), jnp.zeros((), dtype)])
    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    call = pl.pallas_call(
        functools.partial(
            _kernel,
            n=n,
            max_sweeps=max_sweeps,
            active_sweeps=active_sweeps,
            active_size=active_size,
        ),
        out_shape=(
            jax.ShapeDtypeStruct((width,), dtype),
            jax.ShapeDtypeStruct((2,), dtype),
        ),
        interpret=interpret,
        compiler_params=plgpu.CompilerParams(num_warps=1, num_stages=1),
        name="pubsve_sor",
    )
    lam, info = call(Qp, wp, vp, lp, qlam0, par)
    return lam[:n], info[0].astype(jnp.int32), info[1]
