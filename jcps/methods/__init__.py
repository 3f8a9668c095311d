"""The learning methods: one module each, behind one registry.

A method module is a pair of pure functions over a NamedTuple state (optax's and
evosax's shape), read by the runner and the ask/tell learner alike:

- ``init(static, hyper, task) -> State``: the initial state; ``State.policy`` is the
  upper-level policy (``jcps.policy.PolicyState``) that episodes are sampled from;
- ``update(static, hyper, state, batch, key) -> (State, Info)``: one policy update
  after a batch of episodes (``jcps.episodes.Batch``); ``Info`` is a NamedTuple of
  scalars, recorded per update in the metrics;
- ``needs_upper(static) -> bool``: whether the run must fit PUBSVE's V̂ for it;
- ``numerics(static) -> dict``: the solver versions and settings its arrays depend
  on beyond the experiment file (part of every sweep configuration's hash);
- optionally ``check(static)``: raise ValueError for settings it cannot use.

A new method is one module plus one line here. The registry imports a module only
when it is asked for (figures and reports read the labels without JAX).

Example:
    >>> label("acreps"), label("creps+active")
    ('aC-REPS', 'C-REPS + active context selection')
"""

import importlib

REGISTRY = {  # name: (module, label in figures and tables)
    "creps": ("jcps.methods.creps", "C-REPS"),
    "acreps": ("jcps.methods.acreps", "aC-REPS"),
    "ccmaes": ("jcps.methods.ccmaes", "C-CMA-ES"),
    "accmaes": ("jcps.methods.accmaes", "aC-CMA-ES"),
    "accmaes_draw": ("jcps.methods.accmaes_draw", "aC-CMA-ES (softmax draw)"),
}
NAMES = tuple(REGISTRY)


def get(name: str):
    """The method's module."""
    if name not in REGISTRY:
        raise ValueError(f"unknown method {name!r}; choose one of {NAMES}")
    return importlib.import_module(REGISTRY[name][0])


def label(name: str) -> str:
    """A sweep method's label: ``<method>`` or ``<method>+<selection>``."""
    from jcps import selection

    method, _, chosen = name.partition("+")
    base = REGISTRY[method][1] if method in REGISTRY else method
    if chosen and chosen != "uniform":
        return f"{base} + {selection.REGISTRY.get(chosen, (None, chosen))[1]}"
    return base
