"""The learning methods: one module each, behind one registry.

A method module is a pair of pure functions over a NamedTuple state (optax's and
evosax's shape), read by the runner and the ask/tell learner alike:

- ``init(static, hyper, task) -> State``: the initial state; ``State.policy`` is the
  upper-level policy (``jcps.core.policy.PolicyState``) that episodes are sampled from;
- ``update(static, hyper, state, batch, key) -> (State, Info)``: one policy update
  after a batch of episodes (``jcps.core.episodes.Batch``); ``Info`` is a NamedTuple of
  scalars, recorded per update in the metrics;
- ``USES``: the parameter groups its runs read (``"policy"``, ``"creps"``,
  ``"pubsve"``, ``"svr"``, ... : ``jcps.engine.schema.SOLVERS`` and the other
  components'). A run fits PUBSVE's V̂ when its method or selection uses
  ``"pubsve"``, and its configuration hash carries the versions of the solvers used;
- optionally ``PARAMS`` (``jcps.core.params.Params``): its own traced values and
  settings, with their rules and defaults, in experiment files by their flat names;
- optionally ``check(static)``: raise ValueError for settings it cannot use.

A new method is one module plus one line here (``register`` for a module outside
jcps). The registry imports a module only when it is asked for (figures and reports
read the labels without JAX).

Example:
    >>> REGISTRY["acreps"][1]
    'aC-REPS'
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
        raise ValueError(f"unknown method {name!r}; choose one of {tuple(REGISTRY)}")
    return importlib.import_module(REGISTRY[name][0])


def register(name: str, module: str, label: str | None = None) -> None:
    """Add a method: ``module`` is its dotted import path (``mypackage.my_method``)."""
    if "+" in name or not name.isidentifier():
        raise ValueError(f"a method's name is an identifier without '+', got {name!r}")
    REGISTRY[name] = (module, label or name)
