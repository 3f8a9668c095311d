"""jcps: C-REPS, aC-REPS, PUBSVE and active context selection, vectorised in JAX.

``jcps.Learner`` is the ask/tell interface for tasks outside JAX; it is imported
lazily so that ``jcps.figures`` and ``jcps.results`` stay free of JAX.
"""


def __getattr__(name):
    if name == "Learner":
        from jcps.learner import Learner

        return Learner
    raise AttributeError(f"module 'jcps' has no attribute {name!r}")
