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

Every module declares the parameter groups it reads: ``USES`` (a tuple), or
``uses(static)`` where that depends on its settings (D-UCB reads PUBSVE's V̂ only for
the monotonic progress); a run fits V̂ when its method or selection uses
``"pubsve"``. It may declare ``PARAMS`` (``jcps.core.params.Params``: its own traced
values and settings) and ``check(static)``, called to refuse settings it cannot use.
A new selection is one module plus one line here (``register`` for a module outside
jcps; imported when asked for).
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
        raise ValueError(f"unknown context selection {name!r}; choose one of {tuple(REGISTRY)}")
    return importlib.import_module(REGISTRY[name][0])


def register(name: str, module: str, label: str | None = None) -> None:
    """Add a context selection: ``module`` is its dotted import path."""
    if "+" in name or not name.isidentifier():
        raise ValueError(f"a selection's name is an identifier without '+', got {name!r}")
    REGISTRY[name] = (module, label or name)
