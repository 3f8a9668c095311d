"""jcps: C-REPS, aC-REPS, PUBSVE and active context selection, vectorised in JAX.

The package is layered; each folder is a layer and imports only from those below it
(``tests/test_layout.py`` checks it):

    core/        numerical kernels and their parameters (features, policy, REPS dual,
                 PUBSVE, SVR, training-set draw, bandit, episode buffers)
    envs/        benchmarks behind the ``Env`` contract (Rastrigin, catapult, arm, DMPs)
    methods/     learning methods (C-REPS, aC-REPS, C-CMA-ES, ...), one module each
    selection/   context selection (uniform, D-UCB, round robin, continuous)
    engine/      schema (composes the components' parameters), runner, learner
    experiment/  experiment files, sweeps, results folders, provenance, hashing
    views/       any results folder: jcps plot, and jcps report's generic summary
    paper/       the paper's figures, report and reproduction

``jcps.Learner`` is the ask/tell interface for tasks outside JAX; it is imported
lazily so that ``jcps.paper.figures`` and ``jcps.experiment.results`` stay free of JAX.
Modules that lived at the top level before the layers (``jcps.features``,
``jcps.runner``, ``jcps.schema``, ...) are still importable under their old names:
they are the same module objects as their new homes.
"""

import importlib
import importlib.abc
import importlib.util
import sys

__version__ = "0.2.0"

# old top-level name -> the module's home since the layered layout
MOVED = {
    "kernels": "jcps.core.kernels",
    "features": "jcps.core.features",
    "policy": "jcps.core.policy",
    "creps": "jcps.core.reps_dual",
    "acreps": "jcps.core.training_set",
    "svr": "jcps.core.svr",
    "bandit": "jcps.core.bandit",
    "episodes": "jcps.core.episodes",
    "pubsve": "jcps.core.pubsve",
    "sor_native": "jcps.core.pubsve.sor_native",
    "sor_pallas": "jcps.core.pubsve.sor_pallas",
    "dmp": "jcps.envs.dmp",
    "initial_throw": "jcps.envs.initial_throw",
    "schema": "jcps.engine.schema",
    "upper": "jcps.engine.upper",
    "runner": "jcps.engine.runner",
    "learner": "jcps.engine.learner",
    "config": "jcps.experiment.config",
    "results": "jcps.experiment.results",
    "render": "jcps.paper.render",
    "illustrations": "jcps.paper.illustrations",
    "report_outlook": "jcps.paper.report_outlook",
    "report_selection": "jcps.paper.report_selection",
}


class _OldNames(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``import jcps.<old name>`` gives the module at its new home (the same object)."""

    def find_spec(self, fullname, path=None, target=None):
        head, _, tail = fullname.partition(".")
        if head == "jcps" and tail in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        module = importlib.import_module(MOVED[spec.name.partition(".")[2]])
        self._spec = module.__spec__  # importlib overwrites it with the alias's spec
        return module

    def exec_module(self, module):
        module.__spec__ = self._spec


if not any(isinstance(f, _OldNames) for f in sys.meta_path):
    sys.meta_path.append(_OldNames())


def __getattr__(name):
    if name == "Learner":
        from jcps.engine.learner import Learner

        return Learner
    if name == "FeatureSpec":
        from jcps.core.features import FeatureSpec

        return FeatureSpec
    raise AttributeError(f"module 'jcps' has no attribute {name!r}")
