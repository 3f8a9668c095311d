"""Context selection: which contexts a run practises. One module each, one registry.

Two shapes, told apart by the module's ``BATCHED``:

- batched (``uniform``): ``contexts(static, key, dtype) -> u [update_every, M]``, a
  whole batch of normalised contexts at once (the runner then evaluates the batch
  and the test grid in one vectorised call of the reward);
- sequential (``active``, ``round_robin``): episode by episode,
  ``init(static, dtype) -> State``, ``choose(static, hyper, state, key) -> (arm, u)``
  (arm −1 where there are none), ``observe(static, hyper, state, arm, u, r, upper) ->
  (State, ρ)`` and ``info(static, arms, rhos, contexts) -> Info`` (per-update
  diagnostics).

Every module has ``needs_upper(static)``: whether it reads PUBSVE's V̂ (``upper``),
and may have ``check(static)``, which ``Static`` calls to refuse settings it cannot use.
A new selection is one module plus one line here (imported when asked for).
"""

import importlib

REGISTRY = {  # name: (module, label in figures and tables)
    "uniform": ("jcps.selection.uniform", "uniform contexts"),
    "active": ("jcps.selection.ducb", "active context selection"),
    "round_robin": ("jcps.selection.round_robin", "round robin"),
    "continuous": ("jcps.selection.continuous", "continuous context selection"),
}
NAMES = tuple(REGISTRY)


def get(name: str):
    """The selection's module."""
    if name not in REGISTRY:
        raise ValueError(f"unknown context selection {name!r}; choose one of {NAMES}")
    return importlib.import_module(REGISTRY[name][0])
