"""aC-CMA-ES, variant (b): as ``accmaes``, and the N samples are drawn from the whole
history by aC-REPS's softmax over r̄ (SPEC §5) instead of being the last N."""

from __future__ import annotations

from functools import partial

from jcps.methods import accmaes
from jcps.methods.accmaes import Info, State, check, init, needs_upper, numerics

__all__ = ["Info", "State", "check", "init", "needs_upper", "numerics", "update"]

update = partial(accmaes.update, draw=True)
