"""aC-CMA-ES, variant (b): as ``accmaes``, and the N samples are drawn from the whole
history by aC-REPS's softmax over r̄ (docs/algorithms.md §5) instead of being the last N."""

from __future__ import annotations

from functools import partial

from jcps.methods import accmaes
from jcps.methods.accmaes import USES, Info, State, check, init

__all__ = ["USES", "Info", "State", "check", "init", "update"]

update = partial(accmaes.update, draw=True)
