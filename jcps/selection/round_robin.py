"""Round robin over the K training contexts: the baseline of active selection. Its
diagnostics record ρ where the run fits V̂ anyway (aC-REPS) and 0 where it does not
(C-REPS: round robin fits no V̂ of its own); the choice never reads ρ."""

from __future__ import annotations

from jcps.selection import ducb
from jcps.selection.ducb import BATCHED, Info, info, init, observe

__all__ = ["BATCHED", "USES", "Info", "choose", "info", "init", "observe"]


USES = ("bandit",)  # the bandit's state, for the diagnostics; never V̂


def choose(static, hyper, state, key=None):
    """Arm t mod K."""
    return ducb.choose(static, hyper, state, strategy="round_robin")
