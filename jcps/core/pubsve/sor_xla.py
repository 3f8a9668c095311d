"""PUBSVE's projected SOR as XLA loops of coordinate steps (``jcps.core.pubsve``'s
module docstring has the maths): the reference implementation.

``sor`` runs the rounds (active-set sweeps, then a full sweep) until a full sweep
changes λ by at most the tolerance or the budget ends. Its two kinds of sweep are
``fori_loop``s of ``_step``, or, given ``native``, another implementation of them in
the same float operations (``jcps.core.pubsve.sor_native``'s CPU kernel, which is
checked against this module; this module knows nothing of it).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

# Coordinate steps per loop iteration: the sweep is sequential, so loop overhead,
# not arithmetic, bounds it; unrolling amortises it (measured in docs/decisions.md).
UNROLL = 4


class Sweeps(NamedTuple):
    """The two kinds of sweep, done elsewhere in the same float operations as here."""

    # (Q, rs, diag, mask, λ, Qλ, ω) → (λ, Qλ, the largest |Δλ_i|)
    full: Callable
    # (Q, rs, diag, λ, Qλ, ω, tol_abs, sweeps, active_size) → λ
    active: Callable


def _step(i, carry, Q, rs, diag, mask, omega):
    """One projected coordinate step on λ_i, with Qλ kept up to date."""
    lam, Qlam, change = carry
    new = jnp.maximum(0.0, lam[i] - omega * (Qlam[i] - rs[i]) / diag[i])
    new = jnp.where(mask[i], new, 0.0)
    delta = new - lam[i]
    # Q is symmetric: row i is column i, and a row is contiguous in memory.
    return lam.at[i].set(new), Qlam + delta * Q[i], jnp.maximum(change, jnp.abs(delta))


def full_sweep(Q, rs, diag, mask, lam, Qlam, omega):
    """One sweep over all coordinates: (λ, Qλ, the largest |Δλ_i|)."""
    step = partial(_step, Q=Q, rs=rs, diag=diag, mask=mask, omega=omega)
    init = (lam, Qlam, jnp.zeros((), Q.dtype))
    return jax.lax.fori_loop(0, Q.shape[0], step, init, unroll=UNROLL)


def active_sweeps(Q, rs, diag, lam, Qlam, omega, tol_abs, max_sweeps: int, active_size: int):
    """At most ``max_sweeps`` sweeps over the first ``active_size`` support vectors, on
    their own block of Q, until one changes λ by at most ``tol_abs``: λ."""
    dtype = Q.dtype
    n = Q.shape[0]
    # The first A support vectors by index (n where fewer: gathers fill, scatters drop).
    (idx,) = jnp.nonzero(lam > 0, size=active_size, fill_value=n)
    valid = idx < n
    n_active = jnp.sum(valid)
    Qa = jnp.take(
        jnp.take(Q, idx, axis=0, mode="fill", fill_value=0.0),
        idx,
        axis=1,
        mode="fill",
        fill_value=0.0,
    )
    take = partial(jnp.take, indices=idx, mode="fill", fill_value=0.0)
    # Qλ on the block: the full Qλ's rows (the other samples' λ are held fixed)
    step = partial(
        _step,
        Q=Qa,
        rs=take(rs),
        diag=jnp.where(valid, take(diag), 1.0),
        mask=valid,
        omega=omega,
    )

    def sweep(carry):
        la, qa, _, j = carry
        # to the last support vector only (the block's tail is padding)
        la, qa, change = jax.lax.fori_loop(0, n_active, step, (la, qa, jnp.zeros((), dtype)))
        return la, qa, change, j + 1

    def more(carry):
        return (carry[3] < max_sweeps) & (carry[2] > tol_abs)

    init = (take(lam), take(Qlam), jnp.asarray(jnp.inf, dtype), jnp.zeros((), jnp.int32))
    la, _, _, _ = jax.lax.while_loop(more, sweep, init)
    return lam.at[idx].set(la, mode="drop")


XLA = Sweeps(full_sweep, active_sweeps)  # this module's own


def sor(
    Q,
    rs,
    diag,
    mask,
    lam,
    omega,
    tol_abs,
    max_sweeps: int,
    active_sweeps: int = 0,
    active_size: int = 1,
    native: Sweeps | None = None,
):
    """The SOR rounds: (λ, full sweeps, last change).

    With ``active_sweeps`` > 0 every full sweep is preceded by sweeps over the first
    ``active_size`` support vectors, on their own A × A block of Q (gathered once per
    round; Qλ is recomputed after them). ``native``: the two kinds of sweep run as
    those functions (``jcps.core.pubsve.sor_native``'s), in the same float operations."""
    dtype = Q.dtype
    sweeps = native or XLA

    def round_(carry):
        lam, Qlam, _, k = carry
        if active_sweeps > 0:
            lam = sweeps.active(Q, rs, diag, lam, Qlam, omega, tol_abs, active_sweeps, active_size)
            Qlam = Q @ lam
        lam, Qlam, change = sweeps.full(Q, rs, diag, mask, lam, Qlam, omega)
        return lam, Qlam, change, k + 1

    def not_done(carry):
        _, _, change, k = carry
        return (k < max_sweeps) & (change > tol_abs)

    init = (lam, Q @ lam, jnp.asarray(jnp.inf, dtype), jnp.zeros((), jnp.int32))
    lam, _, change, k = jax.lax.while_loop(not_done, round_, init)
    return lam, k, change
